"""Extruder path planning for continuous-fiber 3D printing (paper Sec. 5)."""
