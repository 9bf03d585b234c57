"""The shipped extruder-path model on the appendix's shapes (square, star, H), judged by the true simulator.

    python benchmarks/extruder_shipped.py [--material carbon-fiber] [--refine-steps 20]
                                          [--corrections 4 --correction-steps 10]

Prints the Chamfer distance of the fiber laid by the true simulator for each shape and method, and
seconds per path: no planning (print the target), the shipped encoder, ``--refine-steps`` BFGS
steps through its surrogate from the encoder's design, and ``--corrections`` rounds of
``--correction-steps`` steps checked and corrected by the true simulator, with the backtracking
line search amorsyn uses and, as the baseline measured in the same run, without it. Issue 6's
target: refinement lowers the encoder's Chamfer distance on the shapes.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from amorsyn.evaluate import network_method
from amorsyn.problems.extruder_path.problem import uniform_resample
from amorsyn.problems.extruder_path.shapes import SHAPES, shape
from amorsyn.refine import refined_method
from amorsyn.runs import load_companion_surrogate, load_model, shipped_model


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--material", default="carbon-fiber", choices=("carbon-fiber", "kevlar"))
    parser.add_argument("--refine-steps", type=int, default=20)
    parser.add_argument("--corrections", type=int, default=4)
    parser.add_argument("--correction-steps", type=int, default=10)
    args = parser.parse_args()
    torch.set_num_threads(1)
    path = shipped_model(f"extruder-path-{args.material}")
    encoder, problem, _ = load_model(path)
    surrogate = load_companion_surrogate(path, problem)
    # each shape scaled to the fiber length and resampled to the problem's points, as the shape test does
    goals = uniform_resample(np.stack([uniform_resample(shape(s)[None], 2000)[0] for s in SHAPES]),
                             problem.n_points)
    plain = network_method(encoder)
    methods = {"no-planning": lambda g: g, "encoder": plain}
    if args.refine_steps:
        methods[f"encoder + {args.refine_steps} BFGS steps"] = refined_method(problem, plain, surrogate,
                                                                            args.refine_steps)
    if args.corrections:
        for backtrack in (False, True):
            name = f"encoder + {args.corrections} x {args.correction_steps} corrected" + (
                "" if backtrack else " (no backtracking)")
            methods[name] = refined_method(problem, plain, surrogate, args.correction_steps,
                                           corrections=args.corrections, backtrack=backtrack)
    print(f"shipped model {path}; Chamfer distance of the fiber laid by the true simulator")
    print(f"  {'method':<48} " + " ".join(f"{s:>8}" for s in SHAPES) + "   s per path")
    # no plan can beat a fiber lying exactly on the target: the metric's floor (its two point sets
    # are sampled differently), and so the lowest planned / unplanned ratio any method can reach
    floor = problem.chamfers(goals, goals)["chamfer"]
    unplanned = problem.chamfers(problem.simulate(goals), goals)["chamfer"]
    print(f"  {'(a fiber exactly on the target: the floor)':<48} " + " ".join(f"{v:8.5f}" for v in floor)
          + "   lowest ratio to no-planning: " + ", ".join(f"{v:.2f}" for v in floor / unplanned))
    scores = {}
    for name, method in methods.items():
        t0 = time.perf_counter()
        theta = method(goals)
        seconds = (time.perf_counter() - t0) / len(goals)
        scores[name] = problem.chamfers(problem.simulate(theta), goals)["chamfer"]
        print(f"  {name:<48} " + " ".join(f"{v:8.5f}" for v in scores[name]) + f"   {seconds:.2f}")
    best = min((n for n in scores if n not in ("no-planning", "encoder")), key=lambda n: scores[n].mean(), default=None)
    if best is not None:
        lowered = scores[best] < scores["encoder"]
        print(f"  best refinement ({best}) lowers the encoder on {int(lowered.sum())} of {len(SHAPES)} shapes: "
              + ", ".join(f"{s} {v / e:.2f}x" for s, v, e in zip(SHAPES, scores[best], scores["encoder"])))


if __name__ == "__main__":
    main()
