"""The shipped extruder-path model on the appendix's shapes (square, star, H), judged by the true simulator.

    python experiments/extruder_shipped.py [--material carbon-fiber] [--refine-steps 20]
                                          [--corrections 4 --correction-steps 10]
                                          [--model RUN_DIR ...] [--rotations N] [--predicted]
                                          [--ensemble SURROGATE_DIR ...]

Prints the Chamfer distance of the fiber laid by the true simulator for each shape and method, and
seconds per path: no planning (print the target), the shipped encoder, ``--refine-steps`` BFGS
steps through its surrogate from the encoder's design, and ``--corrections`` rounds of
``--correction-steps`` steps checked and corrected by the true simulator, with the backtracking
line search amorsyn uses and, as the baseline measured in the same run, without it. The
question: does refinement lower the encoder's Chamfer distance on the shapes?

``--model`` judges trained encoders (run directories, repeatable; each refined through the
surrogate stored beside it) instead of the shipped one, to compare, say, an encoder before and
after a surrogate refinement round. One orientation of one shape is a single sample, and the
networks, unlike the simulator, are not rotation-equivariant: ``--rotations N`` also lays each
shape turned by 360/N degrees about its start N times and reports the mean over the turns
(the first turn is the paper's orientation). ``--predicted`` adds, under each encoder, what its
own surrogate predicts for the same designs: where the two differ the encoder is exploiting the
surrogate's error there. ``--ensemble`` (repeatable, with ``--predicted``) adds, for the same designs,
the mean squared error of the encoder's surrogate against the true fiber beside the spread of an
ensemble of surrogates (the mean variance of their predicted fiber points): whether an ensemble's
disagreement would flag where the surrogate is wrong.

Answer (docs/notes/extruder-path.md and docs/shipped-models.md; shipped models, square / star / H): the corrections
lower the encoder on all six shapes, 20 plain BFGS steps raise the kevlar H.

* carbon fiber: no planning 0.00906 / 0.03578 / 0.03282; encoder 0.00694 / 0.00850 / 0.01122;
  + 20 BFGS steps 0.00640 / 0.00732 / 0.01040; + 4 x 10 corrected 0.00555 / 0.00583 / 0.01098;
* kevlar: no planning 0.00820 / 0.02567 / 0.02437; encoder 0.00598 / 0.00829 / 0.00728;
  + 20 BFGS steps 0.00541 / 0.00730 / 0.00761; + 4 x 10 corrected 0.00488 / 0.00560 / 0.00689.

Over 12 turns (``--model results/extruder-path-fast/runs/seed-S/reg-1.5/encoder --rotations 12``)
the corrections lower all three shapes on every seed (0.80-0.85x square, 0.61-0.68x star, 0.97-0.98x
H), while plain BFGS raises the H on every seed. An ensemble's disagreement would not flag the H
(``--predicted --ensemble``): the surrogate's error there is 2.7-3.4 times the square's, the three
surrogates' spread only 1.1-1.2 times.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import torch

from amorsyn.judge.evaluation import network_method
from amorsyn.judge.refine import refined_method
from amorsyn.nn.nets import predict
from amorsyn.problems.extruder_path.problem import shape_goals
from amorsyn.problems.extruder_path.shapes import SHAPES
from amorsyn.store.checkpoints import load_companion_surrogate, load_model
from amorsyn.store.shipped import shipped_model


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--material", default="carbon-fiber", choices=("carbon-fiber", "kevlar"))
    parser.add_argument("--refine-steps", type=int, default=20)
    parser.add_argument("--corrections", type=int, default=4)
    parser.add_argument("--correction-steps", type=int, default=10)
    parser.add_argument(
        "--model",
        action="append",
        type=Path,
        default=[],
        help="encoder run directory instead of the shipped model (repeatable)",
    )
    parser.add_argument("--rotations", type=int, default=1, help="turns of each shape to average over")
    parser.add_argument(
        "--predicted", action="store_true", help="also print what each encoder's surrogate predicts for its designs"
    )
    parser.add_argument(
        "--ensemble",
        action="append",
        type=Path,
        default=[],
        help="surrogate run directory of an ensemble member (repeatable; with --predicted)",
    )
    args = parser.parse_args()
    if args.ensemble and not args.predicted:
        parser.error("--ensemble needs --predicted")
    if len(args.ensemble) == 1:
        parser.error("--ensemble needs at least two surrogates")
    if args.rotations < 1:
        parser.error("--rotations must be at least 1")
    torch.set_num_threads(1)
    paths = args.model or [shipped_model(f"extruder-path-{args.material}")]
    loaded = [load_model(path) for path in paths]
    problem = loaded[0][1]
    if any(p.config() != problem.config() for _, p, _ in loaded):
        raise SystemExit("error: the --model runs were trained on different problem settings")
    ensemble = [load_model(path, problem)[0] for path in args.ensemble]
    goals = shape_goals(problem.n_points, args.rotations)
    methods = {"no-planning": lambda g: g}
    surrogates = {}  # method name -> the surrogate whose prediction --predicted prints
    # the backtracking baseline only for the first model: it is a check of the line search, not of a model
    for i, (path, (encoder, _, _)) in enumerate(zip(paths, loaded, strict=True)):
        tag = "encoder" if len(paths) == 1 else f"{path}"
        surrogate = load_companion_surrogate(path, problem)
        plain = network_method(encoder)
        methods[tag] = plain
        surrogates[tag] = surrogate
        if args.refine_steps:
            methods[f"{tag} + {args.refine_steps} BFGS steps"] = refined_method(
                problem, plain, surrogate, args.refine_steps
            )
        for backtrack in ((False, True) if i == 0 else (True,)) if args.corrections else ():
            name = f"{tag} + {args.corrections} x {args.correction_steps} corrected" + (
                "" if backtrack else " (no backtracking)"
            )
            methods[name] = refined_method(
                problem, plain, surrogate, args.correction_steps, corrections=args.corrections, backtrack=backtrack
            )
    turns = "" if args.rotations == 1 else f", mean over {args.rotations} turns of each shape"
    print(f"model(s) {', '.join(map(str, paths))}; Chamfer distance of the fiber laid by the true simulator{turns}")
    width = max(48, *map(len, methods))
    print(f"  {'method':<{width}} " + " ".join(f"{s:>8}" for s in SHAPES) + "   s per path")

    # no plan can beat a fiber lying exactly on the target: the metric's floor (its two point sets
    # are sampled differently), and so the lowest planned / unplanned ratio any method can reach
    def by_shape(per_goal: np.ndarray) -> np.ndarray:
        return np.asarray(per_goal).reshape(len(SHAPES), args.rotations).mean(axis=1)

    floor = by_shape(problem.chamfers(goals, goals)["chamfer"])
    unplanned = by_shape(problem.chamfers(problem.simulate(goals), goals)["chamfer"])
    print(
        f"  {'(a fiber exactly on the target: the floor)':<{width}} "
        + " ".join(f"{v:8.5f}" for v in floor)
        + "   lowest ratio to no-planning: "
        + ", ".join(f"{v:.2f}" for v in floor / unplanned)
    )
    scores = {}
    for name, method in methods.items():
        t0 = time.perf_counter()
        theta = method(goals)
        seconds = (time.perf_counter() - t0) / len(goals)
        laid = problem.simulate(theta)
        scores[name] = by_shape(problem.chamfers(laid, goals)["chamfer"])
        print(f"  {name:<{width}} " + " ".join(f"{v:8.5f}" for v in scores[name]) + f"   {seconds:.2f}")
        if args.predicted and name in surrogates:
            predicted_u = predict(surrogates[name], theta)
            predicted = by_shape(problem.chamfers(predicted_u, goals)["chamfer"])
            print(f"  {'  (its surrogate predicts)':<{width}} " + " ".join(f"{v:8.5f}" for v in predicted))
            if ensemble:
                error = by_shape(((predicted_u - laid) ** 2).reshape(len(goals), -1).mean(1))
                spread = by_shape(
                    np.stack([predict(m, theta) for m in ensemble]).var(0).reshape(len(goals), -1).mean(1)
                )
                print(
                    f"  {'  (its surrogate: squared error, 1e-5)':<{width}} "
                    + " ".join(f"{v * 1e5:8.2f}" for v in error)
                )
                print(
                    f"  {f'  (ensemble of {len(ensemble)}: spread, 1e-5)':<{width}} "
                    + " ".join(f"{v * 1e5:8.2f}" for v in spread)
                )
    if len(paths) == 1:
        best = min(
            (n for n in scores if n not in ("no-planning", "encoder")), key=lambda n: scores[n].mean(), default=None
        )
        if best is not None:
            lowered = scores[best] < scores["encoder"]
            print(
                f"  best refinement ({best}) lowers the encoder on {int(lowered.sum())} of {len(SHAPES)} shapes: "
                + ", ".join(
                    f"{s} {v / e:.2f}x" for s, v, e in zip(SHAPES, scores[best], scores["encoder"], strict=True)
                )
            )


if __name__ == "__main__":
    main()
