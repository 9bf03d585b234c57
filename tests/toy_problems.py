"""Test-only problems: a slow simulator (for kill-and-resume), a flaky one (for failures), a calibratable one."""

import json
import time

import numpy as np

from amorsyn.problems.ballistic import Ballistic


class SlowBallistic(Ballistic):
    """Ballistic whose simulator takes ``delay`` seconds per sample."""

    def __init__(self, reg_weight=None, *, delay: float = 0.02, **kw):
        super().__init__(reg_weight, **kw)
        self.delay = float(delay)
        self.options["delay"] = self.delay

    def simulate(self, theta):
        time.sleep(self.delay * len(theta))
        return super().simulate(theta)


class FlakyBallistic(Ballistic):
    """Ballistic whose simulator fails for launch angles in a band: NaN rows or an exception."""

    def simulate(self, theta):
        theta = np.asarray(theta)
        if len(theta) == 1 and 0.50 < theta[0, 0] < 0.52:
            raise RuntimeError("solver diverged")
        u = super().simulate(theta)
        u[(theta[:, 0] > 0.40) & (theta[:, 0] < 0.42)] = np.nan
        if ((theta[:, 0] > 0.50) & (theta[:, 0] < 0.52)).any():
            raise RuntimeError("solver diverged")
        return u


class EnsembleBallistic(Ballistic):
    """Ballistic with a small preset that trains its networks as ensembles (for worker processes,
    which find presets by class, not by a test's monkeypatch)."""

    from amorsyn.config import Preset as _Preset
    from amorsyn.fit.train import TrainConfig as _Config

    presets = {
        "ensembles": _Preset(
            n_samples=300,
            split=(200, 50, 50),
            seeds=(0, 1),
            surrogate=_Config(epochs=3, batch_size=16),
            encoder=_Config(epochs=3, batch_size=16),
            direct=_Config(epochs=3, batch_size=16),
            n_optimize=3,
            batched_optimize=True,
            ensembles=True,
        )
    }


class FixedObjectiveBallistic(Ballistic):
    """Ballistic whose per-goal optimization has its own fixed weight, as extruder-path's L_do does:
    its direct-optimization designs do not depend on the grid's weight."""

    from amorsyn.config import Preset as _Preset
    from amorsyn.fit.train import TrainConfig as _Config

    presets = {
        "grid": _Preset(
            n_samples=300,
            split=(200, 50, 50),
            seeds=(0,),
            reg_weights=(0.01, 0.02, 0.03),
            surrogate=_Config(epochs=2, batch_size=16),
            encoder=_Config(epochs=1, batch_size=16),
            direct=_Config(epochs=1, batch_size=16),
            n_optimize=3,
            batched_optimize=True,
        )
    }

    def regularizer(self, theta):
        return (theta**2).sum(-1)

    def optimization_problem(self):
        return Ballistic(0.0, **self.options)


class CalibratedBallistic(Ballistic):
    """Ballistic that calibrates itself (the Calibratable protocol): the launch speed from a file of
    measured landing distances at 45 degrees, where the distance is v^2 / g."""

    def calibrate(self, measurements, out):
        distances = np.loadtxt(measurements, ndmin=1)
        speed = float(np.sqrt(distances.mean() * 9.81))
        out.write_text(json.dumps({"speed": speed}))
        return {"speed": speed, "n": int(len(distances))}


class ReportingBallistic(Ballistic):
    """Ballistic whose report reads extra parts: designs on a named goal set of far targets, the
    table's direct-optimization again on two test goals, and BFGS whose weight is picked among
    two candidates (its regularizer makes the heavier one miss)."""

    from amorsyn.config import STORED_DESIGNS as _STORED
    from amorsyn.config import ExtraPart as _Extra
    from amorsyn.config import Preset as _Preset
    from amorsyn.config import TrainConfig as _Config

    presets = {
        "tiny": _Preset(
            n_samples=300,
            split=(200, 50, 50),
            seeds=(0, 1),
            surrogate=_Config(epochs=2, batch_size=16),
            encoder=_Config(epochs=1, batch_size=16),
            direct=_Config(epochs=1, batch_size=16),
            n_optimize=3,
        )
    }
    goal_sets = ("far",)
    EXTRA = (
        _Extra("far-encoder", "encoder", goals="far"),
        _Extra("test-do", "direct-optimization", n_goals=2, seeds="first"),
        _Extra(
            "far-do-a",
            "direct-optimization",
            goals="far",
            seeds="first",
            objective={"reg_weight": 0.0},
            optimize={"maxiter": 50},
        ),
        _Extra(
            "far-do-b",
            "direct-optimization",
            goals="far",
            seeds="first",
            objective={"reg_weight": 50.0},
            optimize={"maxiter": 50},
        ),
        _Extra(
            "far-do", "direct-optimization", goals="far", optimize={"maxiter": 50}, best_of=("far-do-a", "far-do-b")
        ),
        _Extra("test-stored", _STORED, n_goals=4, seeds="first"),
    )

    def regularizer(self, theta):
        return (theta**2).sum(-1)

    def goal_set(self, name, test):
        return np.array([[8.0], [9.0], [9.5]])

    def extra_parts(self, preset_name):
        return list(self.EXTRA)


class BandedBallistic(Ballistic):
    """Ballistic whose success test also refuses launch angles in a band the cost does not see, as a
    soft robot's obstacle refuses a design that grazes it although the paper's cost allows it."""

    band = (0.25, 0.45)

    def succeeded(self, theta, u, g, *, tolerance=None):
        angle = np.asarray(theta, dtype=np.float64)[:, 0]
        return super().succeeded(theta, u, g, tolerance=tolerance) & ~((angle > self.band[0]) & (angle < self.band[1]))


class CountingBallistic(Ballistic):
    """Ballistic that counts the designs it simulates (``simulated``, shared by the instance)."""

    def __init__(self, reg_weight=None, **kw):
        super().__init__(reg_weight, **kw)
        self.simulated = 0

    def simulate(self, theta):
        self.simulated += len(theta)
        return super().simulate(theta)


class TrueGradientBallistic(CountingBallistic):
    """Drag-free ballistic whose true simulator with gradients (amorsyn.problem.TrueGradients, the
    closed form Ballistic declares) counts its evaluations with the simulations."""

    def true_realization_model(self):
        import torch

        def realize(theta):
            self.simulated += len(theta)
            return self.speed**2 * torch.sin(2 * theta) / self.gravity

        return realize
