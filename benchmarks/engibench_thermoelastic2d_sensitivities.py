"""Are EngiBench ThermoElastic2D's optimizer sensitivities the gradients of its ``simulate``?

    python benchmarks/engibench_thermoelastic2d_sensitivities.py [--elements 3] [--step 1e-5]

EngiBench exposes no gradient for ThermoElastic2D: its optimizer computes a structural and a
thermal sensitivity inside ``optimize``'s loop and hands their weighted sum to MMA. This reads the
two where the loop hands them over (its first iteration, at a random design of densities in
0.2-0.6) and prints them beside central differences of ``simulate``'s structural and thermal
compliance, at a few elements and three weights, with their ratio. A ratio far from 1 means the
sensitivity is not that compliance's gradient, so no exact-gradient route can be built on it.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import sys
from unittest import mock

import numpy as np


class _Stop(Exception):
    """Raised from inside the loop once the sensitivities are read."""


def sensitivities(engine, design: np.ndarray, config: dict) -> tuple[np.ndarray, np.ndarray]:
    """EngiBench's structural and thermal sensitivities at ``design`` (its loop's first iteration)."""
    from engibench.problems.thermoelastic2d.model import fea_model

    read = {}

    def spy(inputs):  # the loop's locals as it calls MMA: there is no other way to them
        frame = sys._getframe(1).f_locals
        read["structural"], read["thermal"] = frame["df0dx_m"].copy(), frame["df0dx_t"].copy()
        raise _Stop

    with mock.patch.object(fea_model, "mmasub", spy), contextlib.redirect_stdout(io.StringIO()):
        with contextlib.suppress(_Stop):
            engine.optimize(design, config={**config, "max_iter": 1})
    return read["structural"], read["thermal"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--elements", type=int, default=3)
    parser.add_argument("--step", type=float, default=1e-5)
    args = parser.parse_args()
    from engibench.problems.thermoelastic2d.v0 import ThermoElastic2D

    engine = ThermoElastic2D(seed=0)
    rng = np.random.default_rng(0)
    design = rng.uniform(0.2, 0.6, engine.design_space.shape)
    elements = [tuple(int(i) for i in rng.integers(0, 64, 2)) for _ in range(args.elements)]
    print("| weight | element | structural: central difference / EngiBench | thermal: central difference / EngiBench |")
    print("|---|---|---|---|")
    for weight in (1.0, 0.5, 0.0):
        config = {"weight": weight, "volfrac": 0.4}
        structural, thermal = sensitivities(engine, design, config)
        for i, j in elements:
            up, down = design.copy(), design.copy()
            up[i, j] += args.step
            down[i, j] -= args.step
            fd = (engine.simulate(up, config=config) - engine.simulate(down, config=config)) / (2 * args.step)
            print(
                f"| {weight:g} | ({i}, {j}) | {fd[0]:.4g} / {structural[i, j]:.4g} = {fd[0] / structural[i, j]:.3f} "
                f"| {fd[1]:.4g} / {thermal[i, j]:.4g} = {fd[1] / thermal[i, j]:.3f} |"
            )


if __name__ == "__main__":
    main()
