"""The commands that train, judge and apply models: ``train``, ``evaluate``, ``simulate``,
``synthesize`` (:mod:`amorsyn.cli` builds their parsers; NumPy and PyTorch are imported inside)."""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

from .commands import UsageError, check_refine_options, method_surrogate, network_synthesizer, problem_from_args

if TYPE_CHECKING:
    import numpy as np


def dataset_problem(name: str, data_dir: Path, args: argparse.Namespace):
    from ..data.dataset import read_manifest
    from ..problem.registry import problem_class

    manifest = read_manifest(data_dir)
    cls = problem_class(name)
    if manifest["problem"] not in (name, f"{cls.__module__}:{cls.__qualname__}"):
        raise UsageError(f"{data_dir} holds data of problem {manifest['problem']!r}, not {name!r}")
    return problem_from_args(name, manifest["problem_config"], args)


def load_npy(path: Path, what: str) -> np.ndarray:
    from ..data.shards import load_npy as load

    return load(Path(path), what)


def cmd_train(args: argparse.Namespace) -> int:
    from ..data.dataset import load
    from ..data.files import check_writable_directory
    from ..data.splits import choose
    from ..fit.train import TrainConfig, fit_direct, fit_encoder, fit_surrogate
    from ..store.checkpoints import load_model, save_model

    check_writable_directory(Path(args.out), "run directory")
    problem = dataset_problem(args.problem, Path(args.data), args)
    dataset = load(Path(args.data))
    (train, val, _), split, split_line = choose(dataset, Path(args.data), args.split)
    surrogate = None
    preset = problem.presets.get(args.preset) if args.preset else None
    if args.preset and preset is None:
        raise UsageError(f"{args.problem} has no preset {args.preset!r} (has: {', '.join(problem.presets)})")
    role_config = {"surrogate": "surrogate", "encoder": "encoder", "direct-learning": "direct"}[args.method]
    config = getattr(preset, role_config) if preset else TrainConfig()
    changes = {
        k: v
        for k, v in {
            "epochs": args.epochs,
            "batch_size": args.batch_size,
            "lr": args.lr,
            "lr_decay": args.lr_decay,
            "seed": args.seed,
        }.items()
        if v is not None
    }
    config = config.replace(**changes, device=args.device)
    progress = not args.quiet
    if args.method == "surrogate":
        fit = fit_surrogate(problem, train, val, config, progress=progress)
    elif args.method == "encoder":
        if not args.surrogate:
            raise UsageError("--method encoder needs --surrogate RUN_DIR (a trained surrogate)")
        surrogate, _, _ = load_model(Path(args.surrogate), problem, role="surrogate")
        if args.candidates and args.candidates > 1:
            from ..fit.candidates import fit_candidates

            config = config.replace(architecture={**config.architecture, "candidates": args.candidates})
            arch = {k: v for k, v in config.architecture.items() if k != "candidates"}
            fit = fit_candidates(
                problem, surrogate, train, val, config.replace(architecture=arch), k=args.candidates, progress=progress
            )
        else:
            fit = fit_encoder(problem, surrogate, train, val, config, progress=progress)
    else:
        if args.candidates and args.candidates > 1:
            raise UsageError("--candidates applies to --method encoder only")
        fit = fit_direct(problem, train, val, config, progress=progress)
    losses = [*fit.history.get("train", []), *fit.history.get("val", [])]
    if not all(math.isfinite(v) for v in losses):
        raise UsageError(
            f"training diverged (loss {next(v for v in losses if not math.isfinite(v))}); nothing saved to {args.out}"
        )
    save_model(
        Path(args.out),
        fit.model,
        problem=problem,
        role=args.method,
        train_config=config.to_dict(),
        architecture=config.architecture,
        history={**fit.history, "best_epoch": fit.best_epoch, "seconds": fit.seconds},
        companion=surrogate,
        split=split,
    )
    print(
        f"{args.out}: {args.method} trained in {fit.seconds:.1f} s, best validation loss "
        f"{min(fit.history['val']):.4g} (epoch {fit.best_epoch + 1} of {config.epochs}); {split_line}"
    )
    return 0


def cmd_evaluate(args: argparse.Namespace) -> int:
    from ..config import finite_or_null
    from ..data.dataset import load
    from ..data.executors import check_workers
    from ..data.files import atomic_write_text, check_writable
    from ..data.splits import choose
    from ..judge.evaluation import (
        BATCHED_OPTIMIZATION_TIMING_REPEATS,
        evaluate,
        nearest_neighbour_method,
        optimization_method,
    )
    from ..store.checkpoints import load_model

    check_workers(args.workers)
    check_writable(Path(args.out), "results file")
    data_problem = dataset_problem(args.problem, Path(args.data), args)
    dataset = load(Path(args.data))
    meta: dict[str, Any] = {"problem_config": {}}
    model = None
    lookup = args.method in ("nearest-neighbour", "nearest-lookup")
    if not lookup:
        if not args.model:
            raise UsageError(f"--method {args.method} needs --model RUN_DIR")
        model_role = "surrogate" if args.method.startswith("direct-optimization") else ("encoder", "direct-learning")
        model, _, meta = load_model(Path(args.model), data_problem, role=model_role)
    # the split the model was trained with, unless --split says otherwise
    (train, val, test), split, split_line = choose(
        dataset, Path(args.data), args.split, run_dir=None if lookup else Path(args.model)
    )
    # Judged as reproduce judges it: the data's problem (its physics and cost) at the regularizer
    # weight the model was trained with. Other options of the checkpoint are not carried over: they
    # may be training-only (the soft-robot fast encoders' stronger barrier), and --refine-steps must
    # minimize the problem's own cost. Command-line options override both.
    config = data_problem.config()
    if meta["problem_config"].get("reg_weight") is not None:
        config["reg_weight"] = meta["problem_config"]["reg_weight"]
    problem = problem_from_args(args.problem, config, args)
    from ..problem.protocols import evaluation_goals

    goals = evaluation_goals(problem, test)[: args.n_goals]
    if len(goals) == 0:
        raise UsageError(f"no test goals in {args.data} (dataset of {len(dataset)} samples, {split_line})")
    batched = True
    timing_repeats = 50
    surrogate = None
    if args.method == "direct-optimization":
        synthesize, batched = optimization_method(problem, model, gtol=args.gtol, maxiter=args.maxiter), False
    elif args.method == "direct-optimization-batched":
        synthesize = optimization_method(problem, model, batched=True, gtol=args.gtol, maxiter=args.maxiter)
        timing_repeats = BATCHED_OPTIMIZATION_TIMING_REPEATS
    elif lookup:
        synthesize = nearest_neighbour_method(problem, train, rerank=args.method == "nearest-neighbour")
    else:
        synthesize, surrogate = network_synthesizer(args, problem, model)
        batched = not args.refine_steps
    if not args.quiet:
        print(f"{split_line}; evaluating {len(goals)} test goals", file=sys.stderr)  # stdout is the JSON
    result = evaluate(
        problem,
        synthesize,
        goals,
        batched=batched,
        workers=args.workers,
        progress=not args.quiet,
        timing_repeats=timing_repeats,
    )
    ranked = best_of_candidates(args, problem, model, surrogate, goals)
    summary = {
        "problem": args.problem,
        "method": args.method,
        "model": str(args.model),
        "problem_config": problem.config(),
        "refine_steps": args.refine_steps,
        "corrections": args.corrections,
        "n_goals": len(goals),
        "split": {"from": split["from"], "sizes": [len(train), len(val), len(test)]},
        **result.summary(),
        **ranked,
    }
    failed = int(result.metrics["simulation_failures"])
    if failed:
        summary["first_simulator_error"] = result.first_error()
    text = json.dumps(finite_or_null(summary), indent=2)  # strict JSON: a NaN metric is null
    atomic_write_text(Path(args.out), text)
    print(text)
    if failed == len(goals):
        print(
            f"amorsyn evaluate: error: every one of the {failed} simulations failed; the first error: "
            f"{result.first_error()}",
            file=sys.stderr,
        )
        return 3
    if failed:
        print(f"{failed} of {len(goals)} simulations failed; the first error: {result.first_error()}", file=sys.stderr)
    return 0


def best_of_candidates(args: argparse.Namespace, problem, model, surrogate, goals: np.ndarray) -> dict[str, Any]:
    """For a K-candidate encoder judged without refinement, ``{"best_of_k": ...}``: its surrogate-
    ranked first candidate beside the best of its K by the true simulator (r_K, K true simulations
    per goal, :func:`amorsyn.judge.evaluation.best_of_k`), said in one line on stderr; else nothing."""
    from ..fit.candidates import CandidateEncoder, ranked_candidates
    from ..judge.evaluation import best_of_k

    if not isinstance(model, CandidateEncoder) or args.refine_steps or surrogate is None:
        return {}
    k = args.candidates or model.k
    ranked = best_of_k(problem, ranked_candidates(problem, model, surrogate, goals)[0][:, :k], goals)
    metric = problem.primary_metric[0]
    first, best = ranked["first"], ranked["best_of_k"]
    print(
        f"r_K: the best of {k} candidates by the true simulator ({k} true simulations per goal): {metric} "
        f"{best[metric]:.4g}, failure rate {best['failure_rate']:.3g}; the surrogate's first: {metric} "
        f"{first[metric]:.4g}, failure rate {first['failure_rate']:.3g}",
        file=sys.stderr,
    )
    return {"best_of_k": ranked}


def cmd_simulate(args: argparse.Namespace) -> int:
    import numpy as np

    from ..data.executors import check_workers
    from ..data.files import atomic_save_npy, check_writable
    from ..data.generation import simulate_with_errors
    from ..problem.conditions import is_conditioned

    check_workers(args.workers)
    check_writable(Path(args.out), "realizations file")
    problem = problem_from_args(args.problem, None, args)
    theta = problem.check_designs(load_npy(Path(args.designs), "designs"))
    goals = None
    if is_conditioned(problem):
        if args.goals is None:
            raise UsageError(f"{args.problem} simulates under the goals' conditions: give --goals (one per design)")
        goals = problem.check_goals(load_npy(Path(args.goals), "goals"))
        if len(goals) != len(theta):
            raise UsageError(f"--goals holds {len(goals)} goals for {len(theta)} designs: give one per design")
    elif args.goals is not None:
        raise UsageError(f"{args.problem}'s simulator takes no conditions: --goals applies to conditioned problems")
    t0 = time.perf_counter()
    u, errors = simulate_with_errors(problem, theta, workers=args.workers, goals=goals)
    failed = int((~np.isfinite(u.reshape(len(u), -1)).all(axis=1)).sum())
    atomic_save_npy(Path(args.out), u)
    if not args.quiet:
        print(
            f"{args.out}: {len(u)} realizations {tuple(u.shape)} in {time.perf_counter() - t0:.2f} s"
            + (f", {failed} failed (NaN rows)" if failed else "")
        )
    if failed:
        first = next((e for e in errors if e), "simulation failed (non-finite realization)")
        print(f"amorsyn simulate: {failed} of {len(u)} simulations failed; the first error: {first}", file=sys.stderr)
    return 0 if not failed else 3


def cmd_synthesize(args: argparse.Namespace) -> int:
    from ..data.files import atomic_save_npy, check_writable
    from ..fit.candidates import CandidateEncoder, ranked_candidates, refine_candidates
    from ..fit.optimize import clip_to_design_space
    from ..problem.protocols import Conditioned, conditions_outside_draw
    from ..store.checkpoints import load_model
    from ..store.shipped import resolve_model

    check_writable(Path(args.out), "designs file")
    if args.verify:
        for path in verdict_paths(Path(args.out)):
            check_writable(path, "verdicts file")
    problem = problem_from_args(args.problem, None, args)
    model_path = resolve_model(args.model, args.problem)
    args.model = str(model_path.parent if model_path.name == "model.pt" else model_path)
    model, problem, meta = load_model(model_path, problem, role=("encoder", "direct-learning"))
    goals = problem.check_goals(load_npy(Path(args.goals), "goals"))
    if isinstance(problem, Conditioned) and (note := conditions_outside_draw(problem, problem.conditions(goals))):
        # EngiBench accepts them, but the network never saw such goals: say so, do not refuse
        print(f"warning: {note}; their designs are extrapolations, which --verify judges", file=sys.stderr)
    if args.verify:
        return verified_synthesis(args, problem, model, goals, model_path)
    for flag in ("budget_sims", "budget_seconds", "rungs", "tolerance"):
        if getattr(args, flag) is not None:
            raise UsageError(f"--{flag.replace('_', '-')} applies with --verify only")
    t0 = time.perf_counter()
    if args.candidates and args.candidates > 1:
        if not isinstance(model, CandidateEncoder) or model.k < args.candidates:
            raise UsageError(
                f"{args.model} does not have {args.candidates} candidate heads; "
                f"train it with --candidates {args.candidates}"
            )
        check_refine_options(args)
        if args.corrections:
            raise UsageError("--corrections refines one design per goal; it does not combine with --candidates")
        surrogate = method_surrogate(args, problem)
        theta = ranked_candidates(problem, model, surrogate, goals)[0][:, : args.candidates]
        if args.refine_steps:
            theta = refine_candidates(problem, surrogate, goals, theta, args.refine_steps)[0]
    else:
        synthesize, _ = network_synthesizer(args, problem, model)
        theta = synthesize(goals)
    theta = clip_to_design_space(problem, theta)
    atomic_save_npy(Path(args.out), theta)
    if not args.quiet:
        print(
            f"{args.out}: {len(theta)} designs {tuple(theta.shape)} from {meta['role']} at {model_path} "
            f"in {time.perf_counter() - t0:.3f} s"
        )
    return 0


def verdict_paths(out: Path) -> tuple[Path, Path]:
    """Where ``synthesize --verify`` writes its verdicts beside the designs ``out``: ``OUT.verdicts.json``
    and ``OUT.verdicts.csv`` (``OUT`` without its ``.npy``)."""
    stem = out.with_suffix("") if out.suffix == ".npy" else out
    return stem.with_name(stem.name + ".verdicts.json"), stem.with_name(stem.name + ".verdicts.csv")


def verified_synthesis(args: argparse.Namespace, problem, model, goals, model_path: Path) -> int:
    """``synthesize --verify``: every design checked by the true simulator, failing goals escalated."""
    from ..config import finite_or_null
    from ..data.files import atomic_save_npy, atomic_write_text
    from ..judge.ladder import RungSettings
    from ..judge.verify import synthesize_verified

    check_refine_options(args)
    if args.budget_sims is not None and args.budget_sims < 1:
        raise UsageError(f"--budget-sims must be at least 1 (the verification itself), got {args.budget_sims}")
    rungs = [r.strip() for r in args.rungs.split(",") if r.strip()] if args.rungs is not None else None
    try:
        surrogate = method_surrogate(args, problem)
    except (OSError, ValueError):
        if args.surrogate:
            raise
        surrogate = None  # no surrogate stored beside the model: the rungs that need one are off
    settings = RungSettings(
        **({"refine_steps": args.refine_steps} if args.refine_steps else {}),
        **({"corrections": args.corrections} if args.corrections else {}),
    )
    result = synthesize_verified(
        problem,
        model,
        goals,
        surrogate=surrogate,
        rungs=rungs,
        budget_sims=20 if args.budget_sims is None else args.budget_sims,
        budget_seconds=args.budget_seconds,
        tolerance=args.tolerance,
        settings=settings,
        progress=not args.quiet,
    )
    out = Path(args.out)
    verdicts_json, verdicts_csv = verdict_paths(out)
    atomic_save_npy(out, result.theta)
    atomic_write_text(
        verdicts_json, json.dumps(finite_or_null({"model": str(model_path), **result.to_dict()}), indent=2)
    )
    atomic_write_text(verdicts_csv, result.csv())
    if not args.quiet:
        print(result.table())
    failed = int((~result.passed).sum())
    print(
        f"{out}: {len(result.theta)} verified designs {tuple(result.theta.shape)} from {model_path}; "
        f"verdicts in {verdicts_json} and {verdicts_csv}"
        + (f"; {failed} goals failed (best designs kept)" if failed else "")
    )
    summary = result.summary()
    if summary["simulations"] and summary["failed_simulations"] == summary["simulations"]:
        print(
            f"amorsyn synthesize: error: every one of the {summary['simulations']} true simulations failed; "
            f"the first error: {summary['first_error']}",
            file=sys.stderr,
        )
    elif summary["failed_simulations"] and args.quiet:
        print(
            f"{summary['failed_simulations']} of {summary['simulations']} true simulations failed; "
            f"the first error: {summary['first_error']}",
            file=sys.stderr,
        )
    return 0 if not failed else 3
