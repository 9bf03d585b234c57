"""Where on Beams2D a method's zero-simulation designs fall short: their compliance over the
optimizer's, broken down by the load's direction and the volume fraction.

    python benchmarks/engibench_heldout_breakdown.py DESIGNS [DESIGNS ...]
        [--heldout results/engibench-beams2d/heldout.npz]

Each DESIGNS is a ``.npy`` of designs ``(n, 50, 100)`` for the held-out conditions of
``--heldout`` (a ``benchmarks/engibench_beams2d.py`` run's ``encoder-refined.npy``, say), or
``heldout.npz:KEY`` for one of that file's arrays. Every design is judged by EngiBench's
compliance under its condition, in float32 as the file keeps them; the degenerate condition
(load on a fixed degree of freedom, compliance 0) is left out. Prints, per file, the median, 10th
and 90th percentiles of the ratio, the share within 1.5x, and the median for vertical and
horizontal loads (where EngiBench's load index really puts them:
:mod:`amorsyn.adapters.engibench.beams2d_load`) and for volume fractions below and above 0.25.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from amorsyn.adapters.engibench.beams2d_load import load_place
from amorsyn.adapters.engibench.problem import Beams2D


def designs_of(spec: str, heldout: dict[str, np.ndarray]) -> np.ndarray:
    if spec.startswith("heldout.npz:"):
        key = spec.split(":", 1)[1]
        if key not in heldout:
            raise SystemExit(f"{spec}: the held-out file has no array {key!r} ({', '.join(heldout)})")
        return heldout[key]
    if not Path(spec).is_file():
        raise SystemExit(f"{spec}: no such file")
    return np.load(spec)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("designs", nargs="+", help="a .npy of designs, or heldout.npz:KEY")
    parser.add_argument("--heldout", type=Path, default=Path("results/engibench-beams2d/heldout.npz"))
    args = parser.parse_args(argv)
    if not args.heldout.is_file():
        parser.error(f"--heldout: no file {args.heldout}")
    with np.load(args.heldout) as z:
        heldout = {k: z[k] for k in z.files}
    conditions = heldout["conditions"].astype(np.float64)
    problem = Beams2D()
    reference = problem.simulate(heldout["optimizer"].astype(np.float64), conditions).ravel()
    nely, nelx = problem.design_shape
    vertical = load_place(conditions[:, problem.condition_names.index("forcedist")], nelx, nely)[2].numpy()
    low = conditions[:, problem.condition_names.index("volfrac")] < 0.25
    columns = ["median", "10th percentile", "90th percentile", "within 1.5x"]
    columns += ["vertical loads", "horizontal", "volfrac < 0.25", ">= 0.25"]
    print("| designs | " + " | ".join(columns) + " |")
    print("|---" * (len(columns) + 1) + "|")
    for spec in args.designs:
        designs = designs_of(spec, heldout)
        if designs.shape != heldout["optimizer"].shape:
            parser.error(f"{spec}: designs of shape {designs.shape}, not the held-out {heldout['optimizer'].shape}")
        ratio = problem.simulate(designs.astype(np.float32).astype(np.float64), conditions).ravel() / reference
        kept = np.isfinite(ratio)

        def median(mask: np.ndarray, ratio: np.ndarray = ratio, kept: np.ndarray = kept) -> str:
            return f"{np.median(ratio[mask & kept]):.3g}"

        q10, q90 = np.quantile(ratio[kept], [0.1, 0.9])
        cells = [median(kept), f"{q10:.3g}", f"{q90:.3g}", f"{np.mean(ratio[kept] < 1.5):.1%}"]
        cells += [median(vertical), median(~vertical), median(low), median(~low)]
        print(f"| {spec} | " + " | ".join(cells) + " |", flush=True)


if __name__ == "__main__":
    main()
