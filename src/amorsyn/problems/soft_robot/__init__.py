"""Soft-robot inverse kinematics with obstacle avoidance (paper Sec. 6)."""
