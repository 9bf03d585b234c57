"""Hooks through which packages extend the ``amorsyn`` command: subcommands and calibrations.

**Subcommands.** A command is any object with the four members of :class:`Command`: ``name`` (the
subcommand), ``help`` (its line in ``amorsyn --help``), ``add_arguments(parser)`` (declares its
flags on the ``argparse`` subparser) and ``run(args) -> int`` (does the work; the exit status).
``amorsyn`` takes them from :data:`BUILTIN_COMMANDS` (the applications shipped with amorsyn, such as
``plan``) and from the entry-point group ``amorsyn.commands``, each entry a ``module:attribute``
naming a command object or a class whose no-argument instance is one::

    # pyproject.toml of your package
    [project.entry-points."amorsyn.commands"]
    print-report = "my_package.commands:PrintReport"

Every command module is imported to build the parser, for ``amorsyn --help`` too, so it must stay
light: argparse at module level, anything heavy (NumPy, PyTorch, the problem) imported inside
``run``. Before ``run`` the command line sets one thread per process (``AMORSYN_THREADS``), and it
turns a ``ValueError`` or ``OSError`` raised by ``run`` into the one-line ``amorsyn NAME: error:
MESSAGE`` and exit status 2. The core's own commands (``train``, ``calibrate``, ...) keep their
names; a contributed command of the same name, or one that cannot be loaded, is left out with a
one-line warning.

**Calibrations.** ``amorsyn calibrate PROBLEM --measurements M --out O`` fits a problem's simulator
to measurements. A problem offers this either itself, by implementing
:class:`amorsyn.problem.Calibratable`, or through an application that registers a function
``calibrate(problem, measurements, out) -> dict`` for the problem's registry name, in
:data:`CALIBRATIONS` or the entry-point group ``amorsyn.calibrations``. The second keeps the
problem free of the application's code: the extruder problem knows nothing of the printing
application, which registers its sine calibration for ``extruder-path``.

**Helpers for commands**: :func:`add_problem_options` (the core commands' ``--simulator``,
``--reg-weight`` and ``--option KEY=VALUE``), :func:`problem_from_args` (the problem they ask for),
:func:`add_network_options` and :func:`network_synthesizer` (a trained network as goals -> designs,
with ``--candidates``, ``--refine-steps`` and ``--corrections``), and :class:`UsageError`.
"""

from __future__ import annotations

import argparse
import functools
import json
import sys
from collections.abc import Callable, Collection
from importlib.metadata import entry_points
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

from ..errors import CommandError as CommandError
from ..errors import UsageError as UsageError

COMMAND_GROUP = "amorsyn.commands"
CALIBRATION_GROUP = "amorsyn.calibrations"

BUILTIN_COMMANDS = {
    "plan": "amorsyn.applications.printing.command:PlanCommand",
    "serve": "amorsyn.applications.studio.command:ServeCommand",
}
"""Subcommands of the applications shipped with amorsyn: name -> ``module:attribute``."""

CALIBRATIONS = {"extruder-path": "amorsyn.applications.printing.calibrate:calibrate_extruder"}
"""Calibrations registered for shipped problems: problem name -> ``module:function``."""


@runtime_checkable
class Command(Protocol):
    """An ``amorsyn`` subcommand (see the module docstring)."""

    name: str
    help: str

    def add_arguments(self, parser: argparse.ArgumentParser) -> None: ...

    def run(self, args: argparse.Namespace) -> int: ...


def _references(builtin: dict[str, str], group: str) -> dict[str, str]:
    refs = dict(builtin)
    for ep in entry_points(group=group):
        refs.setdefault(ep.name, ep.value)
    return refs


def _resolve(ref: str) -> Any:
    from ..problem.registry import resolve_reference

    return resolve_reference(ref, CommandError)


def command_references() -> dict[str, str]:
    """Contributed command names -> ``module:attribute``: the built-ins, then entry points."""
    return _references(BUILTIN_COMMANDS, COMMAND_GROUP)


def load_command(name: str, ref: str) -> Command:
    """The command object ``ref`` names, checked against the protocol and against ``name``."""
    command = _resolve(ref)
    if isinstance(command, type):
        command = command()
    if not isinstance(command, Command):
        raise CommandError(f"{ref} is not an amorsyn command (name, help, add_arguments, run)")
    if command.name != name:
        raise CommandError(f"{ref} is registered as {name!r} but names itself {command.name!r}")
    return command


def load_commands(taken: Collection[str] = ()) -> list[Command]:
    """Every contributed command whose name is not in ``taken``, built-ins first.

    A command that cannot be loaded, or whose name is taken, is left out with a one-line warning
    on stderr: a broken third-party package must not break the rest of ``amorsyn``.
    """
    commands = []
    for name, ref in command_references().items():
        try:
            if name in taken:
                raise CommandError(f"the name is taken by a built-in command; {ref} left out")
            commands.append(load_command(name, ref))
        except Exception as e:  # any failure of third-party code: warn and go on
            message = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
            print(f"amorsyn: warning: command {name!r}: {message}", file=sys.stderr)
    return commands


def calibration(problem: Any) -> Callable[[Path, Path], dict[str, Any]] | None:
    """The calibration ``amorsyn calibrate`` runs for ``problem``, as ``(measurements, out) -> summary``:
    the problem's own (:class:`amorsyn.problem.Calibratable`), else one registered for its name,
    else None."""
    from ..problem.protocols import Calibratable
    from ..problem.registry import problem_reference

    if isinstance(problem, Calibratable):
        return problem.calibrate
    ref = _references(CALIBRATIONS, CALIBRATION_GROUP).get(problem_reference(problem))
    if ref is None:
        return None
    function: Callable[..., dict[str, Any]] = _resolve(ref)  # checked callable next; its summary a dict
    if not callable(function):
        raise CommandError(f"calibration {ref} is not callable")
    return functools.partial(function, problem)


# ---- helpers for commands -----------------------------------------------------------------------
def add_problem_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--simulator", help="alternative true simulator of the problem (see `amorsyn problems`)")
    p.add_argument("--reg-weight", type=float, help="regularizer weight lambda of the cost")
    p.add_argument("--option", action="append", metavar="KEY=VALUE", help="problem option (repeatable)")


def add_network_options(p: argparse.ArgumentParser) -> None:
    """The core's ``--refine-steps``, ``--corrections``, ``--candidates`` and ``--surrogate`` (synthesize, evaluate)."""
    p.add_argument(
        "--refine-steps",
        type=int,
        default=0,
        help="refine each design by N BFGS steps through the surrogate (refine after amortize)",
    )
    p.add_argument(
        "--corrections",
        type=int,
        default=0,
        metavar="K",
        help="repeat the --refine-steps K times, each checked by the true simulator and through the "
        "surrogate shifted by its misfit there (K + 1 true simulations per goal)",
    )
    p.add_argument("--candidates", type=int, help="K designs per goal from a multi-head encoder, best first")
    p.add_argument(
        "--surrogate", help="surrogate run directory for ranking/refining (default: the one stored beside the encoder)"
    )


def _parse_value(text: str) -> Any:
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return text


def problem_overrides(args: argparse.Namespace) -> dict[str, Any]:
    """The problem options of :func:`add_problem_options` that were given, as constructor keywords."""
    overrides: dict[str, Any] = {}
    for item in getattr(args, "option", None) or []:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise UsageError(f"--option expects KEY=VALUE, got {item!r}")
        overrides[key.replace("-", "_")] = _parse_value(value)
    if getattr(args, "simulator", None):
        overrides["simulator"] = args.simulator
    if getattr(args, "reg_weight", None) is not None:
        overrides["reg_weight"] = args.reg_weight
    return overrides


def problem_from_args(name: str, base: dict[str, Any] | None = None, args: argparse.Namespace | None = None):
    """Problem ``name`` (registered or ``module:Class``) built from ``base`` updated by the options in ``args``."""
    from ..problem.registry import make_problem

    config = dict(base or {})
    if args is not None:
        config.update(problem_overrides(args))
    return make_problem(name, **config)


def method_surrogate(args: argparse.Namespace, problem):
    """The surrogate of ``--surrogate``, else the one stored beside the model of ``args.model``."""
    from ..store.checkpoints import load_companion_surrogate, load_model

    if getattr(args, "surrogate", None):
        return load_model(Path(args.surrogate), problem, role="surrogate")[0]
    return load_companion_surrogate(Path(args.model), problem)


def network_synthesizer(args: argparse.Namespace, problem, model):
    """(goals -> designs, surrogate) of a trained network with the :func:`add_network_options` given."""
    from ..fit.candidates import CandidateEncoder
    from ..judge.evaluation import candidates_method, network_method
    from ..judge.refine import refined_method

    k = getattr(args, "candidates", None)
    is_multi = isinstance(model, CandidateEncoder)
    if k and k > 1 and not is_multi:
        raise UsageError(f"{args.model} holds a single-design model; train it with --candidates {k}")
    if is_multi and k and k > model.k:
        raise UsageError(f"{args.model} has {model.k} candidate heads, fewer than --candidates {k}")
    check_refine_options(args)
    if not (is_multi or args.refine_steps):  # the network alone: no surrogate to load
        return network_method(model), None
    surrogate = method_surrogate(args, problem)
    method = candidates_method(problem, model, surrogate) if is_multi else network_method(model)
    if args.refine_steps:
        method = refined_method(problem, method, surrogate, args.refine_steps, corrections=args.corrections)
    return method, surrogate


def check_refine_options(args: argparse.Namespace) -> None:
    """``--refine-steps`` and ``--corrections`` are counts, and corrections need refinement steps."""
    if args.refine_steps < 0:
        raise UsageError(f"--refine-steps must be >= 0, got {args.refine_steps}")
    if args.corrections < 0:
        raise UsageError(f"--corrections must be >= 0, got {args.corrections}")
    if args.corrections and not args.refine_steps:
        raise UsageError("--corrections needs --refine-steps N (the BFGS steps of each correction)")
