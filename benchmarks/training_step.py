"""Cost of one Adam step at the paper's batch size, and whether training models as one ensemble helps.

    python benchmarks/training_step.py [soft-robot] [--batch 8] [--steps 1000] [--members 1,3,12]

Prints milliseconds per step for the problem's surrogate, encoder (through a frozen surrogate) and
direct-learning network at ``--batch``, the projected minutes per model for the `paper` preset's
200 epochs, the same step with PyTorch's fused Adam beside it, and, as the baseline it was measured against, ms per model-step when several
surrogates are trained as one ensemble: ``torch.func.vmap`` over stacked copies and hand-stacked
``baddbmm`` layers. The soft-robot networks are tiny, so a step costs per-call overhead more than
arithmetic; the ensemble rows show how much of it batching models together recovers.
"""

from __future__ import annotations

import argparse
import copy
import time

import numpy as np
import torch

from amorsyn.data import Dataset
from amorsyn.nets import frozen
from amorsyn.registry import make_problem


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
    parser.add_argument("--batch", type=int, default=8)
    parser.add_argument("--steps", type=int, default=1000)
    parser.add_argument("--samples", type=int, default=512, help="simulated samples to draw batches from")
    parser.add_argument("--members", default="1,3,12")
    args = parser.parse_args()
    torch.set_num_threads(1)
    problem = make_problem(args.problem)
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
        goals = problem.training_goals(th[r], uu[r], gg[r], gen, supervised=False)
        designs = encoder(goals)
        return problem.cost(designs, fixed(designs), goals).mean()

    def direct_loss():
        r = rows()
        goals = problem.training_goals(th[r], uu[r], gg[r], gen, supervised=True)
        designs = direct(goals)
        return ((designs - th[r]).pow(2).flatten(1).sum(1) + problem.reg_weight * problem.regularizer(designs)).mean()

    steps_per_model = 200 * int(np.ceil(36000 / args.batch)) if args.problem == "soft-robot" else None
    print(f"{args.problem}, batch {args.batch}, {args.steps} steps each, one thread")
    for name, model, loss in (("surrogate", surrogate, surrogate_loss), ("encoder", encoder, encoder_loss),
                              ("direct-learning", direct, direct_loss)):
        ms = _steps(trainer(model, loss), args.steps)
        projection = f", {ms * steps_per_model / 6e4:.0f} min per paper-preset model" if steps_per_model else ""
        # the candidate speed-up, measured beside the baseline in the same run (amorsyn trains with
        # the default single-tensor Adam; fused Adam changes the trained weights' rounding)
        fused = _steps(trainer(copy.deepcopy(model), loss, fused=True), args.steps)
        print(f"  {name}: {ms:.2f} ms per step{projection}; with fused Adam {fused:.2f} ms ({fused / ms:.2f}x)")

    from torch.func import functional_call, stack_module_state, vmap

    linear = [m for m in surrogate.modules() if isinstance(m, torch.nn.Linear)]
    print("  ensembles of surrogates (ms per model-step; plain training is the surrogate row above):")
    for k in (int(m) for m in args.members.split(",")):
        copies = [problem.make_surrogate(data) for _ in range(k)]
        params, buffers = stack_module_state(copies)
        skeleton = copy.deepcopy(copies[0]).to("meta")

        def member(p, b, x, y):
            return (functional_call(skeleton, (p, b), (x,)) - y).pow(2).flatten(1).mean(1)

        opt = torch.optim.Adam(list(params.values()), 1e-3)

        def vmapped(k=k, params=params, buffers=buffers, opt=opt):
            r = torch.randint(0, len(th), (k, args.batch), generator=gen)
            value = vmap(member)(params, buffers, th[r], uu[r]).mean(1).sum()
            opt.zero_grad(set_to_none=True)
            value.backward()
            opt.step()

        weights = [torch.randn(k, m.in_features, m.out_features, requires_grad=True) for m in linear]
        biases = [torch.zeros(k, 1, m.out_features, requires_grad=True) for m in linear]
        opt2 = torch.optim.Adam(weights + biases, 1e-3)
        flat_u = uu.reshape(len(uu), -1)

        def stacked(k=k, weights=weights, biases=biases, opt2=opt2):
            r = torch.randint(0, len(th), (k, args.batch), generator=gen)
            x = th[r].reshape(k, args.batch, -1)
            for i, (w, b) in enumerate(zip(weights, biases)):
                x = torch.baddbmm(b, x, w)
                if i < len(weights) - 1:
                    x = torch.relu(x)
            value = (x - flat_u[r]).pow(2).mean((1, 2)).sum()
            opt2.zero_grad(set_to_none=True)
            value.backward()
            opt2.step()

        print(f"    {k:>2} models: vmap {_steps(vmapped, args.steps) / k:.2f}, "
              f"baddbmm {_steps(stacked, args.steps) / k:.2f}")


if __name__ == "__main__":
    main()
