"""amorsyn on EngiBench Beams2D: amortized designs against EngiBench's own optimizer, on held-out conditions.

    python benchmarks/engibench_beams2d.py --out DIR [--runs 120] [--test 24] [--workers 2]
        [--scheduler tcp://HOST:PORT] [--epochs 30] [--max-iter 100] [--encoder-filter R]
        [--rounds 3] [--round-samples 600] [--true-steps 8] [--optimizer-sims 10]
        [--tune-from direct-learning] [--tune-epochs 4] [--tune-goals 2000] [--engibench-version 1]
        [--pessimism K] [--surrogates 4] [--projection B0,B1] [--conservative ALPHA] [--load-features]
        [--latent K] [--latent-trust T]

Every step keeps its result in DIR and a rerun resumes after the last finished one: the data
(``amorsyn.data.generate``: sharded, resumable, on local processes or a Dask cluster given with
``--scheduler``), the optimizer's designs for the held-out conditions, each network (its resume
file written every epoch), each method's designs.

Data: ``--runs`` optimizer runs on conditions drawn uniformly (volfrac 0.15-0.5, rmin 1.5-4,
forcedist 0-1, overhang off), every 5th step of each history and its last. Held out: ``--test``
conditions drawn from another seed; EngiBench's ``optimize`` is the reference on each.

EngiBench's Beams2D v1 (``--engibench-version 0``: v0, whose warm start keeps a density at 0 at 0;
a directory holds one version's run, and a rerun with the other is refused).

Methods, each judged by EngiBench's ``simulate`` and ``check_constraints`` under the condition:
* ``encoder``: the paper's method, a convolutional decoder trained through the convolutional
  surrogate (fitted on log compliance) on freshly drawn conditions each step;
  With ``--encoder-filter R`` its designs pass through the density filter of radius R that
  EngiBench's optimizer uses (no checkerboards);
* ``encoder-pessimisticK`` (with ``--pessimism K``): the encoder trained through ``--surrogates``
  surrogates fitted from successive seeds (the first is the encoder's), on their mean cost plus K
  times its spread (``amorsyn.fit.pessimism``), its exploitation ratio taken against their mean;
* ``encoder-conservativeA`` (with ``--conservative A``): the encoder trained through a surrogate
  fitted with COMs' conservative term of weight A (``amorsyn.fit.conservative``), its exploitation
  ratio taken against that surrogate;
* ``--projection B0,B1``: every encoder of the surrogate route density-filtered with radius
  ``--encoder-filter`` and Heaviside-projected, its sharpness growing from B0 to B1 over its epochs
  (``amorsyn.nn.projection``);
* ``--latent K`` (with ``--budgeted``): every encoder of the surrogate route outputs ``K``
  coordinates of the data's first ``K`` principal directions, each within ``--latent-trust``
  spreads of the data, instead of every density (``architecture.latent``;
  :class:`amorsyn.nn.latent.LatentDecoder`), then budgeted and filtered as before;
* ``encoder-refined``: after ``--rounds`` refinement rounds, each simulating the encoder's designs
  for ``--round-samples`` freshly drawn conditions (never the held-out ones) into the surrogate's
  data and fine-tuning both networks;
* ``encoder-refined+correctionsK``: K true-simulator corrections of 10 L-BFGS-B steps each through
  the surrogate (K + 1 simulations per condition);
* ``encoder-refined+true-optN``: N L-BFGS-B iterations through the true compliance with its
  adjoint gradient (one simulation per evaluation, counted);
* ``NAME+optimizerK``: EngiBench's own optimizer warm-started from the network's designs and
  stopped after K true simulations (v0's warm start solves the start once first, then one per iteration;
  fewer where it converges first, counted as used);
* ``engibench-optimizerK``: the optimizer from its own start (every density at the volume
  fraction) stopped after K iterations, one simulation each: the same budget without a network;
* ``direct-learning``: the same decoder trained supervised on the optimizer's final designs (the
  EngiOpt kind of baseline), on the same runs, and ``direct-learning+true-optN`` polished alike;
* ``NAME+true-tunedE``: each network of ``--tune-from`` fine-tuned for E epochs through the true
  compliance and its adjoint gradient (``amorsyn.judge.refine.tune_through_true_gradients``; one
  simulation per training and validation goal of every epoch, written in results.json), and
  polished like the others;
* ``nearest-neighbour``: the final design of the run whose condition is nearest (scaled);
* ``--load-features``: every network sees where EngiBench's load index really puts the load
  (``amorsyn.adapters.engibench.beams2d_load``: its node, which the third digit of forcedist can
  move into the beam, and its direction, which it can turn horizontal): ``features = "load"`` in
  the architecture of every surrogate (the elements at the load as image channels beside the
  design, the load's place and direction beside the conditions) and of every encoder and
  direct-learning decoder (the load's place and direction beside the goal); nearest-neighbour
  then measures distance in (volfrac, rmin, the load's column, row and direction);
* ``engibench-optimizer``: ``optimize`` itself.

Prints, per method: the median over conditions of its compliance / the optimizer's, its 90th
percentile, the share of conditions whose design violates a constraint, true simulations and
seconds per design, the speed-up over the optimizer measured in the same run, the median
compliance the true simulator and a surrogate give the same designs (the surrogate the row was
made through, else the last one of the route), the mean squared
distance of the designs to the optimizer's (summed over the densities) and, beside every row made
through a surrogate, its exploitation ratio (``amorsyn.judge.exploitation``: that surrogate's error in
log compliance at the row's designs over its error on the validation split, never fitted on;
over 2 the table says the row exploits it); writes DIR/results.json,
DIR/results.md and DIR/designs.png (the first four conditions' designs, a row per method).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

import amorsyn.data as data
from amorsyn.adapters.engibench.beams2d_load import load_key
from amorsyn.adapters.engibench.problem import Beams2D, Beams2DV0
from amorsyn.config import RefinementConfig
from amorsyn.data.dataset import Dataset
from amorsyn.data.files import atomic_save_npy, atomic_write_text
from amorsyn.fit.conservative import fit_conservative_surrogate
from amorsyn.fit.optimize import direct_optimize
from amorsyn.fit.pessimism import MeanSurrogate, fit_pessimistic_encoder
from amorsyn.fit.train import TrainConfig, fit_direct, fit_encoder, fit_surrogate
from amorsyn.judge.evaluation import nearest_neighbour_method, network_method
from amorsyn.judge.exploitation import describe, exploitation
from amorsyn.judge.refine import corrected_designs, refine_with_true_simulations, tune_through_true_gradients
from amorsyn.store.checkpoints import load_model, save_model

STRIDE = 5
HELD_OUT_SEED = 10_000


def held_out_conditions(problem: Beams2D, n: int) -> np.ndarray:
    """The ``n`` held-out conditions, drawn from their own seed (never the data's)."""
    return problem.sample_conditions(n, np.random.default_rng(HELD_OUT_SEED))


def final_designs(dataset: Dataset, shard_size: int) -> Dataset:
    """The last stored step of every optimizer run whose history is whole: rows of one run are
    contiguous with one goal; a shard ends when it is full, so its last run may be cut short and
    is left out (it is whole only where the shard ends with it by chance)."""
    g, index = dataset.g, dataset.index
    last = np.ones(len(g), dtype=bool)
    last[:-1] = np.any(g[1:] != g[:-1], axis=1) | (index[1:] // shard_size != index[:-1] // shard_size)
    ends_shard = np.zeros(len(g), dtype=bool)
    ends_shard[:-1] = index[1:] // shard_size != index[:-1] // shard_size
    ends_shard[-1] = True
    return dataset.subset(np.flatnonzero(last & ~ends_shard))


def cached(path: Path, make, *, seconds: dict, name: str) -> np.ndarray:
    """Designs kept in ``path``; made (and timed per design into ``seconds[name]``) when absent."""
    timing = path.with_suffix(".seconds.json")
    if path.is_file() and timing.is_file():
        seconds[name] = json.loads(timing.read_text())["seconds_per_design"]
        return np.load(path)
    t0 = time.perf_counter()
    theta = make()
    seconds[name] = (time.perf_counter() - t0) / len(theta)
    atomic_save_npy(path, theta)
    atomic_write_text(timing, json.dumps({"seconds_per_design": seconds[name]}))
    return theta


def network(path: Path, fit, problem: Beams2D, role: str, config: TrainConfig):
    """A trained network kept in ``path`` (fitted with its resume file beside it when absent)."""
    if (path / "model.pt").is_file():
        return load_model(path / "model.pt", problem)[0]
    result = fit(path.parent / f"{path.name}.resume.pt")
    save_model(
        path,
        result.model,
        problem=problem,
        role=role,
        train_config=dataclasses.asdict(config),
        architecture=dict(config.architecture),
    )
    return result.model


def counted_cached(path: Path, make, *, seconds: dict, name: str) -> tuple[np.ndarray, float]:
    """``cached`` for a method that also reports its true simulations per design (``make`` returns
    both), the count kept beside the designs; designs without their count are made again."""
    count = path.with_suffix(".simulations.json")
    if not count.is_file():
        path.unlink(missing_ok=True)
    used: list[float] = []

    def designs() -> np.ndarray:
        theta, n = make()
        used.append(n)
        return theta

    theta = cached(path, designs, seconds=seconds, name=name)
    if not count.is_file():
        atomic_write_text(count, json.dumps({"simulations_per_design": used[0]}))
    return theta, json.loads(count.read_text())["simulations_per_design"]


def true_polished(problem: Beams2D, goals: np.ndarray, start: np.ndarray, steps: int) -> tuple[np.ndarray, float]:
    """``steps`` L-BFGS-B iterations from ``start`` through the true compliance and its adjoint
    gradient; (designs, true simulations per design, counted as the optimizer asks for them)."""
    realize = problem.true_realization_model()
    calls = [0]

    def counted(theta: torch.Tensor, c: torch.Tensor) -> torch.Tensor:
        calls[0] += len(theta)
        return realize(theta, c)

    theta = direct_optimize(
        problem, counted, goals, theta0=np.clip(start, 0, 1), maxiter=steps, method="L-BFGS-B", progress=True
    ).theta
    return theta, calls[0] / len(goals)


def warm_optimized(
    problem: Beams2D, goals: np.ndarray, start: np.ndarray, simulations: int
) -> tuple[np.ndarray, float]:
    """EngiBench's optimizer warm-started from ``start``, at most ``simulations`` true simulations
    per design; (designs, true simulations per design as used)."""
    theta, used = problem.warm_optimized(start, goals, simulations, progress=True)
    return theta, float(used.mean())


def baseline_rows(
    problem: Any,
    out: Path,
    final_train: Dataset,
    final_val: Dataset,
    goals: np.ndarray,
    config: TrainConfig,
    designs: dict[str, np.ndarray],
    seconds: dict[str, float],
    key: Any = None,
) -> torch.nn.Module:
    """The EngiOpt kind of baselines on the optimizer's final designs, kept in ``out``:
    direct-learning (4x the epochs, batches of 8) and nearest-neighbour (matching conditions on
    ``key``, by default the conditions themselves); their designs for ``goals`` go into
    ``designs``. Returns the direct-learning network."""
    direct_config = config.replace(epochs=4 * config.epochs, batch_size=8)
    direct = network(
        out / "direct-learning",
        lambda ck: fit_direct(problem, final_train, final_val, direct_config, checkpoint=ck),
        problem,
        "direct-learning",
        direct_config,
    )
    designs["direct-learning"] = cached(
        out / "direct-learning.npy", lambda: network_method(direct)(goals), seconds=seconds, name="direct-learning"
    )
    designs["nearest-neighbour"] = cached(
        out / "nearest-neighbour.npy",
        lambda: nearest_neighbour_method(problem, final_train, rerank=False, key=key)(goals),
        seconds=seconds,
        name="nearest-neighbour",
    )
    return direct


def paper_networks(
    problem: Any,
    out: Path,
    train: Dataset,
    val: Dataset,
    goals: np.ndarray,
    config: TrainConfig,
    encoder_config: TrainConfig,
    designs: dict[str, np.ndarray],
    seconds: dict[str, float],
) -> tuple[torch.nn.Module, torch.nn.Module]:
    """The paper's pair, kept in ``out``: the surrogate fitted on the data and the encoder trained
    through it; the encoder's designs for ``goals`` go into ``designs`` as ``encoder``."""
    surrogate = network(
        out / "surrogate",
        lambda ck: fit_surrogate(problem, train, val, config, checkpoint=ck),
        problem,
        "surrogate",
        config,
    )
    encoder = network(
        out / "encoder",
        lambda ck: fit_encoder(problem, surrogate, train, val, encoder_config, checkpoint=ck),
        problem,
        "encoder",
        encoder_config,
    )
    designs["encoder"] = cached(
        out / "encoder.npy", lambda: network_method(encoder)(goals), seconds=seconds, name="encoder"
    )
    return surrogate, encoder


def surrogate_route(
    args: argparse.Namespace,
    problem: Beams2D,
    train: Dataset,
    val: Dataset,
    goals: np.ndarray,
    config: TrainConfig,
    encoder_config: TrainConfig,
    designs: dict[str, np.ndarray],
    seconds: dict[str, float],
    through: dict[str, torch.nn.Module],
) -> tuple[torch.nn.Module, dict[str, torch.nn.Module], str]:
    """The paper's route: the surrogate, the encoder through it and its refinement rounds, each
    network kept in ``args.out``; their designs for ``goals`` go into ``designs``, and the surrogate
    each row's designs were made through into ``through``. Returns the (refined) surrogate, the
    networks by name and the name of the last encoder."""
    out = args.out
    surrogate, encoder = paper_networks(problem, out, train, val, goals, config, encoder_config, designs, seconds)
    through["encoder"] = surrogate
    if args.conservative:
        name = f"encoder-conservative{args.conservative:g}"
        conservative = network(
            out / f"surrogate-conservative{args.conservative:g}",
            lambda ck: fit_conservative_surrogate(problem, train, val, config, args.conservative, checkpoint=ck),
            problem,
            "surrogate",
            config,
        )
        through_conservative = network(
            out / name,
            lambda ck: fit_encoder(problem, conservative, train, val, encoder_config, checkpoint=ck),
            problem,
            "encoder",
            encoder_config,
        )
        designs[name] = cached(
            out / f"{name}.npy", lambda: network_method(through_conservative)(goals), seconds=seconds, name=name
        )
        through[name] = conservative
    if args.pessimism:
        members = [surrogate]
        for i in range(1, args.surrogates):
            member = config.replace(seed=config.seed + i)
            members.append(
                network(
                    out / f"surrogate-{i}",
                    lambda ck, member=member: fit_surrogate(problem, train, val, member, checkpoint=ck),
                    problem,
                    "surrogate",
                    member,
                )
            )
        name = f"encoder-pessimistic{args.pessimism:g}"
        pessimistic = network(
            out / name,
            lambda ck: fit_pessimistic_encoder(
                problem, members, train, val, encoder_config, args.pessimism, checkpoint=ck
            ),
            problem,
            "encoder",
            encoder_config,
        )
        designs[name] = cached(
            out / f"{name}.npy", lambda: network_method(pessimistic)(goals), seconds=seconds, name=name
        )
        through[name] = MeanSurrogate(members)
    encoder_base = encoder
    if args.rounds:
        refined = out / "refined"
        schedule = config.replace(epochs=max(args.epochs // 3, 1), lr=3e-4)
        round_log = refined / "rounds.json"
        done = round_log.is_file() and len(json.loads(round_log.read_text())) == args.rounds
        if not (done and (refined / "encoder" / "model.pt").is_file()):
            # each finished round is kept in refined/rounds: a stopped run resumes, a longer one goes on
            for stale in (out / "encoder-refined.npy", out / "encoder-refined.seconds.json"):
                stale.unlink(missing_ok=True)
            rounds = RefinementConfig(
                rounds=args.rounds,
                samples=args.round_samples,
                replay=args.round_replay,
                surrogate=schedule,
                encoder=schedule,
            )
            s_ref, e_ref, reports = refine_with_true_simulations(
                problem,
                surrogate,
                encoder,
                train,
                val,
                rounds,
                workers=args.workers,
                log=print,
                checkpoint=refined / "rounds",
            )
            for role, model, arch in (
                ("surrogate", s_ref, config.architecture),
                ("encoder", e_ref, encoder_config.architecture),
            ):
                save_model(
                    refined / role,
                    model,
                    problem=problem,
                    role=role,
                    train_config=dataclasses.asdict(schedule),
                    architecture=dict(arch),
                )
            atomic_write_text(refined / "rounds.json", json.dumps([r.to_dict() for r in reports], indent=2))
        surrogate = load_model(refined / "surrogate" / "model.pt", problem)[0]
        encoder = load_model(refined / "encoder" / "model.pt", problem)[0]
        designs["encoder-refined"] = cached(
            out / "encoder-refined.npy", lambda: network_method(encoder)(goals), seconds=seconds, name="encoder-refined"
        )
        through["encoder-refined"] = surrogate
    best = "encoder-refined" if args.rounds else "encoder"
    return surrogate, {"encoder": encoder_base, "encoder-refined": encoder}, best


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--runs", type=int, default=120)
    parser.add_argument("--test", type=int, default=24)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--scheduler", default=None)
    parser.add_argument("--epochs", type=int, default=30)
    parser.add_argument("--max-iter", type=int, default=100)
    parser.add_argument("--corrections", type=int, default=2)
    parser.add_argument(
        "--encoder-filter", type=float, default=0.0, help="density-filter radius of the encoder's designs (0: none)"
    )
    parser.add_argument(
        "--surrogate-route",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="the surrogate, the encoder through it, its rounds and corrections (off: the networks without it)",
    )
    parser.add_argument(
        "--pessimism", type=float, default=0.0, help="K of the encoder-pessimisticK row (0: no such row)"
    )
    parser.add_argument("--surrogates", type=int, default=4, help="surrogates of the pessimistic row's ensemble")
    parser.add_argument(
        "--projection", default=None, help="B0,B1: the surrogate route's encoders filtered and projected"
    )
    parser.add_argument(
        "--conservative", type=float, default=0.0, help="alpha of the encoder-conservativeA row (0: no such row)"
    )
    parser.add_argument(
        "--stride", type=int, default=STRIDE, help="keep every Nth step of each optimizer run (1: all, counted)"
    )
    parser.add_argument(
        "--budgeted",
        action="store_true",
        help="the surrogate route's encoders output filtered densities (radius rmin) at exactly the volume fraction",
    )
    parser.add_argument(
        "--latent", type=int, default=0, help="K: the surrogate route's encoders output K principal coordinates"
    )
    parser.add_argument("--latent-trust", type=float, default=3.0, help="spreads of the data --latent may go")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--round-samples", type=int, default=600)
    parser.add_argument(
        "--round-replay",
        type=int,
        default=0,
        help="N: each round's surrogate fine-tunes on the data, the round's samples and N of earlier rounds' (0: all)",
    )
    parser.add_argument("--true-steps", type=int, default=8, help="L-BFGS-B iterations of the true-opt rows")
    parser.add_argument(
        "--optimizer-sims",
        type=int,
        default=10,
        help="true simulations of the rows warm-starting EngiBench's optimizer from a network's designs (0: none)",
    )
    parser.add_argument("--tune-goals", type=int, default=2000, help="training goals per epoch of true-gradient tuning")
    parser.add_argument("--tune-epochs", type=int, default=4, help="epochs of true-gradient tuning (0: none)")
    parser.add_argument("--tune-lr", type=float, default=1e-3)
    parser.add_argument("--tune-lr-decay", type=float, default=0.8, help="per tuning epoch")
    parser.add_argument(
        "--tune-from",
        default="direct-learning",
        help="networks to tune, comma-separated: encoder, encoder-refined, direct-learning",
    )
    parser.add_argument(
        "--engibench-version", type=int, choices=(0, 1), default=1, help="EngiBench's Beams2D version (0: v0)"
    )
    parser.add_argument(
        "--load-features",
        action="store_true",
        help="every network sees the load's node and direction (features = load); nearest-neighbour matches them",
    )
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    stride = args.stride
    problem = (Beams2D if args.engibench_version == 1 else Beams2DV0)(max_iter=args.max_iter, history_stride=stride)
    per_run = len(range(0, args.max_iter, stride)) + (0 if (args.max_iter - 1) % stride == 0 else 1)
    out = args.out
    out.mkdir(parents=True, exist_ok=True)
    version_file = out / "engibench-version.json"  # the warm-started rows differ between versions
    if version_file.is_file() and json.loads(version_file.read_text())["version"] != args.engibench_version:
        parser.error(f"{out} holds a run of another Beams2D version: give another --out")
    atomic_write_text(version_file, json.dumps({"version": args.engibench_version}))

    # data: optimizer histories, resumable shards of 5 runs each
    t0 = time.perf_counter()
    summary = data.generate(
        problem,
        args.runs * per_run,
        out / "data",
        seed=0,
        workers=args.workers,
        scheduler=args.scheduler,
        shard_size=5 * per_run,  # one shard is at most 5 runs: a kill loses at most that
    )
    print(f"data: {summary}", flush=True)
    dataset = data.load(out / "data")
    generated = len(dataset) + dataset.n_failed
    # a positive objective of zero is a degenerate solve (the adapter now stores it as failed)
    dataset = dataset.subset(np.flatnonzero(np.all(dataset.u > 0, axis=1)))
    shard_size = 5 * per_run
    finals = final_designs(dataset, shard_size)
    n_val = max(len(dataset) // 10, 1)
    train, val = dataset.subset(slice(0, len(dataset) - n_val)), dataset.subset(slice(len(dataset) - n_val, None))
    final_train = final_designs(train, shard_size)
    print(
        f"data: {len(dataset)} samples from {len(finals)} optimizer runs in {time.perf_counter() - t0:.0f} s",
        flush=True,
    )

    # held-out conditions (the optimizer's designs for them are made last)
    goals = held_out_conditions(problem, args.test)
    seconds: dict[str, float] = {}
    designs: dict[str, np.ndarray] = {}

    # the surrogates' and direct-learning's architecture; the encoders' adds to it
    loaded = {"features": "load"} if args.load_features else {}
    config = TrainConfig(epochs=args.epochs, batch_size=32, lr=1e-3, lr_decay=0.95, architecture=loaded)
    architecture: dict = {"filter_radius": args.encoder_filter} if args.encoder_filter else {}
    if args.budgeted:
        architecture = {"budget": "volfrac", "filter_by": "rmin"}
    if args.latent:
        if not args.budgeted:
            parser.error("--latent needs --budgeted (a latent design is thresholded by its volume budget)")
        architecture.update(latent=args.latent, latent_trust=args.latent_trust)
    if args.projection:
        try:
            architecture["projection_beta"] = [float(b) for b in args.projection.split(",")]
        except ValueError:
            parser.error(f"--projection: two numbers B0,B1 (got {args.projection!r})")
        if len(architecture["projection_beta"]) != 2:
            parser.error(f"--projection: two numbers B0,B1 (got {args.projection!r})")
    encoder_config = config.replace(architecture={**architecture, **loaded})
    sims: dict[str, float] = {}
    surrogate, starts, best = None, {}, None
    through: dict[str, torch.nn.Module] = {}  # row -> the surrogate its designs were made through
    if args.surrogate_route:
        surrogate, starts, best = surrogate_route(
            args, problem, train, val, goals, config, encoder_config, designs, seconds, through
        )
    key = None
    if args.load_features:
        nely, nelx = problem.design_shape
        at = problem.condition_names.index("forcedist")
        key = lambda g: load_key(problem.goal_key(g), at, nelx, nely)  # noqa: E731
    finals_val = final_designs(val, shard_size)
    direct = baseline_rows(problem, out, final_train, finals_val, goals, config, designs, seconds, key)
    # true-gradient tuning: each network named in --tune-from, fine-tuned through the adjoint compliance
    starts["direct-learning"] = direct
    tune_config = TrainConfig(epochs=args.tune_epochs, batch_size=16, lr=args.tune_lr, lr_decay=args.tune_lr_decay)
    tune_train, tune_val = train.subset(slice(0, args.tune_goals)), val.subset(slice(0, 64))
    tuned_names = []
    for base in args.tune_from.split(",") if args.tune_epochs else ():
        if base not in starts or base not in designs:
            parser.error(f"--tune-from: {base!r} is not one of this run's networks ({', '.join(designs)})")
        name = f"{base}+true-tuned{args.tune_epochs}"

        def tune(ck: Path, start=starts[base]):
            return tune_through_true_gradients(problem, start, tune_train, tune_val, tune_config, checkpoint=ck)

        arch = config.architecture if base == "direct-learning" else encoder_config.architecture  # the start's
        tuned = network(out / name, tune, problem, "encoder", tune_config.replace(architecture=arch))
        designs[name] = cached(
            out / f"{name}.npy", lambda tuned=tuned: network_method(tuned)(goals), seconds=seconds, name=name
        )
        tuned_names.append(name)

    k = args.corrections
    if k and best is not None:
        name = f"{best}+corrections{k}"
        start = designs[best]

        def correct() -> np.ndarray:
            return corrected_designs(problem, surrogate, goals, np.clip(start, 0, 1), 10, k, method="L-BFGS-B")

        designs[name] = cached(out / f"{name}.npy", correct, seconds=seconds, name=name)
        seconds[name] += seconds[best]
        sims[name] = k + 1
        through[name] = surrogate
    polishers = {}  # row suffix -> start designs -> (designs, true simulations per design)
    if args.true_steps:
        polishers[f"true-opt{args.true_steps}"] = lambda start: true_polished(problem, goals, start, args.true_steps)
    if args.optimizer_sims:
        polishers[f"optimizer{args.optimizer_sims}"] = lambda start: warm_optimized(
            problem, goals, start, args.optimizer_sims
        )
    for suffix, polish in polishers.items():
        for base in dict.fromkeys(b for b in (best, "direct-learning", *tuned_names) if b is not None):
            name = f"{base}+{suffix}"
            designs[name], sims[name] = counted_cached(
                out / f"{name}.npy",
                lambda start=designs[base], polish=polish: polish(start),
                seconds=seconds,
                name=name,
            )
            seconds[name] += seconds[base]
    if args.optimizer_sims:
        # the same budget from the optimizer's own start: what a network's start must beat
        k = args.optimizer_sims
        name = f"engibench-optimizer{k}"
        designs[name] = cached(
            out / f"{name}.npy",
            lambda: problem.optimizer_designs(goals, max_iter=k, progress=True),
            seconds=seconds,
            name=name,
        )
        sims[name] = k

    # the reference last: the networks need not wait for its 5-10 s per condition
    reference = cached(
        out / "optimizer.npy",
        lambda: problem.optimizer_designs(goals, progress=True),
        seconds=seconds,
        name="engibench-optimizer",
    )
    designs = {"engibench-optimizer": reference, **designs}

    # judged by EngiBench: simulate and check_constraints under each condition
    results = {}
    u_ref = problem.simulate(designs["engibench-optimizer"], goals)[:, 0]
    for name, theta in designs.items():
        theta = np.clip(theta, 0.0, 1.0)
        u = u_ref if name == "engibench-optimizer" else problem.simulate(theta, goals)[:, 0]
        violated = ~np.isfinite(u) | problem.violations(theta, goals)
        ratio = u / u_ref
        predicted = np.array([np.nan])
        judge = through.get(name, surrogate)  # the surrogate the row's designs were made through
        if judge is not None:
            with torch.no_grad():  # what that surrogate believes of the same designs
                predicted = judge(
                    torch.as_tensor(theta, dtype=torch.float32), torch.as_tensor(goals, dtype=torch.float32)
                ).numpy()
        results[name] = {
            "median_ratio": float(np.nanmedian(ratio)),
            "median_objective": float(np.nanmedian(u)),
            "surrogate_median_objective": float(np.median(predicted)),
            "ratio_q90": float(np.nanquantile(ratio, 0.9)),
            "violation_rate": float(violated.mean()),
            "seconds_per_design": seconds[name],
            "speedup": seconds["engibench-optimizer"] / seconds[name],
            "simulations_per_design": sims.get(name, 0),
            # how far from the optimizer's design: the sum of squared density differences
            "distance_to_optimizer": float(np.mean(np.sum((theta - reference) ** 2, axis=(1, 2)))),
        }
        if name in through:  # its surrogate's error at these designs over its error on the validation split
            results[name]["exploitation"] = exploitation(
                problem, through[name], theta, u[:, None], goals, val
            ).to_dict()
    meta = {
        "optimizer_runs": len(finals),
        # with every step kept each sample is one simulation; each shard's last run is cut where the
        # shard is full, its later steps simulated but not kept: at most max_iter - 1 more per shard
        "data_simulations": generated if stride == 1 else None,
        "data_simulations_at_most": (generated + -(-generated // shard_size) * (args.max_iter - 1))
        if stride == 1
        else None,
        "history_stride": stride,
        "samples": len(dataset),
        "held_out_conditions": args.test,
        "epochs": args.epochs,
        "max_iter": args.max_iter,
        "rounds": args.rounds,
        "round_samples": args.round_samples,
        "round_replay": args.round_replay,
        "true_steps": args.true_steps,
        "optimizer_sims": args.optimizer_sims,
        "engibench_version": args.engibench_version,
        "pessimism": args.pessimism,
        "conservative": args.conservative,
        "surrogates": args.surrogates if args.pessimism else 1,
        "encoder_architecture": encoder_config.architecture,
        "surrogate_architecture": config.architecture,
        "load_features": args.load_features,
        "tune_goals": args.tune_goals,
        "tune_epochs": args.tune_epochs,
        # one true simulation per training and per validation goal of every tuning epoch
        "tune_simulations_per_network": args.tune_epochs * (min(args.tune_goals, len(train)) + min(64, len(val))),
    }
    atomic_write_text(out / "results.json", json.dumps({"meta": meta, "methods": results}, indent=2))
    lines = [
        f"{len(finals)} optimizer runs ({len(dataset)} samples), {args.test} held-out conditions, {args.epochs} epochs",
        "",
        "| method | compliance / optimizer's (median) | 90th percentile | violation rate | true simulations "
        "| s per design | speed-up | compliance (median): true / surrogate "
        "| squared distance to the optimizer's design | exploitation ratio |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for name, r in results.items():
        lines.append(
            f"| {name} | {r['median_ratio']:.3f} | {r['ratio_q90']:.3f} | {r['violation_rate']:.3f} | "
            f"{simulations_text(r['simulations_per_design'], name, args.max_iter)} | "
            f"{r['seconds_per_design']:.3g} | {r['speedup']:.3g}x | "
            f"{r['median_objective']:.4g} / {believed(r['surrogate_median_objective'])} | "
            f"{r['distance_to_optimizer']:.4g} | {describe(r.get('exploitation', {}).get('ratio'))} |"
        )
    atomic_write_text(out / "results.md", "\n".join(lines) + "\n")
    print("\n".join(lines))
    draw_designs(problem, designs, goals, out / "designs.png")


def believed(value: float) -> str:
    """The surrogate's median compliance as the table shows it ("none" without the surrogate route)."""
    return "none" if np.isnan(value) else f"{value:.4g}"


def simulations_text(n: float, name: str, max_iter: int) -> str:
    """True simulations per design as the table shows them: the optimizer's are its iterations."""
    if name == "engibench-optimizer":
        return f"up to {max_iter}"
    return f"{n:.3g}" if n else "0"


def draw_designs(problem: Beams2D, designs: dict[str, np.ndarray], goals: np.ndarray, path: Path, n: int = 4) -> None:
    """The first ``n`` held-out conditions' designs, a row per method, each titled with its true
    compliance, the columns with their condition (written whole or not at all, as every output here)."""
    import io

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from amorsyn.data.files import atomic_write_bytes

    n = min(n, len(goals))
    fig, axes = plt.subplots(len(designs), n, figsize=(2.2 * n, 1.5 * len(designs)), squeeze=False)
    for i, (row, (name, theta)) in enumerate(zip(axes, designs.items(), strict=True)):
        theta = np.clip(theta[:n], 0.0, 1.0)
        u = problem.simulate(theta, goals[:n])
        for ax, t, ui, g in zip(row, theta, u, goals[:n], strict=True):
            problem.draw(ax, t, ui, g)  # its title, every condition, is too long here: replaced
            head = f"volfrac {g[0]:.2f}, forcedist {g[2]:.2f}\n" if i == 0 else ""
            ax.set_title(f"{head}compliance {float(ui[0]):.4g}", fontsize=6)
        row[0].text(-0.08, 0.5, name, transform=row[0].transAxes, ha="right", va="center", fontsize=7)
    fig.tight_layout()
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=80)
    plt.close(fig)
    atomic_write_bytes(path, buffer.getvalue())


if __name__ == "__main__":
    sys.exit(main())
