"""How far a latent design space reaches on Beams2D: the best any encoder in it could do.

    python benchmarks/engibench_latent_reach.py --run runs/beams2d-latent [--k 16,32,64,128] [--trust 3]
        [--heldout results/engibench-beams2d/heldout.npz]

The held-out optimizer designs of ``--heldout`` are projected onto the first k principal
directions of the training designs of a ``benchmarks/engibench_beams2d.py`` run (its data less the
last tenth, as the benchmark splits them), the coordinates clipped to ``--trust`` spreads, and
thresholded, budgeted and filtered as ``architecture.latent`` does
(:class:`amorsyn.nn.latent.LatentDecoder` inside :class:`amorsyn.nn.budget.BudgetedDecoder`). Each
is judged by EngiBench's compliance under its condition. Prints, per k, the share of the data's
variance the directions explain and the median and 90th percentile of compliance over the
optimizer's own: how close an encoder in that space could come, were it to find those designs.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch

import amorsyn.data as data
from amorsyn.adapters.engibench.problem import Beams2D
from amorsyn.nn.budget import BudgetedDecoder
from amorsyn.nn.latent import LatentDecoder, PCADesignSpace


def reached(
    space: PCADesignSpace, designs: np.ndarray, conditions: np.ndarray, trust: float, sharpness: float, names: list[str]
) -> np.ndarray:
    """The designs of ``space`` nearest ``designs``, through the output path of ``architecture.latent``:
    the coordinates clipped to ``trust`` spreads, then the decoder's logits, budget and filter."""
    g = torch.as_tensor(conditions, dtype=torch.float64)
    spread = trust * space.explained_variance.sqrt()
    z = torch.clamp(space.encode(torch.as_tensor(designs, dtype=torch.float64)), -spread, spread)
    decoder = LatentDecoder(g.shape[1], space, (), trust=trust, sharpness=sharpness)  # its MLP is unused
    output = BudgetedDecoder(decoder, names.index("volfrac"), radius_index=names.index("rmin"))
    with torch.no_grad():
        return output.filtered(output.raw_from_logits(decoder.logits_of(z), g), g).numpy()


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--run", type=Path, required=True, help="a benchmarks/engibench_beams2d.py run (its data)")
    parser.add_argument("--heldout", type=Path, default=Path("results/engibench-beams2d/heldout.npz"))
    parser.add_argument("--k", default="16,32,64,128", help="latent dimensions, comma-separated")
    parser.add_argument("--trust", type=float, default=3.0)
    parser.add_argument("--sharpness", type=float, default=12.0)
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    if not (args.run / "data").is_dir():
        parser.error(f"--run: {args.run} holds no data directory")
    if not args.heldout.is_file():
        parser.error(f"--heldout: no file {args.heldout}")
    dataset = data.load(args.run / "data")
    dataset = dataset.subset(np.flatnonzero(np.all(dataset.u > 0, axis=1)))
    train = dataset.subset(slice(0, len(dataset) - max(len(dataset) // 10, 1)))
    held = np.load(args.heldout)
    conditions, optimizer = held["conditions"].astype(np.float64), held["optimizer"].astype(np.float64)
    problem = Beams2D()
    reference = problem.simulate(optimizer, conditions).ravel()
    print(f"{len(conditions)} held-out optimizer designs, {len(train)} training designs of {args.run}")
    print("| k | variance explained | median | 90th percentile |")
    print("|---|---|---|---|")
    for k in (int(s) for s in args.k.split(",")):
        space = PCADesignSpace.fit(train.theta, k=k, dtype=torch.float64)
        designs = reached(space, optimizer, conditions, args.trust, args.sharpness, problem.condition_names)
        ratio = problem.simulate(designs, conditions).ravel() / reference
        median, q90 = np.nanmedian(ratio), np.nanquantile(ratio, 0.9)
        print(f"| {k} | {space.explained_variance_ratio:.3f} | {median:.3f} | {q90:.3g} |", flush=True)


if __name__ == "__main__":
    main()
