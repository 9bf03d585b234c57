"""Amortized synthesis on EngiBench Beams2D at every budget of true simulations.

    python benchmarks/engibench_anytime.py --out DIR [--test 200] [--validation 50]
        [--epochs 40] [--goals-per-epoch 2048] [--batch 16] [--lr 1e-3] [--lr-decay 0.93]
        [--arch budget+filter+load|budget+filter|budget+load|budget|penalty]
        [--budgets 2,4,6,10,20,40] [--engiopt 1]
        [--surrogate-run DIR2] [--surrogate-rows encoder,encoder-pessimistic3,encoder-refined]
        [--steps reference,train,validate,zero,anytime,engiopt,report,ship,export] [--export-to DIR3]

Each step keeps its result in DIR and a rerun resumes after the last one finished (the reference,
the updates and the warm-started runs in chunks of conditions, the training from its last epoch):

* ``reference``: EngiBench's ``optimize`` (Beams2D v1, up to 100 iterations) on the held-out
  conditions (``--test``, drawn from the held-out seed of ``benchmarks/engibench_beams2d.py``)
  and on ``--validation`` conditions of their own seed, on which every choice below is made
  (never on the held-out ones). Its design after K iterations is kept for each K of
  ``--budgets``: the optimizer stopped at K simulations from its own start (``optimize`` with
  ``max_iter = K`` returns exactly that design; a test checks it).
* ``train``: the exact-gradient route's network: a convolutional decoder goal -> raw densities
  whose filtered densities (radius rmin) hold the volume fraction exactly
  (``amorsyn.nn.budget.BudgetedDecoder``), reading the goal beside the node and direction of
  EngiBench's load (``amorsyn.adapters.engibench.beams2d_load``), trained through the
  compliance's adjoint on freshly drawn conditions; every solve counted. ``--arch`` picks the
  ablations' networks, ``validate`` judges one on the validation conditions alone.
* ``zero``: its designs for every held-out condition in one timed batch.
* ``anytime``: from its raw densities blended with the optimizer's uniform start,
  ``(1 - alpha) x_net + alpha volfrac``, K iterations of the optimizer's own update
  (``amorsyn.adapters.engibench.beams2d_oc``) for each K of ``--budgets``; alpha per K is the
  best of 0, 0.1, ..., 1 on the validation conditions (1 is the optimizer's own start).
* ``engiopt``: EngiOpt's protocol on the held-out conditions inside its grid (volfrac 0.15-0.40):
  EngiBench's ``optimize`` warm-started from each zero-simulation design for its full run.
* ``report``: ``results.json``, ``results.md``, ``anytime.png``, ``heldout.npz`` and ``heldout.json``;
  with ``--surrogate-run``, the surrogate route's row is the one of ``--surrogate-rows`` best on
  the validation conditions.
* ``ship``: the network into the package's shipped models as ``engibench-beams2d``; ``export``: the
  held-out reference as ``--export-to``'s ``optimizer.npy``, which ``benchmarks/engibench_beams2d.py``
  then need not make again.

Every design is judged by EngiBench's own ``simulate`` and ``check_constraints`` under its condition.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch

from amorsyn.adapters.engibench import beams2d_oc
from amorsyn.adapters.engibench.problem import Beams2D
from amorsyn.config import TrainConfig
from amorsyn.data.dataset import Dataset
from amorsyn.data.files import atomic_save_npy, atomic_write_bytes, atomic_write_text
from amorsyn.judge.refine import tune_through_true_gradients
from amorsyn.progress import progress as bar
from amorsyn.store.checkpoints import load_model, save_model

sys.path.insert(0, str(Path(__file__).parent))
from engibench_anytime_report import (
    checkerboard_index,
    inputs_digest,
    is_cached,
    judged,
    npz_bytes,
    ratio_stats,
    report,
)  # noqa: E402

PACKAGE_MODELS = Path(__file__).resolve().parents[1] / "src" / "amorsyn" / "store" / "shipped"
HELD_OUT_SEED = 10_000  # benchmarks/engibench_beams2d.py's held-out draw
VALIDATION_SEED = 20_000
CHUNK = 10
ENGIOPT_VOLFRAC = (0.15, 0.40)


def in_chunks(
    path: Path, n: int, keys: list[str], make, desc: str, inputs: tuple[np.ndarray, ...]
) -> dict[str, np.ndarray]:
    """Arrays over ``n`` rows made ``CHUNK`` rows at a time by ``make(rows)`` (a slice -> arrays by
    name) and kept in ``path/chunk-K.npz`` with a digest of the rows of ``inputs`` they were made
    from: a rerun reads the chunks written from the same inputs and makes the rest (any chunk
    lacking one of ``keys``, or made from other inputs: another network's designs, say)."""
    path.mkdir(parents=True, exist_ok=True)
    out: dict[str, list[np.ndarray]] = {key: [] for key in keys}
    for start in bar(range(0, n, CHUNK), desc=desc, unit="chunk"):
        rows = slice(start, min(start + CHUNK, n))
        file, digest = path / f"chunk-{start // CHUNK:04d}.npz", inputs_digest(*(x[rows] for x in inputs))
        if not is_cached(file, keys, digest):
            made = make(rows)
            arrays = {key: np.asarray(v) for key, v in made.items()}
            atomic_write_bytes(file, npz_bytes(**arrays, inputs_digest=digest))
        with np.load(file) as z:
            for key in keys:
                out[key].append(z[key])
    return {key: np.concatenate(v) for key, v in out.items()}


def conditions(problem: Beams2D, n: int, seed: int) -> np.ndarray:
    return problem.sample_conditions(n, np.random.default_rng(seed))


def reference(problem: Beams2D, c: np.ndarray, budgets: list[int], path: Path) -> dict[str, np.ndarray]:
    """The optimizer's full run and its design after each budget of iterations, chunk by chunk
    (``path/chunk-K.npz``), resuming after the last chunk written."""
    keys = ["final", "steps", "seconds", *(f"k{k}" for k in budgets)]

    def make(rows: slice) -> dict[str, list]:
        made: dict[str, list] = {key: [] for key in keys}
        for condition in c[rows]:
            t0 = time.perf_counter()
            final, history = problem.optimize_one(condition)
            made["seconds"].append(time.perf_counter() - t0)
            made["final"].append(final.astype(np.float32))
            made["steps"].append(len(history))
            for k in budgets:  # history[k] records the design after k updates
                design = problem.history_design(history[k]) if k < len(history) else final
                made[f"k{k}"].append(np.asarray(design, dtype=np.float32))
        return made

    return in_chunks(path, len(c), keys, make, f"optimizer on {path.name}", (c,))


ARCHITECTURES = {
    "budget+filter": {"budget": "volfrac", "filter_by": "rmin"},
    "budget": {"budget": "volfrac"},  # the volume met exactly, no filter
    "penalty": {},  # neither: the decoder's own box, the volume by the cost's penalty
    # given where EngiBench's load index really puts the load (``beams2d_load``); the last is the route's
    "budget+load": {"budget": "volfrac", "features": "load"},
    "budget+filter+load": {"budget": "volfrac", "filter_by": "rmin", "features": "load"},
}


def goal_rows(problem: Beams2D, n: int, seed: int) -> Dataset:
    """Rows that only say how many goals an epoch has (and standardize the network's input): the
    exact route draws fresh conditions each step and needs no stored designs."""
    g = conditions(problem, n, seed)  # designs at the volume fraction: where a plain decoder starts
    theta = np.ascontiguousarray(np.broadcast_to(g[:, :1, None].astype(np.float32), (n, *problem.design_shape)))
    return Dataset(theta, np.ones((n, 1)), g, np.arange(n))


def train(problem: Beams2D, out: Path, args: argparse.Namespace) -> tuple[torch.nn.Module, dict]:
    """The exact-gradient route's network, through the adjoint compliance on fresh conditions;
    ``out/exact.pt`` with its resume file, and the solves it cost in ``out/exact.json``."""
    path, record = out / "exact", out / "exact.json"
    if (path / "model.pt").is_file() and record.is_file():
        return load_model(path / "model.pt", problem)[0], json.loads(record.read_text())
    rows, val = goal_rows(problem, args.goals_per_epoch, 1), goal_rows(problem, args.val_goals, 2)
    architecture = ARCHITECTURES[args.arch]
    config = TrainConfig(
        epochs=args.epochs, batch_size=args.batch, lr=args.lr, lr_decay=args.lr_decay, architecture=architecture
    )
    torch.manual_seed(config.seed)  # the network's initial weights: PyTorch seeds each process at random
    encoder = problem.make_encoder(rows, **architecture)
    t0 = time.perf_counter()
    fit = tune_through_true_gradients(problem, encoder, rows, val, config, checkpoint=out / "exact.resume.pt")
    info = {
        "architecture": args.arch,
        "epochs": args.epochs,
        "goals_per_epoch": args.goals_per_epoch,
        "validation_goals": args.val_goals,
        "training_simulations": args.epochs * (args.goals_per_epoch + args.val_goals),
        "batch": args.batch,
        "lr": args.lr,
        "lr_decay": args.lr_decay,
        "seconds": time.perf_counter() - t0,
        "history": fit.history,
        "best_epoch": fit.best_epoch,
    }
    save_model(
        path,
        fit.model,
        problem=problem,
        role="encoder",
        train_config=dataclasses.asdict(config),
        history=fit.history,
        architecture=architecture,
    )
    atomic_write_text(record, json.dumps(info, indent=1, default=float))
    return fit.model, info


def zero_simulation(model: torch.nn.Module, c: np.ndarray, out: Path) -> dict[str, np.ndarray | float]:
    """The network's designs and raw densities for every condition, its designs made in one timed batch."""
    path = out / "exact-zero.npz"
    if not path.is_file():
        g = torch.as_tensor(c, dtype=torch.float32)
        with torch.no_grad():
            model(g[:2])  # warm-up: first calls pay for allocation
            t0 = time.perf_counter()
            designs = model(g)
            seconds = (time.perf_counter() - t0) / len(c)
            raw = model.raw(g)
        atomic_write_bytes(path, npz_bytes(designs=designs.numpy(), raw=raw.numpy(), seconds=np.array(seconds)))
    with np.load(path) as z:
        return {"designs": z["designs"], "raw": z["raw"], "seconds": float(z["seconds"])}


ALPHAS = tuple(round(a, 2) for a in np.linspace(0.0, 1.0, 11))
"""Blends of the start tried on the validation conditions: the optimizer starts from
``(1 - alpha) x_net + alpha volfrac`` (alpha 1: its own start, exactly)."""


def key(alpha: float, k: int) -> str:
    return f"a{alpha:.2f}_k{k}"


def anytime(
    problem: Beams2D, c: np.ndarray, raw: np.ndarray, plan: dict[float, list[int]], path: Path
) -> dict[str, np.ndarray]:
    """The optimizer's own update started from the network's raw densities blended with the
    uniform start, ``(1 - alpha) x_net + alpha volfrac`` (which keeps the volume), for each alpha
    of ``plan`` and each of its budgets K: the design after K updates (as EngiBench's optimizer
    stopped at K returns it) and the simulations used, chunk by chunk."""
    from engibench.problems.beams2d.backend import design_to_image, image_to_design

    designs = [key(a, k) for a, ks in plan.items() for k in ks]
    keys = designs + [f"sims_{name}" for name in designs]
    names = problem.condition_names

    def make(rows: slice) -> dict[str, list]:
        made: dict[str, list] = {name: [] for name in keys}
        for condition, r in zip(c[rows], raw[rows], strict=True):
            named = dict(zip(names, condition, strict=True))
            for alpha, budgets in plan.items():
                x = (1.0 - alpha) * image_to_design(np.asarray(r, dtype=np.float64)) + alpha * named["volfrac"]
                x_phys = beams2d_oc.filtered(x, 100, 50, named["rmin"])
                kept: dict[int, tuple[np.ndarray, int]] = {}
                for step, (_, phys, _, change) in enumerate(beams2d_oc.updates(x, x_phys, named), 1):
                    done = change <= beams2d_oc.MIN_CHANGE  # EngiBench's optimizer stops here too
                    for k in budgets:
                        if k not in kept and (step == k or done):
                            kept[k] = (phys.copy(), step)
                    if len(kept) == len(budgets):
                        break
                for k in budgets:
                    made[key(alpha, k)].append(design_to_image(kept[k][0]).astype(np.float32))
                    made[f"sims_{key(alpha, k)}"].append(kept[k][1])
        return made

    return in_chunks(path, len(c), keys, make, f"update from the network on {path.name}", (c, raw))


def chosen_blends(problem: Beams2D, c: np.ndarray, polished: dict, c_ref: np.ndarray, budgets: list[int], cache: Path):
    """For each budget, the blend whose median compliance ratio on the validation conditions is
    lowest (ties: the larger alpha, nearer the optimizer's own start); with every ratio."""
    table, chosen = {}, {}
    for k in budgets:
        medians = {}
        for alpha in ALPHAS:
            j = judged(problem, polished[key(alpha, k)], c, cache / f"validation-{key(alpha, k)}.npz")
            medians[alpha] = ratio_stats(j["compliance"], c_ref)["median"]
        table[k] = medians
        chosen[k] = min(sorted(ALPHAS, reverse=True), key=lambda a: medians[a])
    return chosen, table


def engiopt(problem: Beams2D, c: np.ndarray, starts: np.ndarray, path: Path) -> dict[str, np.ndarray]:
    """EngiOpt's protocol: EngiBench's ``optimize`` warm-started from each design for its full run;
    the compliance of every step it simulated (NaN-padded) and its final design, chunk by chunk."""

    def make(rows: slice) -> dict[str, np.ndarray]:
        history, finals = np.full((len(c[rows]), 101), np.nan), []
        for i, (condition, design) in enumerate(zip(c[rows], starts[rows], strict=True)):
            final, steps = problem.optimize_one(condition, start=np.clip(np.asarray(design, dtype=np.float64), 0, 1))
            values = [float(np.asarray(s.obj_values).reshape(-1)[0]) for s in steps]
            history[i, : len(values)] = values
            finals.append(final.astype(np.float32))
        return {"history": history, "final": np.asarray(finals)}

    return in_chunks(path, len(c), ["history", "final"], make, f"warm-started full runs on {path.name}", (c, starts))


def network_judged(problem: Beams2D, network: torch.nn.Module, c: np.ndarray, cache: Path) -> dict[str, np.ndarray]:
    """A network's designs for conditions ``c``, clipped to [0, 1] and judged by EngiBench (kept in ``cache``)."""
    with torch.no_grad():
        designs = network(torch.as_tensor(c, dtype=torch.float32)).double().numpy()
    return judged(problem, np.clip(designs, 0, 1), c, cache)


def surrogate_route_designs(
    problem: Beams2D, run: Path | None, rows: list[str], val_c: np.ndarray, val_optimizer: np.ndarray, cache: Path
) -> tuple[str | None, np.ndarray | None, dict[str, float]]:
    """The surrogate route's zero-simulation designs of a ``benchmarks/engibench_beams2d.py`` run
    on the same held-out conditions: of its rows ``rows``, the one whose network's designs have the
    lowest median compliance ratio on the validation conditions (never the held-out ones).
    (row, its held-out designs, each row's validation median); (None, None, {}) without a run."""
    if run is None:
        return None, None, {}
    medians = {}
    for row in rows:
        # the refined encoder is kept beside its refined surrogate
        checkpoint = run / ("refined/encoder" if row == "encoder-refined" else row) / "model.pt"
        if not (run / f"{row}.npy").is_file() or not checkpoint.is_file():
            raise SystemExit(f"--surrogate-run: {run} has no row {row!r} (run benchmarks/engibench_beams2d.py first)")
        network = load_model(checkpoint, problem)[0]
        ours = network_judged(problem, network, val_c, cache / f"validation-surrogate-{row}.npz")
        medians[row] = ratio_stats(ours["compliance"], val_optimizer)["median"]
    best = min(rows, key=lambda r: medians[r])
    return best, np.load(run / f"{best}.npy").astype(np.float32), medians


def ship(out: Path, info: dict, name: str = "engibench-beams2d") -> None:
    """The trained network into the package's shipped models, with its provenance."""
    from amorsyn.store.environment import environment, source_revision

    target = PACKAGE_MODELS / name / "encoder"
    atomic_write_bytes(target / "model.pt", (out / "exact" / "model.pt").read_bytes())
    results = json.loads((out / "results.json").read_text()) if (out / "results.json").is_file() else {}
    recipe = json.loads((out / "exact" / "run.json").read_text())["train_config"]
    provenance = {
        "problem": "engibench:beams2d",
        "method": "exact-amortized",
        "route": "exact-gradient: trained through Beams2D's adjoint compliance, every solve counted",
        "training": {k: v for k, v in info.items() if k != "history"},
        "evaluation": next((r for r in results.get("zero_simulations", []) if r["method"] == "exact-amortized"), None),
        "made_in": {
            "environment": environment(),
            "source": source_revision(),
            "command": [
                "python benchmarks/engibench_anytime.py --out runs/anytime --steps reference,train --epochs "
                f"{info['epochs']} --goals-per-epoch {info['goals_per_epoch']} --val-goals {info['validation_goals']} "
                f"--batch {recipe['batch_size']} --lr {recipe['lr']:g} --lr-decay {recipe['lr_decay']:g}",
                "python benchmarks/engibench_anytime.py --out runs/anytime --steps ship",
            ],
        },
    }
    atomic_write_text(target / "provenance.json", json.dumps(provenance, indent=1, default=float))
    print(f"shipped {name}: {target}", flush=True)


def validate(problem: Beams2D, model: torch.nn.Module, budgets: list[int], args: argparse.Namespace) -> None:
    """The network's zero-simulation designs on the validation conditions, judged: ``validation.json``."""
    c = conditions(problem, args.validation, VALIDATION_SEED)
    ref = reference(problem, c, budgets, args.reference_dir or args.out / "validation")
    with torch.no_grad():
        designs = model(torch.as_tensor(c, dtype=torch.float32)).double().numpy()
    optimizer = judged(problem, ref["final"], c, args.out / "judged" / "validation-optimizer.npz")
    ours = judged(problem, np.clip(designs, 0, 1), c, args.out / "judged" / f"validation-{args.arch}.npz")
    result = {
        "architecture": args.arch,
        **ratio_stats(ours["compliance"], optimizer["compliance"]),
        "violation_rate": float(ours["violates"].mean()),
        "checkerboard_index": checkerboard_index(designs),
        "checkerboard_index_optimizer": checkerboard_index(ref["final"]),
    }
    atomic_write_text(args.out / "validation.json", json.dumps(result, indent=1))
    print(json.dumps(result), flush=True)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--test", type=int, default=200)
    parser.add_argument("--validation", type=int, default=50)
    parser.add_argument("--budgets", default="2,4,6,10,20,40")
    parser.add_argument("--steps", default="reference,train")
    parser.add_argument("--epochs", type=int, default=40)
    parser.add_argument(
        "--arch", choices=sorted(ARCHITECTURES), default="budget+filter+load", help="the network (ablations)"
    )
    parser.add_argument("--goals-per-epoch", type=int, default=2048)
    parser.add_argument("--val-goals", type=int, default=64)
    parser.add_argument("--batch", type=int, default=16)
    parser.add_argument("--lr", type=float, default=1e-3)
    parser.add_argument("--lr-decay", type=float, default=0.93)
    parser.add_argument("--max-iter", type=int, default=None, help="the optimizer's iterations (EngiBench's 100)")
    parser.add_argument("--engiopt-starts", default="exact,surrogate", help="engiopt: whose designs start it")
    parser.add_argument("--export-to", type=Path, default=None, help="export: that run's directory")
    parser.add_argument("--reference-dir", type=Path, default=None, help="validate: another run's validation reference")
    parser.add_argument("--engiopt", type=int, default=1, help="1: EngiOpt's protocol rows (full warm-started runs)")
    parser.add_argument("--surrogate-run", type=Path, default=None, help="a benchmarks/engibench_beams2d.py run")
    parser.add_argument(
        "--surrogate-rows",
        default="encoder,encoder-pessimistic3,encoder-refined",
        help="its surrogate-route rows; the best on the validation conditions is the route's",
    )
    args = parser.parse_args(argv)
    args.held_out_seed, args.validation_seed = HELD_OUT_SEED, VALIDATION_SEED
    args.argv = list(sys.argv[1:] if argv is None else argv)
    torch.set_num_threads(1)
    budgets = [int(k) for k in args.budgets.split(",")]
    problem = Beams2D(max_iter=args.max_iter)
    steps = set(args.steps.split(","))
    if "reference" in steps:
        reference(problem, conditions(problem, args.validation, VALIDATION_SEED), budgets, args.out / "validation")
        reference(problem, conditions(problem, args.test, HELD_OUT_SEED), budgets, args.out / "reference")
    if "export" in steps:  # the held-out reference into a benchmarks/engibench_beams2d.py directory
        ref = reference(problem, conditions(problem, args.test, HELD_OUT_SEED), budgets, args.out / "reference")
        target = args.export_to
        target.mkdir(parents=True, exist_ok=True)
        atomic_save_npy(target / "optimizer.npy", ref["final"].astype(np.float64))
        timing = {"seconds_per_design": float(np.mean(ref["seconds"]))}
        atomic_write_text(target / "optimizer.seconds.json", json.dumps(timing))
    if steps & {"train", "validate", "ship", "zero", "anytime", "engiopt", "report"}:
        model, info = train(problem, args.out, args)
    if "ship" in steps:
        ship(args.out, info)
    if "validate" in steps:  # the network alone on the validation conditions (ablations)
        validate(problem, model, budgets, args)
    if not steps & {"zero", "anytime", "engiopt", "report"}:
        return
    test_c, val_c = conditions(problem, args.test, HELD_OUT_SEED), conditions(problem, args.validation, VALIDATION_SEED)
    ref = reference(problem, test_c, budgets, args.out / "reference")
    val_ref = reference(problem, val_c, budgets, args.out / "validation")
    val_optimizer = judged(problem, val_ref["final"], val_c, args.out / "judged" / "validation-optimizer.npz")
    zero = zero_simulation(model, test_c, args.out)
    val_zero = zero_simulation(model, val_c, args.out / "validation")
    if steps & {"anytime", "report"}:
        val_polished = anytime(
            problem, val_c, val_zero["raw"], {a: budgets for a in ALPHAS}, args.out / "validation" / "anytime"
        )
        blends, blend_table = chosen_blends(
            problem, val_c, val_polished, val_optimizer["compliance"], budgets, args.out / "judged"
        )
        plan: dict[float, list[int]] = {}
        for k, alpha in blends.items():
            plan.setdefault(alpha, []).append(k)
        polished = anytime(problem, test_c, zero["raw"], plan, args.out / "anytime")
    args.surrogate_row, surrogate, args.surrogate_medians = surrogate_route_designs(
        problem,
        args.surrogate_run,
        args.surrogate_rows.split(","),
        val_c,
        val_optimizer["compliance"],
        args.out / "judged",
    )
    inside = np.flatnonzero(test_c[:, 0] <= ENGIOPT_VOLFRAC[1])  # EngiOpt's grid: volfrac 0.15-0.40
    if steps & {"engiopt", "report"} and args.engiopt:
        runs = {}
        if "exact" in args.engiopt_starts.split(","):
            runs["exact-amortized"] = engiopt(
                problem, test_c[inside], zero["designs"][inside], args.out / "engiopt-exact"
            )
        if surrogate is not None and "surrogate" in args.engiopt_starts.split(","):
            runs["surrogate-route"] = engiopt(
                problem, test_c[inside], surrogate[inside], args.out / "engiopt-surrogate"
            )
    if "report" in steps:
        report(
            problem,
            args,
            budgets,
            test_c,
            val_c,
            ref,
            val_ref,
            zero,
            val_zero,
            polished,
            (blends, blend_table),
            surrogate,
            info,
            inside,
            runs if args.engiopt else {},
        )


if __name__ == "__main__":
    sys.exit(main())
