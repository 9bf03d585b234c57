"""Which refinement round's encoder to keep, judged on the validation conditions alone.

    python benchmarks/engibench_round_choice.py --run runs/beams2d-latent-replay --anytime runs/anytime-load
        [--rounds 10,20,30,40] [--validation 50]

For a ``benchmarks/engibench_beams2d.py`` run whose rounds are kept in ``refined/rounds``, each
listed round's encoder (default: every fifth and the last) designs for the validation conditions
of ``benchmarks/engibench_anytime.py`` (their own seed, never the held-out ones). EngiBench's
``simulate`` judges them against the optimizer's full run on the same conditions (``--anytime``
DIR's validation reference, made there when absent). Prints, per round, the median and 90th
percentile of the compliance ratio and the share within 1.5x, and the round with the lowest
median. ``engibench_beams2d.py --rounds K`` on a copy of the run then reads those K rounds from
disk instead of running them.
"""

from __future__ import annotations

import argparse
import copy
import sys
from pathlib import Path

import numpy as np
import torch

from amorsyn.adapters.engibench.problem import Beams2D
from amorsyn.judge.round_store import load_rounds
from amorsyn.store.checkpoints import load_model

sys.path.insert(0, str(Path(__file__).parent))
from engibench_anytime import VALIDATION_SEED, conditions, network_judged, reference  # noqa: E402
from engibench_anytime_report import judged, ratio_stats  # noqa: E402


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--run", type=Path, required=True, help="a benchmarks/engibench_beams2d.py run with rounds")
    parser.add_argument("--anytime", type=Path, required=True, help="a benchmarks/engibench_anytime.py directory")
    parser.add_argument("--rounds", default="", help="rounds to judge, comma-separated (default: every fifth, last)")
    parser.add_argument("--validation", type=int, default=50, help="validation conditions (as engibench_anytime)")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    rounds_dir = args.run / "refined" / "rounds"
    if not (rounds_dir / "round-001.pt").is_file():
        parser.error(f"--run: {args.run} keeps no rounds in refined/rounds (run engibench_beams2d.py --rounds)")
    saved = load_rounds(rounds_dir, None, limit=10_000)
    wanted = [int(k) for k in args.rounds.split(",") if k] or sorted({*range(5, len(saved) + 1, 5), len(saved)})
    if missing := [k for k in wanted if not 1 <= k <= len(saved)]:
        parser.error(f"--rounds: {args.run} has rounds 1-{len(saved)}, not {missing}")
    problem = Beams2D()
    encoder = load_model(args.run / "encoder" / "model.pt", problem)[0]
    val_c = conditions(problem, args.validation, VALIDATION_SEED)
    val_ref = reference(problem, val_c, [], args.anytime / "validation")
    optimizer = judged(problem, val_ref["final"], val_c, args.anytime / "judged" / "validation-optimizer.npz")
    print(f"{len(val_c)} validation conditions; rounds of {rounds_dir}")
    print("| round | median | 90th percentile | within 1.5x |")
    print("|---|---|---|---|")
    medians = {}
    for k in wanted:
        network = copy.deepcopy(encoder)
        network.load_state_dict(saved[k - 1].encoder)
        ours = network_judged(problem, network, val_c, args.run / "round-choice" / f"round-{k:03d}.npz")
        stats = ratio_stats(ours["compliance"], optimizer["compliance"])
        ratio = ours["compliance"] / optimizer["compliance"]
        within = np.mean(ratio[np.isfinite(optimizer["compliance"])] <= 1.5)
        medians[k] = stats["median"]
        print(f"| {k} | {stats['median']:.3f} | {stats['p90']:.3g} | {within:.1%} |", flush=True)
    print(f"lowest validation median: round {min(medians, key=lambda k: medians[k])}")


if __name__ == "__main__":
    main()
