"""The import paths of the flat layout before the subpackages, kept for one release.

``import amorsyn.train`` still works: a finder on ``sys.meta_path`` answers each old name with the
module that now holds it (the same module object, so attributes set on one are set on the other)
and a ``DeprecationWarning`` naming the new path. A finder rather than a shim file per old module
keeps the package's tree the layers it documents.
"""

from __future__ import annotations

import importlib
import importlib.abc
import importlib.machinery
import sys
import warnings
from types import ModuleType

MOVED = {
    "amorsyn.candidates": "amorsyn.fit.candidates",
    "amorsyn.cli_models": "amorsyn.cli.model_commands",
    "amorsyn.commands": "amorsyn.cli.commands",
    "amorsyn.conditions": "amorsyn.problem.conditions",
    "amorsyn.conservative": "amorsyn.fit.conservative",
    "amorsyn.convnets": "amorsyn.nn.convnets",
    "amorsyn.ensemble": "amorsyn.fit.ensemble",
    "amorsyn.environment": "amorsyn.store.environment",
    "amorsyn.evaluate": "amorsyn.judge.evaluation",
    "amorsyn.executors": "amorsyn.data.executors",
    "amorsyn.exploitation": "amorsyn.judge.exploitation",
    "amorsyn.files": "amorsyn.data.files",
    "amorsyn.importing": "amorsyn.data.importing",
    "amorsyn.ladder": "amorsyn.judge.ladder",
    "amorsyn.methods": "amorsyn.pipeline.methods",
    "amorsyn.nets": "amorsyn.nn.nets",
    "amorsyn.optimize": "amorsyn.fit.optimize",
    "amorsyn.pessimism": "amorsyn.fit.pessimism",
    "amorsyn.projection": "amorsyn.nn.projection",
    "amorsyn.refine": "amorsyn.judge.refine",
    "amorsyn.registry": "amorsyn.problem.registry",
    "amorsyn.report": "amorsyn.pipeline.report",
    "amorsyn.runs": "amorsyn.store.checkpoints",  # with RunDir (store.rundir) and the shipped models (store.shipped)
    "amorsyn.sections": "amorsyn.problem.sections",
    "amorsyn.shards": "amorsyn.data.shards",
    "amorsyn.splits": "amorsyn.data.splits",
    "amorsyn.train": "amorsyn.fit.train",
    "amorsyn.verify": "amorsyn.judge.verify",
}
"""Old module -> the module that holds its contents now."""

SPREAD = {"amorsyn.runs": ("amorsyn.store.checkpoints", "amorsyn.store.rundir", "amorsyn.store.shipped")}
"""Old modules whose contents went to several modules: the old name is a module that reads from them."""


class _Alias(importlib.abc.Loader):
    def __init__(self, target: str):
        self.target = target

    def create_module(self, spec: importlib.machinery.ModuleSpec) -> ModuleType:
        warnings.warn(
            f"{spec.name} moved to {self.target}; the old path goes in the next release",
            DeprecationWarning,
            stacklevel=2,
        )
        if spec.name in SPREAD:
            return _spread(spec.name, SPREAD[spec.name])
        module = importlib.import_module(self.target)
        self.spec = module.__spec__
        return module

    def exec_module(self, module: ModuleType) -> None:
        # already executed under its new name; the import system set the old name's spec on it
        if hasattr(self, "spec"):
            module.__spec__ = self.spec


def _spread(name: str, targets: tuple[str, ...]) -> ModuleType:
    module = ModuleType(name, f"{name}: its contents are now in {', '.join(targets)}")

    def __getattr__(attribute: str) -> object:
        for target in targets:
            holder = importlib.import_module(target)
            if hasattr(holder, attribute):
                return getattr(holder, attribute)
        raise AttributeError(f"module {name!r} has no attribute {attribute!r}")

    module.__getattr__ = __getattr__  # type: ignore[method-assign]
    return module


class MovedModules(importlib.abc.MetaPathFinder):
    """Finds the old module names of :data:`MOVED`."""

    def find_spec(
        self, fullname: str, path: object = None, target: object = None
    ) -> importlib.machinery.ModuleSpec | None:
        if fullname not in MOVED:
            return None
        return importlib.machinery.ModuleSpec(fullname, _Alias(MOVED[fullname]))


def install() -> None:
    if not any(isinstance(f, MovedModules) for f in sys.meta_path):
        sys.meta_path.append(MovedModules())
