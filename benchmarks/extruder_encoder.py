"""Speed of the extruder-path pipeline on one core: data, training, inference, direct-optimization.

Run from the repository root:

    python benchmarks/extruder_encoder.py [--real 100] [--paths 9000] [--epochs 1] [--do-goals 2]

Prints, each on one line:

* dataset throughput: GP sampling (``--iterations`` ESS updates) + design reparametrization +
  true simulation + goal, per path, and the projected time for 10,000 paths on 2 processes;
* surrogate and encoder training time for ``--epochs`` epochs on ``--paths`` training paths (the
  ``--real`` generated paths repeated: the cost of a step does not depend on the values), at the
  paper's one path per step, and the projection to 10 epochs;
* encoder inference seconds per path at batch 1 (median of 50 calls after a warm-up) and batched;
* direct-optimization seconds per path, BFGS (gtol 1e-7, ``--do-maxiter``) through the surrogate with
  the appendix's L_do and with the training cost L_g.

``--encoder RUN_DIR`` / ``--surrogate RUN_DIR`` time trained models instead of the ones fitted here
(speed does not depend on the weights, quality does: the Chamfer figures printed here are from
one-epoch models and only show that the pipeline runs).
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402
import torch  # noqa: E402

from amorsyn.data.dataset import Dataset  # noqa: E402
from amorsyn.fit.optimize import direct_optimize  # noqa: E402
from amorsyn.fit.train import TrainConfig, fit_encoder, fit_surrogate  # noqa: E402
from amorsyn.judge.evaluation import network_method, time_per_design  # noqa: E402
from amorsyn.problems.extruder_path.problem import ExtruderPath  # noqa: E402
from amorsyn.store.checkpoints import load_model  # noqa: E402


def tiled(data: Dataset, n: int) -> Dataset:
    rows = np.arange(n) % len(data)
    return Dataset(data.theta[rows], data.u[rows], data.g[rows], np.arange(n))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--real", type=int, default=100, help="paths generated for real")
    parser.add_argument("--iterations", type=int, default=1000, help="ESS updates per path (paper: 1000)")
    parser.add_argument("--paths", type=int, default=9000, help="training paths per epoch (paper: 9000)")
    parser.add_argument("--epochs", type=int, default=1)
    parser.add_argument("--batch-size", type=int, default=1, help="paths per Adam step (paper: 1)")
    parser.add_argument("--do-goals", type=int, default=2, help="goals solved by direct-optimization (0: skip)")
    parser.add_argument("--do-maxiter", type=int, default=1000, help="BFGS iteration cap")
    parser.add_argument("--encoder", help="encoder run directory to time instead of the one fitted here")
    parser.add_argument("--surrogate", help="surrogate run directory to time instead of the one fitted here")
    parser.add_argument("--skip-training", action="store_true", help="only with --encoder and --surrogate")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    torch.set_num_threads(1)
    problem = ExtruderPath(iterations=args.iterations)

    t0 = time.perf_counter()
    rng = np.random.default_rng(args.seed)
    theta = problem.sample(args.real, rng)
    t1 = time.perf_counter()
    u = problem.simulate(theta)
    g = problem.goal(theta, u, rng)
    t2 = time.perf_counter()
    per_path = (t2 - t0) / args.real
    print(
        f"data: {per_path:.3f} s/path ({(t1 - t0) / args.real:.3f} sampling, {(t2 - t1) / args.real * 1e3:.2f} ms "
        f"simulation + goal) = {1 / per_path:.1f} paths/s on one process; 10,000 paths on 2 processes: "
        f"{10000 * per_path / 2 / 60:.1f} min"
    )
    data = Dataset(theta, u, g, np.arange(args.real))
    val = data.subset(slice(0, min(50, args.real)))

    config = TrainConfig(epochs=args.epochs, batch_size=args.batch_size, lr=1e-3, lr_decay=0.95)
    if args.skip_training:
        if not (args.encoder and args.surrogate):
            parser.error("--skip-training needs --encoder and --surrogate")
    else:
        train = tiled(data, args.paths)
        fit = fit_surrogate(problem, train, val, config, progress=False)
        print(
            f"surrogate: {fit.seconds:.1f} s for {args.epochs} epoch(s) on {args.paths} paths, batch "
            f"{args.batch_size} ({fit.seconds / args.epochs / args.paths * 1e3:.2f} ms/path); 10 epochs: "
            f"{fit.seconds / args.epochs * 10 / 60:.1f} min"
        )
        surrogate = fit.model
        fit = fit_encoder(problem, surrogate, train, val, config, progress=False)
        print(
            f"encoder:   {fit.seconds:.1f} s for {args.epochs} epoch(s) on {args.paths} paths, batch "
            f"{args.batch_size} ({fit.seconds / args.epochs / args.paths * 1e3:.2f} ms/path); 10 epochs: "
            f"{fit.seconds / args.epochs * 10 / 60:.1f} min"
        )
        encoder = fit.model
    if args.surrogate:
        surrogate = load_model(args.surrogate, problem, role="surrogate")[0]
    if args.encoder:
        encoder = load_model(args.encoder, problem, role=("encoder", "direct-learning"))[0]

    synthesize = network_method(encoder)
    goals = np.concatenate([g] * max(1, -(-50 // len(g))))[:50]
    latency = time_per_design(synthesize, goals, repeats=50)
    t0 = time.perf_counter()
    synthesize(goals)
    batched = len(goals) / (time.perf_counter() - t0)
    print(f"encoder inference: {latency:.2e} s/path at batch 1 (median of 50), {batched:.0f} paths/s batched")

    for name, objective in (("L_do (lambda_do 6e-4)", problem.direct_optimization_problem()), ("L_g", problem)):
        if not args.do_goals:
            break
        t0 = time.perf_counter()
        result = direct_optimize(objective, surrogate, g[: args.do_goals], gtol=1e-7, maxiter=args.do_maxiter)
        seconds = (time.perf_counter() - t0) / args.do_goals
        chamfer = problem.chamfers(problem.simulate(result.theta), g[: args.do_goals])["chamfer"]
        print(
            f"direct-optimization {name}: {seconds:.1f} s/path, {result.iterations.mean():.0f} BFGS iterations "
            f"(converged {result.converged.sum()}/{args.do_goals}), true chamfer {chamfer.mean():.4f}"
        )


if __name__ == "__main__":
    main()
