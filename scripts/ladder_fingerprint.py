"""The studio's verified synthesis of fixed soft-robot goals, saved or compared bit for bit.

    PYTHONPATH=src python scripts/ladder_fingerprint.py --save before.npz     # on one tree
    PYTHONPATH=src python scripts/ladder_fingerprint.py --compare before.npz  # on another

Runs :func:`amorsyn.judge.verify.synthesize_verified` as the studio's verify request does (the
shipped ``soft-robot`` model, its companion surrogate, the compiled FEM, the default budget of 20
true simulations and 1 s), one goal per call, for the verify drags of
``benchmarks/studio_latency.py`` and a few goals beside the obstacle that climb the ladder further;
and first without a time budget, whose answers cannot depend on the machine's speed (which
also warms the FEM and the networks, as the studio's start does). Saves
every design, realization and verdict, or compares them with ``np.array_equal`` against a saved
file (a change of arithmetic anywhere in the ladder shows as a difference).
"""

from __future__ import annotations

import argparse
import math
import sys

import numpy as np


def goals() -> np.ndarray:
    """The benchmark's verify drags (its ``drag_goal(7 k + 3)``), then targets beside the obstacle."""
    drags = []
    for k in range(16):
        a = 0.35 + 0.02 * ((7 * k + 3) % 120)
        drags.append([6.5 * math.cos(a) + 0.25, 4.0 + 4.5 * math.sin(a), -2.5, 4.5])
    hard = [[-2.5, 6.2, -2.5, 4.5], [-1.0, 5.5, -2.0, 4.0], [0.5, 9.0, 0.0, 5.5], [-4.0, 3.0, -2.0, 4.5]]
    return np.array(drags + hard, dtype=np.float64)


def run() -> dict[str, np.ndarray]:
    from amorsyn.applications.studio.engine import Engine, limit_threads

    limit_threads()
    engine = Engine()
    entry = engine.model("soft-robot")
    out: dict[str, list] = {}
    for seconds in (None, 1.0):  # untimed first: the timed calls run warm, as the studio's
        label = "timed" if seconds is not None else "untimed"
        from amorsyn.judge.verify import synthesize_verified

        for i, g in enumerate(goals()):
            result = synthesize_verified(
                entry.problem,
                entry.encoder,
                g[None],
                surrogate=engine.surrogate(entry),
                budget_sims=20,
                budget_seconds=seconds,
            )
            row = {
                "theta": result.theta,
                "u": result.u,
                "passed": result.passed,
                "true_cost": result.true_cost,
                "primary": result.primary,
                "simulations": result.simulations,
                "rung": np.array(result.rung),
                "stopped": np.array(result.stopped),
                "records": np.array([(r.rung, r.tried, r.passed, r.simulations) for r in result.records], dtype=str),
            }
            for key, value in row.items():
                out.setdefault(f"{label}/{key}", []).append(value)
            print(f"{label} goal {i}: {result.rung[0]} {result.stopped[0]} sims {int(result.simulations[0])}")
    return {k: np.stack(v) if k.split("/")[1] != "records" else np.array(v, dtype=object) for k, v in out.items()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    group = parser.add_mutually_exclusive_group(required=True)
    group.add_argument("--save", help="write the results to this .npz")
    group.add_argument("--compare", help="compare the results with this .npz")
    args = parser.parse_args()
    results = run()
    if args.save:
        np.savez(args.save, **results)
        print(f"saved {len(results)} arrays to {args.save}")
        return
    saved = np.load(args.compare, allow_pickle=True)
    differ = [k for k in results if k not in saved or not _equal(results[k], saved[k])]
    differ += [k for k in saved.files if k not in results]
    if differ:
        sys.exit(f"differ: {', '.join(differ)}")
    print(f"all {len(results)} arrays identical (np.array_equal, NaN equal to NaN)")


def _equal(a: np.ndarray, b: np.ndarray) -> bool:
    if a.dtype == object or b.dtype == object:
        return len(a) == len(b) and all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))
    return bool(np.array_equal(a, b, equal_nan=a.dtype.kind == "f"))


if __name__ == "__main__":
    main()
