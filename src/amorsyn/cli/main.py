"""The ``amorsyn`` command line: generate, import, train, evaluate, simulate, synthesize, reproduce, demo.

Packages add subcommands (``plan`` is the printing application's) through :mod:`amorsyn.cli.commands`.
NumPy and PyTorch are imported inside commands, so that ``--help`` and usage errors answer at once.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from .._version import __version__
from .commands import (
    UsageError,
    add_network_options,
    add_problem_options,
    load_commands,
    problem_from_args,
    problem_overrides,
)

if TYPE_CHECKING:
    pass


from .model_commands import cmd_evaluate, cmd_simulate, cmd_synthesize, cmd_train


# ---- helpers ------------------------------------------------------------------------------------
def _print_table(results: dict[str, Any]) -> None:
    from ..pipeline.report import methods_table

    print(methods_table(results["methods"]))


# ---- commands -----------------------------------------------------------------------------------
def cmd_problems(args: argparse.Namespace) -> int:
    from ..problem.registry import problem_cards

    for card in problem_cards():
        presets = ", ".join(card.presets) or "-"
        sims = f"; simulators: {', '.join(card.simulators)}" if card.simulators else ""
        print(f"{card.name:15s} {card.summary}  [presets: {presets}{sims}]  ({card.reference})")
    return 0


def cmd_generate(args: argparse.Namespace) -> int:
    from ..data.files import check_writable_directory
    from ..data.generation import generate

    check_writable_directory(Path(args.out), "dataset directory")
    problem = problem_from_args(args.problem, None, args)
    summary = generate(
        problem,
        args.n,
        Path(args.out),
        seed=args.seed,
        workers=args.workers,
        scheduler=args.scheduler,
        shard_size=args.shard_size,
        progress=not args.quiet,
    )
    print(
        f"{args.out}: {summary['n']} samples ({summary['resumed_from']} already present, "
        f"{summary['computed']} computed in {summary['seconds']:.1f} s, "
        f"{summary['failed']} failed simulations recorded)"
    )
    return 0


def cmd_import(args: argparse.Namespace) -> int:
    from ..data.importing import import_arrays
    from ..data.splits import describe, parse_sizes

    summary = import_arrays(
        problem_from_args(args.problem, None, args),
        Path(args.designs),
        Path(args.realizations),
        Path(args.out),
        goals=args.goals and Path(args.goals),
        split=args.split and parse_sizes(args.split),
        shuffle_seed=args.shuffle_seed,
        split_file=args.split_file and Path(args.split_file),
    )
    if not args.quiet:
        print(f"{args.out}: {summary['n']} samples imported (goals {summary['goals']}), {describe(summary['split'])}")
    return 0


def cmd_reproduce(args: argparse.Namespace) -> int:
    from ..data.files import check_writable_directory
    from ..pipeline import Reproduction

    if not args.status:
        check_writable_directory(Path(args.out), "reproduce directory")
    repro = Reproduction(
        args.problem,
        args.preset,
        Path(args.out),
        overrides=problem_overrides(args),
        workers=args.workers,
        scheduler=args.scheduler,
        progress=not args.quiet,
        device=getattr(args, "device", None) or "cpu",
    )
    seeds = [int(s) for s in args.seeds.split(",")] if args.seeds else None
    regs = [float(r) for r in args.reg_weights.split(",")] if args.reg_weights else None
    if args.status:
        _print_status(repro)
        return 0
    compare_to = getattr(args, "compare_to", None)
    if compare_to is not None:
        from ..pipeline.compare import load_results, needs_run, print_comparison

        if args.no_aggregate:
            raise UsageError("--compare-to compares the aggregated results: drop --no-aggregate")
        reference = load_results(compare_to)  # before any run: a wrong path fails at once
    if compare_to is not None and not args.aggregate_only and not needs_run(repro):
        results = load_results(repro.out)  # finished, or a report without parts: compared as it is
    else:
        results = repro.aggregate() if args.aggregate_only else repro.run(seeds, regs, not args.no_aggregate)
        if results is not None:
            _print_table(results)
            print(f"\nwrote {Path(args.out) / 'results.md'} and {Path(args.out) / 'results.json'}")
    if compare_to is not None and results is not None:  # None only with --no-aggregate, refused above
        print(f"\n{args.out} against {compare_to}:")
        return print_comparison(results, reference, args.compare_threshold)
    return 0


def _print_status(repro) -> None:
    from ..pipeline.status import status_lines

    if not repro.out.is_dir():
        raise UsageError(f"{repro.out} does not exist: nothing has been run there yet")
    print("\n".join(status_lines(repro, repro.status())))


def cmd_calibrate(args: argparse.Namespace) -> int:
    from .commands import calibration

    problem = problem_from_args(args.problem, None, args)
    path = Path(args.measurements)
    if not path.is_file():
        raise UsageError(f"measurements file {path} does not exist")
    calibrate = calibration(problem)
    if calibrate is None:
        raise UsageError(f"problem {args.problem!r} has no calibration procedure")
    from ..data.files import check_writable

    check_writable(Path(args.out), "preset file")
    summary = calibrate(path, Path(args.out))
    print(json.dumps(summary, indent=2, default=float))
    return 0


def cmd_demo(args: argparse.Namespace) -> int:
    args.problem, args.preset = "ballistic", "quick"
    args.seeds = args.reg_weights = None
    args.aggregate_only = args.no_aggregate = args.status = False
    args.scheduler = None
    args.option, args.simulator, args.reg_weight = [], None, None
    t0 = time.perf_counter()
    code = cmd_reproduce(args)
    fig = Path(args.out) / "figures" / "goal_to_design.png"
    print(f"figure: {fig}\ndemo finished in {time.perf_counter() - t0:.0f} s")
    return code


# ---- parser -------------------------------------------------------------------------------------
def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="amorsyn", description=(__doc__ or "").split("\n\n")[0])
    parser.add_argument("--version", action="version", version=f"amorsyn {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = sub.add_parser("demo", help="the whole pipeline on the ball-throwing toy (about a minute)")
    p.add_argument("--out", default="amorsyn-demo", help="output directory (default: ./amorsyn-demo)")
    p.add_argument("--workers", type=int, default=1)
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=cmd_demo)

    p = sub.add_parser("problems", help="list the registered problems")
    p.set_defaults(func=cmd_problems)

    p = sub.add_parser("generate", help="simulate a dataset (resumable, parallel, Dask-ready)")
    p.add_argument("problem")
    p.add_argument("--n", type=int, required=True, help="number of samples")
    p.add_argument("--out", required=True, help="dataset directory")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--workers", type=int, default=1, help="local worker processes")
    p.add_argument("--scheduler", help="Dask scheduler address tcp://HOST:PORT (overrides --workers)")
    p.add_argument("--shard-size", type=int, help="samples per shard file (default: automatic)")
    p.add_argument("--quiet", action="store_true")
    add_problem_options(p)
    p.set_defaults(func=cmd_generate)

    p = sub.add_parser("import", help="bring designs and true realizations simulated elsewhere as a dataset")
    p.add_argument("problem")
    p.add_argument("--designs", required=True, help="designs .npy, shape (n, *design_shape)")
    p.add_argument("--realizations", required=True, help="true realizations .npy, shape (n, *realization_shape)")
    p.add_argument("--goals", help="goals .npy, shape (n, *goal_shape) (default: the problem's goal, seeded)")
    p.add_argument("--out", required=True, help="dataset directory to create")
    p.add_argument("--split-file", help='JSON {"train": [rows], "val": [...], "test": [...]} recorded as the split')
    p.add_argument("--split", help="TRAIN,VAL,TEST row counts recorded as the split (by position, or shuffled)")
    p.add_argument("--shuffle-seed", type=int, help="shuffle the rows with this seed before splitting by --split")
    p.add_argument("--quiet", action="store_true", help="no summary line; errors still print")
    add_problem_options(p)
    p.set_defaults(func=cmd_import)

    p = sub.add_parser("train", help="fit a surrogate, an encoder or direct-learning")
    p.add_argument("problem")
    p.add_argument("--method", required=True, choices=["surrogate", "encoder", "direct-learning"])
    p.add_argument("--data", required=True, help="dataset directory")
    p.add_argument("--out", required=True, help="run directory to write")
    p.add_argument("--surrogate", help="trained surrogate run directory (for --method encoder)")
    p.add_argument("--candidates", type=int, help="encoder with K heads: several solutions per goal")
    p.add_argument("--preset", help="take the training schedule from this preset")
    p.add_argument(
        "--split",
        help="TRAIN,VAL,TEST sample counts (default: the split the dataset records, "
        "else 90/5/5 %% by position); recorded in the run's run.json",
    )
    for flag, typ in [
        ("--epochs", int),
        ("--batch-size", int),
        ("--lr", float),
        ("--lr-decay", float),
        ("--seed", int),
    ]:
        p.add_argument(flag, type=typ)
    p.add_argument("--device", default="cpu", help="torch device to train on: cpu, cuda, cuda:1, mps (default: cpu)")
    p.add_argument("--quiet", action="store_true")
    add_problem_options(p)
    p.set_defaults(func=cmd_train)

    p = sub.add_parser("evaluate", help="score a method with the true simulator on the test goals")
    p.add_argument("problem")
    p.add_argument(
        "--method",
        required=True,
        choices=[
            "encoder",
            "direct-learning",
            "direct-optimization",
            "direct-optimization-batched",
            "nearest-neighbour",
            "nearest-lookup",
        ],
        help="nearest-neighbour: of the 16 nearest training goals, the stored design of lowest cost; "
        "nearest-lookup: the stored design of the nearest training goal",
    )
    p.add_argument(
        "--model", help="run directory (the surrogate for direct-optimization; not needed for the nearest-* lookups)"
    )
    p.add_argument("--data", required=True, help="dataset directory")
    p.add_argument("--out", required=True, help="results JSON file")
    p.add_argument(
        "--split",
        help="TRAIN,VAL,TEST sample counts (default: the split recorded with the model, "
        "else with the dataset, else 90/5/5 %% by position)",
    )
    p.add_argument("--n-goals", type=int, help="evaluate only the first N test goals")
    p.add_argument("--gtol", type=float, default=1e-7, help="BFGS gradient tolerance")
    p.add_argument("--maxiter", type=int, help="BFGS iteration limit")
    add_network_options(p)
    p.add_argument("--workers", type=int, default=1)
    p.add_argument("--quiet", action="store_true", help="no progress bars or notes on stderr")
    add_problem_options(p)
    p.set_defaults(func=cmd_evaluate)

    p = sub.add_parser("simulate", help="run the true simulator on designs")
    p.add_argument("problem")
    p.add_argument("--designs", required=True, help="designs .npy, shape (n, *design_shape)")
    p.add_argument("--out", required=True, help="realizations .npy to write")
    p.add_argument(
        "--goals",
        help="goals .npy, shape (n, *goal_shape), one per design: the conditions of a problem whose goals "
        "condition its simulator (an EngiBench load, say); required there, refused elsewhere",
    )
    p.add_argument("--workers", type=int, default=1)
    p.add_argument("--quiet", action="store_true", help="no summary line; errors still print")
    add_problem_options(p)
    p.set_defaults(func=cmd_simulate)

    p = sub.add_parser("synthesize", help="goals -> designs with a trained (or shipped) encoder")
    p.add_argument("problem")
    p.add_argument("--goals", required=True, help="goals .npy, shape (n, *goal_shape)")
    p.add_argument("--out", required=True, help="designs .npy to write")
    p.add_argument(
        "--model",
        help="encoder run directory, or the name of a shipped model (default: the model "
        "shipped for the problem; see docs/shipped-models.md)",
    )
    add_network_options(p)
    p.add_argument(
        "--verify",
        action="store_true",
        help="simulate every design with the true simulator, judge it by the problem's success test and "
        "escalate failing goals up the ladder; writes OUT.verdicts.json and OUT.verdicts.csv beside the "
        "designs (exit status 3 if a goal fails)",
    )
    p.add_argument("--budget-sims", type=int, help="with --verify: true simulations per goal at most (default 20)")
    p.add_argument("--budget-seconds", type=float, help="with --verify: seconds per goal at most (default: none)")
    p.add_argument(
        "--rungs",
        help="with --verify: escalation rungs in order, comma-separated, from candidates, refine, corrections, "
        "direct-optimization, true-optimization (default: the problem's, else every one that can run)",
    )
    p.add_argument(
        "--tolerance", type=float, help="with --verify: tolerance of the success test (default: the problem's)"
    )
    p.add_argument("--quiet", action="store_true", help="no progress bars or ladder table: the final line only")
    add_problem_options(p)
    p.set_defaults(func=cmd_synthesize)

    p = sub.add_parser("calibrate", help="fit a simulator's parameters to measurements (extruder-path)")
    p.add_argument("problem")
    p.add_argument("--measurements", required=True, help="CSV of measurements")
    p.add_argument("--out", required=True, help="preset file to write (TOML)")
    add_problem_options(p)
    p.set_defaults(func=cmd_calibrate)

    p = sub.add_parser("reproduce", help="the paper's pipeline and tables for a problem")
    p.add_argument("problem")
    p.add_argument("--preset", required=True)
    p.add_argument("--out", required=True)
    p.add_argument("--workers", type=int, default=1)
    p.add_argument("--scheduler", help="Dask scheduler address for data generation and re-simulation")
    p.add_argument("--seeds", help="run only these seeds (comma-separated); rerun to resume")
    p.add_argument("--reg-weights", help="run only these regularizer weights (comma-separated)")
    p.add_argument("--no-aggregate", action="store_true", help="skip writing results.md/json")
    p.add_argument("--aggregate-only", action="store_true", help="only aggregate finished parts")
    p.add_argument(
        "--status",
        action="store_true",
        help="list every part and where it stands (done, training epoch k/N, to do); changes nothing",
    )
    p.add_argument(
        "--device", default="cpu", help="torch device the networks train on (cpu, cuda, cuda:1, mps; default cpu)"
    )
    p.add_argument(
        "--compare-to",
        metavar="REPORT_DIR",
        help="then compare every method and metric with this report's results.json, in units of the combined "
        "standard error; exit 1 if one is farther than --compare-threshold, 2 if a report is not a reproduce "
        "report (a finished directory is not rerun)",
    )
    p.add_argument("--compare-threshold", type=float, default=3.0, metavar="Z", help="|z| that disagrees (default 3)")
    p.add_argument("--quiet", action="store_true")
    add_problem_options(p)
    p.set_defaults(func=cmd_reproduce)

    for command in load_commands(taken=sub.choices):
        p = sub.add_parser(command.name, help=command.help)
        command.add_arguments(p)
        p.set_defaults(func=command.run)
    return parser


LIGHT_COMMANDS = ("problems", "serve")
"""Commands that need neither PyTorch nor NumPy's BLAS: they answer without importing them (serve
imports them on a background thread, after its page answers)."""


def _limit_threads() -> None:
    """One thread per process (AMORSYN_THREADS overrides): parallelism comes from processes."""
    import numpy  # noqa: F401 - loaded first, so that threadpool_limits reaches NumPy's BLAS
    import torch
    from threadpoolctl import threadpool_limits

    threads = int(os.environ.get("AMORSYN_THREADS", "1"))
    torch.set_num_threads(threads)
    threadpool_limits(threads)  # NumPy's BLAS too: per-goal BFGS updates are dense matrix products


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command not in LIGHT_COMMANDS:
        _limit_threads()
    try:
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        print("amorsyn: interrupted (finished shards and parts are kept; rerun to resume)", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # the reader went away (`amorsyn ... | head`): not an error; silence the flush at exit
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except (ValueError, OSError) as e:
        if os.environ.get("AMORSYN_DEBUG"):
            raise
        message = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        print(f"amorsyn {args.command}: error: {message}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
