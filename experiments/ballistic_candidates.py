"""Several solutions per goal on the ball toy: does a 2-head encoder return both launch angles?

Trains a surrogate and a 2-candidate encoder on `ballistic`, then re-simulates both candidates for
goals across the middle 80 % of the reachable range with the true (closed-form) simulator and
prints, per head, the worst and mean relative landing error and how often the heads sit on
different branches. Target: both within 1 % for every such goal.

    python experiments/ballistic_candidates.py [--epochs 150] [--n 6000] [--refine-steps 20]

Answer (docs/notes/ballistic.md; ``--refine-steps 20``): yes. For 400 goals across the middle 80 % of
the reachable range the two candidates are the two different launch angles for 100 % of goals, and
both land within 0.37 % of the goal distance; without the BFGS steps 95.8 % of goals have both
within 1 % (worst 1.26 %).
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from amorsyn.data.dataset import Dataset
from amorsyn.fit.candidates import fit_candidates, ranked_candidates, refine_candidates
from amorsyn.fit.train import TrainConfig, fit_surrogate
from amorsyn.problems.ballistic import Ballistic


def dataset(problem: Ballistic, n: int, seed: int) -> Dataset:
    rng = np.random.default_rng(seed)
    theta = problem.sample(n, rng)
    u = problem.simulate(theta)
    return Dataset(theta, u, problem.goal(theta, u, rng), np.arange(n))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--n", type=int, default=6000)
    parser.add_argument("--epochs", type=int, default=150)
    parser.add_argument("--relax", type=float, default=None, help="weight of every head's cost (default: library's)")
    parser.add_argument("--refine-steps", type=int, default=0, help="BFGS steps through the surrogate per candidate")
    args = parser.parse_args()
    torch.set_num_threads(1)
    p = Ballistic()
    train, val = dataset(p, args.n, 0), dataset(p, 300, 1)
    cfg = TrainConfig(epochs=args.epochs, batch_size=32, lr=3e-3, lr_decay=0.95)
    t0 = time.perf_counter()
    surrogate = fit_surrogate(p, train, val, cfg, progress=False).model
    extra = {} if args.relax is None else {"relax": args.relax}
    model = fit_candidates(p, surrogate, train, val, cfg, k=2, progress=False, **extra).model
    seconds = time.perf_counter() - t0
    g = np.linspace(0.1, 0.9, 400)[:, None] * p.max_distance
    theta, _ = ranked_candidates(p, model, surrogate, g)  # (400, 2, 1), best first
    if args.refine_steps:
        theta, _ = refine_candidates(p, surrogate, g, theta, args.refine_steps)
    landing = p.simulate(theta.reshape(-1, 1)).reshape(len(g), 2)
    rel = np.abs(landing - g) / g
    low, high = p.analytic_angles(g[:, 0])
    on_low = np.abs(theta[:, :, 0] - low[:, None]) < np.abs(theta[:, :, 0] - high[:, None])
    both = np.mean(on_low[:, 0] != on_low[:, 1])
    print(f"trained in {seconds:.0f} s; goals in the middle 80 % of the range: {len(g)}")
    for k in range(2):
        print(f"  candidate {k + 1}: max relative error {rel[:, k].max():.4f}, mean {rel[:, k].mean():.4f}")
    print(f"  goals whose two candidates are the two different angles: {100 * both:.1f} %")
    print(f"  goals with both candidates within 1 %: {100 * np.mean((rel < 0.01).all(1)):.1f} %")


if __name__ == "__main__":
    main()
