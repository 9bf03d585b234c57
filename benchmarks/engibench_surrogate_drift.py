"""What refinement rounds did to a surrogate's judgement of the data it was first fitted on.

    python benchmarks/engibench_surrogate_drift.py --run runs/beams2d-latent

For a ``benchmarks/engibench_beams2d.py`` run with rounds, the first surrogate (``surrogate/``)
and the refined one (``refined/surrogate/``) predict the compliance of the data's validation
split (its last tenth, as the benchmark splits them: optimizer iterates never fitted on). Prints,
for each, the mean and median squared log error (the mean is the exploitation ratio's
denominator), the median signed log error (positive: rated worse than they are) and the shares
rated worse or better than they are by more than a factor e.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch

import amorsyn.data as data
from amorsyn.store.checkpoints import load_model


def log_errors(model: torch.nn.Module, theta: np.ndarray, g: np.ndarray, u: np.ndarray) -> np.ndarray:
    """log(predicted) - log(true) per design, in batches."""
    with torch.no_grad():
        parts = [
            model(torch.as_tensor(theta[i : i + 256], dtype=torch.float32), torch.as_tensor(g[i : i + 256]).float())
            for i in range(0, len(theta), 256)
        ]
    return np.log(torch.cat(parts).double().numpy()[:, 0]) - np.log(u[:, 0])


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--run", type=Path, required=True, help="a benchmarks/engibench_beams2d.py run with rounds")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    for part in ("data", "surrogate/model.pt", "refined/surrogate/model.pt"):
        if not (args.run / part).exists():
            parser.error(f"--run: {args.run} has no {part} (a run with --rounds)")
    dataset = data.load(args.run / "data")
    dataset = dataset.subset(np.flatnonzero(np.all(dataset.u > 0, axis=1)))
    val = dataset.subset(slice(len(dataset) - max(len(dataset) // 10, 1), None))
    print(f"{len(val)} validation designs of {args.run}")
    print("| surrogate | mean squared log error | median | median signed | rated worse by > e | better by > e |")
    print("|---|---|---|---|---|---|")
    for name in ("surrogate", "refined/surrogate"):
        model = load_model(args.run / name / "model.pt")[0]
        e = log_errors(model, val.theta, val.g, val.u)
        row = f"| {name} | {np.mean(e**2):.3g} | {np.median(e**2):.3g} | {np.median(e):+.2f} |"
        print(f"{row} {np.mean(e > 1):.1%} | {np.mean(e < -1):.1%} |", flush=True)


if __name__ == "__main__":
    main()
