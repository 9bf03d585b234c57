"""Cost of one Adam step at the paper's batch size, and what fused Adam and ensembles save.

    python benchmarks/training_step.py [soft-robot] [--batch 8] [--steps 1000] [--members 1,4,12]
    python benchmarks/training_step.py extruder-path --option iterations=60 --samples 600 \
        --fit-samples 512 --steps 200 --members 1,5,15

Prints milliseconds per step for the problem's surrogate, encoder (through a frozen surrogate) and
direct-learning network at ``--batch`` with the projected minutes per model for the `paper`
preset's 200 epochs, the same step with PyTorch's fused Adam beside it; then whole one-epoch
encoder fits: the lone fit (plain and fused Adam: the baseline, measured in the same run) and
``amorsyn.fit.ensemble.fit_ensemble`` with M members, in ms per model-step. Batch size, schedule and
weights are the problem's `paper` preset's (``--batch`` overrides the batch). The soft-robot networks
are tiny, so a lone step costs per-call overhead more than arithmetic; an ensemble shares it.
Last, one fused Adam step on a state most of which has decayed to subnormal floats, as happens
late in a 200-epoch schedule, without and with subnormals flushed to zero.
"""

from __future__ import annotations

import argparse
import copy
import time

import numpy as np
import torch

from amorsyn.cli.commands import UsageError, problem_overrides  # the CLI's own --option parsing
from amorsyn.data.dataset import Dataset
from amorsyn.nn.nets import frozen
from amorsyn.problem.protocols import training_goals
from amorsyn.problem.registry import make_problem


def _steps(step, n: int) -> float:
    for _ in range(20):
        step()
    t0 = time.perf_counter()
    for _ in range(n):
        step()
    return (time.perf_counter() - t0) / n * 1e3


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("problem", nargs="?", default="soft-robot")
    parser.add_argument("--batch", type=int, help="default: the paper preset's encoder batch size")
    parser.add_argument("--steps", type=int, default=1000)
    parser.add_argument("--samples", type=int, default=4352, help="simulated samples (fits: train + rest as val)")
    parser.add_argument("--members", default="1,4,12")
    parser.add_argument("--fit-samples", type=int, default=4096, help="training samples of the whole-fit rows")
    parser.add_argument(
        "--option",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="problem option (e.g. iterations=60: quick random extruder paths; speed only)",
    )
    args = parser.parse_args()
    torch.set_num_threads(1)
    try:
        options = problem_overrides(args)
    except UsageError as e:
        raise SystemExit(f"error: {e}") from None
    problem = make_problem(args.problem, **options)
    paper = problem.presets["paper"]
    args.batch = args.batch or paper.encoder.batch_size
    rng = np.random.default_rng(0)
    theta = problem.sample(args.samples, rng)
    u = problem.simulate(theta)
    data = Dataset(theta, u, problem.goal(theta, u, rng), np.arange(len(theta)))
    f = torch.get_default_dtype()
    th, uu, gg = (torch.as_tensor(a, dtype=f) for a in (data.theta, data.u, data.g))
    gen = torch.Generator().manual_seed(0)
    surrogate = problem.make_surrogate(data)

    def rows() -> torch.Tensor:
        return torch.randint(0, len(th), (args.batch,), generator=gen)

    def trainer(model, loss, fused=False):
        opt = torch.optim.Adam(model.parameters(), 1e-3, fused=fused)

        def step():
            value = loss()
            opt.zero_grad(set_to_none=True)
            value.backward()
            opt.step()

        return step

    def surrogate_loss():
        r = rows()
        return (surrogate(th[r]) - uu[r]).pow(2).flatten(1).mean(1).mean()

    fixed = frozen(copy.deepcopy(surrogate))
    encoder, direct = problem.make_encoder(data), problem.make_encoder(data)

    def encoder_loss():
        r = rows()
        goals = training_goals(problem, th[r], uu[r], gg[r], gen, supervised=False)
        designs = encoder(goals)
        return problem.cost(designs, fixed(designs), goals).mean()

    def direct_loss():
        r = rows()
        goals = training_goals(problem, th[r], uu[r], gg[r], gen, supervised=True)
        designs = direct(goals)
        return ((designs - th[r]).pow(2).flatten(1).sum(1) + problem.reg_weight * problem.regularizer(designs)).mean()

    steps_per_model = paper.encoder.epochs * int(np.ceil(paper.split[0] / args.batch))
    print(f"{args.problem}, batch {args.batch}, {args.steps} steps each, one thread")
    for name, model, loss in (
        ("surrogate", surrogate, surrogate_loss),
        ("encoder", encoder, encoder_loss),
        ("direct-learning", direct, direct_loss),
    ):
        ms = _steps(trainer(model, loss), args.steps)
        projection = f", {ms * steps_per_model / 6e4:.0f} min per paper-preset model" if steps_per_model else ""
        # the candidate speed-up, measured beside the baseline in the same run (amorsyn trains with
        # the default single-tensor Adam; fused Adam changes the trained weights' rounding)
        fused = _steps(trainer(copy.deepcopy(model), loss, fused=True), args.steps)
        print(f"  {name}: {ms:.2f} ms per step{projection}; with fused Adam {fused:.2f} ms ({fused / ms:.2f}x)")

    # The engine the `paper` preset trains with: whole one-epoch fits, lone (the baseline, plain and
    # fused Adam) and as ensembles of M encoders through their surrogates (amorsyn.fit.ensemble).
    from amorsyn.fit.ensemble import Member, fit_ensemble
    from amorsyn.fit.train import TrainConfig, fit_encoder

    n_fit = min(len(data), args.fit_samples)
    train, val = data.subset(slice(0, n_fit)), data.subset(slice(n_fit, len(data)))
    steps = int(np.ceil(n_fit / args.batch))
    config = TrainConfig(epochs=1, batch_size=args.batch, lr=1e-3, lr_decay=0.98)

    def per_step(fit) -> float:
        t0 = time.perf_counter()
        fit()
        return (time.perf_counter() - t0) / steps * 1e3

    print(f"  whole encoder fits, one epoch of {n_fit} samples ({steps} steps), ms per model-step:")
    lone = per_step(lambda: fit_encoder(problem, fixed, train, val, config, progress=False))
    lone_fused = per_step(
        lambda: fit_encoder(problem, fixed, train, val, config.replace(fused_adam=True), progress=False)
    )
    print(f"    lone fit: {lone:.2f} (plain Adam), {lone_fused:.2f} (fused Adam, {lone_fused / lone:.2f}x)")
    weights = paper.reg_weights or (problem.default_reg_weight,)
    for k in (int(m) for m in args.members.split(",")):
        members = [
            Member(
                make_problem(args.problem, reg_weight=weights[i % len(weights)], **options),
                config.replace(seed=i, fused_adam=True),
                fixed,
            )
            for i in range(k)
        ]
        ms = per_step(lambda members=members: fit_ensemble("encoder", members, train, val, progress=False)) / k
        projection = f", {ms * steps_per_model / 6e4:.0f} min per paper-preset model" if steps_per_model else ""
        print(f"    ensemble of {k:>2}: {ms:.2f} ({ms / lone:.2f}x the plain lone fit){projection}")

    # Late in a long schedule: Adam's moments of inactive weights have decayed below float32's
    # normal range (71 % of a paper-preset surrogate's Adam state after 164 epochs, zero gradients
    # keep decaying them); one fused step on such a state, without and with subnormals flushed.
    from amorsyn.fit.train import denormals_flushed

    params = [
        torch.zeros(p.shape, requires_grad=True) for p in problem.make_encoder(data).parameters() for _ in range(12)
    ]
    opt = torch.optim.Adam(params, 1e-3, fused=True)
    for p in params:
        p.grad = torch.zeros_like(p)
    opt.step()
    generator = torch.Generator().manual_seed(0)
    for state in opt.state.values():
        for key in ("exp_avg", "exp_avg_sq"):
            decayed = torch.rand(state[key].shape, generator=generator) < 0.7
            state[key][decayed] = 1e-39  # subnormal
    timing = {}
    for flush in (False, True):
        with denormals_flushed(flush):
            timing[flush] = _steps(opt.step, max(args.steps // 10, 20))
            for state in opt.state.values():  # the flushed run zeroes them: restore for the next
                for key in ("exp_avg", "exp_avg_sq"):
                    state[key][state[key] == 0] = 1e-39
    print(
        f"  fused Adam step on 12 encoders' state, 70 % of it subnormal: {timing[False]:.2f} ms, "
        f"{timing[True]:.2f} ms with subnormals flushed ({timing[True] / timing[False]:.2f}x)"
    )


if __name__ == "__main__":
    main()
