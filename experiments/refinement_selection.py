"""Which training goals should a surrogate refinement round re-simulate? Random ones, or the hardest?

    python experiments/refinement_selection.py PROBLEM RESULTS_DIR [--seed 0] [--pool 9000]
                                              [--out runs/refinement-selection] [--arms A,B,...]

Starts from a finished reproduce directory's encoder and surrogate (``RESULTS_DIR/runs/seed-S``,
at the preset's default weight) and runs the preset's refinement round several ways (``--arms``):

* ``random``: the preset's own round, goals drawn at random (the directory's ``encoder-refined``
  where it is trained: the same code and seed);
* ``hardest``: ``--pool`` training goals screened with the true simulator, the preset's
  ``samples`` kept where the encoder's true cost is highest (``RefinementConfig.pool``);
* ``random-2``, ``hardest-2``: two such rounds (the second re-simulates the designs of the
  encoder after the first);
* ``deployment``: as many goals again from the problem's ``deployment_goals`` sampler (for the
  extruder, random closed polygons), for the surrogate and the encoder
  (``RefinementConfig.deployment``); ``deployment-rectilinear``: the same from the problem's
  ``rectilinear`` family (``RefinementConfig.deployment_family``);
* ``no-new-data``: the control, the round's encoder fine-tuning alone through the unchanged
  surrogate (no simulations).

Prints each arm's true-simulator primary metric and mean L_g on the test goals, with its true
simulations and seconds. Each arm's encoder and surrogate are saved under
``--out/seed-S/ARM`` so that other experiments can judge them further, e.g.
``experiments/extruder_shipped.py --model OUT/seed-0/hardest --rotations 12`` on the extruder's shapes.
A finished arm is loaded, not retrained.

Answer (docs/notes/extruder-path.md, ``extruder-path results/extruder-path-fast``, seeds 0-2, arms
``random,hardest,no-new-data,random-2,deployment,deployment-rectilinear``): every round lowers the
500 test paths, the control much less (+0.1 % / -3.4 % / -1.5 %); two rounds most (-7 % / -10 % /
-7 %), deployment goals about as much. Deployment goals of either family are the only change that
lowers the square on every seed (polygons -3 % / -9 % / -5 %, rectilinear -4 % / -8 % / -8 %); none
lowers the H on every seed, and deployment goals raise it: every encoder exploits its surrogate
there, and only checking its own designs with the true simulator (the corrections) lowers it. The
preset keeps its random round.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch

from amorsyn.fit.train import fit_encoder
from amorsyn.judge.evaluation import evaluate, network_method
from amorsyn.judge.refine import RefinementConfig, refine_with_true_simulations
from amorsyn.pipeline import Reproduction
from amorsyn.problem.protocols import evaluation_goals
from amorsyn.store.checkpoints import load_companion_surrogate, load_model, save_model

ARMS: dict[str, Callable[[RefinementConfig, int], dict | None]] = {
    "random": lambda config, pool: {},
    "hardest": lambda config, pool: {"pool": pool},
    "no-new-data": lambda config, pool: None,  # the control: no simulations
    "random-2": lambda config, pool: {"rounds": 2},
    "hardest-2": lambda config, pool: {"pool": pool, "rounds": 2},
    "deployment": lambda config, pool: {"deployment": config.samples},
    "deployment-rectilinear": lambda config, pool: {"deployment": config.samples, "deployment_family": "rectilinear"},
}
"""Arm name -> its changes to the preset's refinement round (given the round and ``--pool``)."""


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("problem")
    parser.add_argument("results", type=Path, help="a reproduce directory with the seed's encoder trained")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--pool", type=int, default=9000, help="training goals screened by the hardest arm")
    parser.add_argument("--out", type=Path, default=Path("runs/refinement-selection"))
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument("--arms", default="random,hardest,no-new-data", help=f"comma-separated, from {','.join(ARMS)}")
    args = parser.parse_args()
    wanted = args.arms.split(",")
    if unknown := set(wanted) - set(ARMS):
        parser.error(f"unknown arm(s) {', '.join(sorted(unknown))}; choose from {', '.join(ARMS)}")
    torch.set_num_threads(1)
    if not (args.results / "preset.json").exists():
        raise SystemExit(f"error: {args.results} is not a reproduce directory (no preset.json)")
    preset_name = json.loads((args.results / "preset.json").read_text())["preset"]
    try:
        repro = Reproduction(
            args.problem, preset_name, args.results, workers=args.workers, progress=True, log=lambda message: None
        )
    except (KeyError, ValueError) as e:
        raise SystemExit(f"error: {e}") from None
    config = repro.preset.refinement
    if config is None:
        raise SystemExit(f"error: the {preset_name} preset of {args.problem} has no refinement round")
    reg = repro.default_reg
    problem = repro.encoder_problem(reg)
    start = repro._run_dir(args.seed, reg, "encoder")
    if not (start / "model.pt").exists():
        raise SystemExit(f"error: {start} holds no trained encoder; run the reproduce command first")
    encoder, surrogate = load_model(start, problem)[0], load_companion_surrogate(start, problem)
    train, val, test = repro.splits()
    arms = {"start": (surrogate, encoder, None)}
    for name in wanted:
        changes = ARMS[name](config, args.pool)
        out = args.out / f"seed-{args.seed}" / name
        if name == "random" and (repro._run_dir(args.seed, reg, "encoder-refined") / "model.pt").exists():
            out = repro._run_dir(args.seed, reg, "encoder-refined")
        if (out / "model.pt").exists():
            arms[name] = (
                load_companion_surrogate(out, problem),
                load_model(out, problem)[0],
                json.loads((out / "run.json").read_text())["history"]["rounds"],
            )
            continue
        arm = dataclasses.replace(config, **(changes or {}))
        if changes is None:  # the control: the round's encoder fine-tuning alone, same seed
            fit = fit_encoder(problem, surrogate, train, val, arm.encoder.replace(seed=args.seed * 1000), init=encoder)
            new_surrogate, new_encoder = surrogate, fit.model
            history = {
                "rounds": [
                    {
                        "simulations": 0,
                        "simulate_seconds": 0.0,
                        "surrogate_seconds": 0.0,
                        "encoder_seconds": fit.seconds,
                    }
                ],
                "changes": None,
            }
        else:
            new_surrogate, new_encoder, reports = refine_with_true_simulations(
                problem, surrogate, encoder, train, val, arm, seed=args.seed, workers=args.workers
            )
            history = {"rounds": [r.to_dict() for r in reports], "changes": changes}
        save_model(
            out / "surrogate",
            new_surrogate,
            problem=problem,
            role="surrogate",
            train_config=arm.surrogate.to_dict(),
            history=history,
        )
        save_model(
            out, new_encoder, problem=problem, role="encoder", train_config=arm.encoder.to_dict(), history=history
        )
        arms[name] = (new_surrogate, new_encoder, history["rounds"])

    judged = repro.problem(reg)
    metric, goals = judged.primary_metric[0], evaluation_goals(judged, test)
    print(f"{args.problem} ({preset_name}), seed {args.seed}, {len(goals)} test goals, true simulator")
    for name, (arm_surrogate, arm_encoder, rounds) in arms.items():
        t0 = time.perf_counter()
        result = evaluate(
            judged, network_method(arm_encoder), goals, workers=args.workers, timing_repeats=1, surrogate=arm_surrogate
        )
        cost = (
            ""
            if rounds is None
            else (
                f"   {sum(r['simulations'] for r in rounds)} simulations, "
                f"{sum(r['simulate_seconds'] + r['surrogate_seconds'] + r['encoder_seconds'] for r in rounds):.0f} s"
            )
        )
        print(
            f"  {name:<8} {metric} {result.metrics[metric]:.5f}  mean L_g {np.nanmean(result.true_cost):.5f}"
            f"{cost}   (judged in {time.perf_counter() - t0:.1f} s)"
        )


if __name__ == "__main__":
    main()
