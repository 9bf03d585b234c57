"""Judging by the true simulator: evaluation of any goal -> design map, refinement rounds and
corrections, verified synthesis and its ladder, the exploitation diagnostic."""
