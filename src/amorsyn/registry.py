"""Find problems by name: built-ins, ``amorsyn.problems`` entry points, or ``module:Class``."""

from __future__ import annotations

import importlib
from importlib.metadata import entry_points
from typing import Any

from .problem import AbstractProblem, ProblemError

ENTRY_POINT_GROUP = "amorsyn.problems"

# Built-ins are imported lazily so `amorsyn problems` and `import amorsyn` stay light.
BUILTIN = {
    "ballistic": "amorsyn.problems.ballistic:Ballistic",
    "soft-robot": "amorsyn.problems.soft_robot.problem:SoftRobot",
    "extruder-path": "amorsyn.problems.extruder_path.problem:ExtruderPath",
}


def _available_builtins() -> dict[str, str]:
    out = {}
    for name, ref in BUILTIN.items():
        module = ref.split(":")[0]
        if importlib.util.find_spec(module) is not None:
            out[name] = ref
    return out


def problem_references() -> dict[str, str]:
    """Registered problem names -> ``module:Class`` references."""
    refs = _available_builtins()
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        refs.setdefault(ep.name, ep.value)
    return refs


def _import(ref: str) -> type[AbstractProblem]:
    module_name, _, attr = ref.partition(":")
    if not attr:
        raise ProblemError(f"problem reference {ref!r} must look like module:Class")
    try:
        module = importlib.import_module(module_name)
    except ImportError as e:
        raise ProblemError(f"cannot import problem module {module_name!r}: {e}") from None
    cls = getattr(module, attr, None)
    if not (isinstance(cls, type) and issubclass(cls, AbstractProblem)):
        raise ProblemError(f"{ref!r} is not an amorsyn problem class (subclass of AbstractProblem)")
    return cls


def problem_class(name: str) -> type[AbstractProblem]:
    """The class of a registered problem name or a ``module:Class`` reference."""
    refs = problem_references()
    if name in refs:
        return _import(refs[name])
    if ":" in name:
        return _import(name)
    known = ", ".join(sorted(refs)) or "none"
    raise ProblemError(f"unknown problem {name!r} (registered: {known}; or give module:Class)")


def make_problem(name: str, **config: Any) -> AbstractProblem:
    cls = problem_class(name)
    try:
        return cls(**config)
    except TypeError as e:
        raise ProblemError(f"bad options for problem {name!r}: {e}") from None


def problem_reference(problem: AbstractProblem) -> str:
    """The name to rebuild ``problem`` with: its registry name, else ``module:Class``."""
    cls = type(problem)
    ref = f"{cls.__module__}:{cls.__qualname__}"
    for name, r in problem_references().items():
        if r == ref:
            return name
    return ref
