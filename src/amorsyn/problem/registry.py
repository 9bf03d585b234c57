"""Find problems by name: built-ins, ``amorsyn.problems`` entry points, or ``module:Class``."""

from __future__ import annotations

import functools
import importlib
import importlib.util
import tomllib
from collections.abc import Callable
from dataclasses import dataclass
from importlib.metadata import entry_points
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ..errors import ProblemError

if TYPE_CHECKING:
    from .base import AbstractProblem

ENTRY_POINT_GROUP = "amorsyn.problems"

INDEX = Path(__file__).parents[1] / "problems" / "index.toml"
"""The built-in problems and what ``amorsyn problems`` shows of them (read without importing them)."""
ADAPTERS = "amorsyn.adapters.engibench"
"""The adapter whose installed problems the registry lists (engibench:NAME), found by name as entry
points are, so the contract imports no layer above it."""


def _problem_error(message: str) -> Exception:
    return ProblemError(message)


@dataclass(frozen=True)
class ProblemCard:
    """What ``amorsyn problems`` lists of a problem: name, ``module:Class``, one line, presets, simulators."""

    name: str
    reference: str
    summary: str
    presets: tuple[str, ...]
    simulators: tuple[str, ...]


def builtin_cards() -> dict[str, ProblemCard]:
    cards = {}
    for name, entry in tomllib.loads(INDEX.read_text()).items():
        cards[name] = ProblemCard(
            name, entry["reference"], entry["summary"], tuple(entry["presets"]), tuple(entry["simulators"])
        )
    return cards


BUILTIN = {name: card.reference for name, card in builtin_cards().items()}


def _available_builtins() -> dict[str, str]:
    out = {}
    for name, ref in BUILTIN.items():
        module = ref.split(":")[0]
        if importlib.util.find_spec(module) is not None:
            out[name] = ref
    return out


def problem_references() -> dict[str, str]:
    """Registered problem names -> ``module:Class`` references: built-ins, the installed EngiBench
    problems (:mod:`amorsyn.adapters.engibench`), then entry points."""
    installed_references = importlib.import_module(ADAPTERS).installed_references

    refs = {**_available_builtins(), **installed_references()}
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        refs.setdefault(ep.name, ep.value)
    return refs


def resolve_reference(ref: str, error: Callable[[str], Exception], what: str = "") -> Any:
    """The object a ``module:attribute`` reference names (the attribute may be dotted); a bad
    reference raises ``error(message)`` with a one-line message (``what`` names the kind of module)."""
    module_name, _, attr = ref.partition(":")
    if not attr:
        kind = "Class" if what else "attribute"
        raise error(f"{what + ' ' if what else ''}reference {ref!r} must look like module:{kind}")
    try:
        module = importlib.import_module(module_name)
    except ImportError as e:
        raise error(f"cannot import {what + ' module ' if what else ''}{module_name!r}: {e}") from None
    try:
        return functools.reduce(getattr, attr.split("."), module)
    except AttributeError:
        raise error(f"{module_name!r} has no attribute {attr!r}") from None


def _import(ref: str) -> type[AbstractProblem]:
    from .base import AbstractProblem  # imports torch: not for `amorsyn problems` or --help

    cls = resolve_reference(ref, _problem_error, "problem")
    if not (isinstance(cls, type) and issubclass(cls, AbstractProblem)):
        raise _problem_error(f"{ref!r} is not an amorsyn problem class (subclass of AbstractProblem)")
    return cls


def problem_class(name: str) -> type[AbstractProblem]:
    """The class of a registered problem name or a ``module:Class`` reference."""
    refs = problem_references()
    if name in refs:
        return _import(refs[name])
    if ":" in name:
        return _import(name)
    known = ", ".join(sorted(refs)) or "none"
    raise _problem_error(f"unknown problem {name!r} (registered: {known}; or give module:Class)")


def make_problem(name: str, **config: Any) -> AbstractProblem:
    cls = problem_class(name)
    try:
        return cls(**config)
    except TypeError as e:
        raise _problem_error(f"bad options for problem {name!r}: {e}") from None


def problem_cards() -> list[ProblemCard]:
    """Every registered problem's card, by name: built-ins from the index (no import), others from
    their classes (importing them)."""
    ADAPTED = importlib.import_module(ADAPTERS).ADAPTED  # noqa: N806

    builtin = builtin_cards()
    for name, entry in ADAPTED.items():  # cards of their own: importing EngiBench takes seconds
        builtin[name] = ProblemCard(
            name, entry["reference"], entry["summary"], tuple(entry["presets"]), tuple(entry["simulators"])
        )
    cards = []
    refs = problem_references()
    for name, ref in sorted(refs.items(), key=lambda item: (item[0] not in BUILTIN, item[0])):  # built-ins first
        card = builtin.get(name)
        if card is None or card.reference != ref:
            cls = problem_class(name)
            doc = (cls.__doc__ or "").strip().splitlines()
            card = ProblemCard(name, ref, doc[0] if doc else "", tuple(cls.presets), tuple(cls.simulators))
        cards.append(card)
    return cards


def problem_reference(problem: AbstractProblem) -> str:
    """The name to rebuild ``problem`` with: its registry name, else ``module:Class``."""
    cls = type(problem)
    ref = f"{cls.__module__}:{cls.__qualname__}"
    for name, r in problem_references().items():
        if r == ref:
            return name
    return ref
