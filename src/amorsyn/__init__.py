"""amorsyn: amortized synthesis of constrained physical designs through a differentiable surrogate.

The names below are imported on first use, so ``import amorsyn`` (and the command line's help)
does not pay for PyTorch and SciPy until they are needed.
"""

from __future__ import annotations

import sys
import types
from typing import TYPE_CHECKING, Any

from ._exports import lazy_exports
from ._moved import install as _install_moved_paths
from ._version import __version__ as __version__

if TYPE_CHECKING:  # what type checkers and editors see; at run time __getattr__ imports on first use
    from .config import Preset, RefinementConfig, TrainConfig
    from .data.dataset import Dataset, load
    from .data.generation import generate
    from .data.importing import import_arrays
    from .errors import ProblemError
    from .fit.optimize import direct_optimize
    from .fit.train import fit_direct, fit_encoder, fit_surrogate
    from .judge.evaluation import Evaluation, evaluate, network_method, optimization_method
    from .judge.verify import VerifiedSynthesis, synthesize_verified
    from .problem.base import AbstractProblem
    from .store.checkpoints import load_model, save_model
    from .store.rundir import RunDir

_EXPORTS = {
    "AbstractProblem": "problem.base",
    "ProblemError": "problem.base",
    "Preset": "config",
    "RefinementConfig": "config",
    "TrainConfig": "config",
    "Dataset": "data.dataset",
    "generate": "data.generation",
    "import_arrays": "data.importing",
    "load": "data.dataset",
    "Evaluation": "judge.evaluation",
    "evaluate": "judge.evaluation",
    "network_method": "judge.evaluation",
    "optimization_method": "judge.evaluation",
    "direct_optimize": "fit.optimize",
    "fit_direct": "fit.train",
    "fit_encoder": "fit.train",
    "fit_surrogate": "fit.train",
    "RunDir": "store.rundir",
    "load_model": "store.checkpoints",
    "save_model": "store.checkpoints",
    "VerifiedSynthesis": "judge.verify",
    "synthesize_verified": "judge.verify",
}

# spelled out for type checkers; tests/test_metadata.py checks it is _EXPORTS and __version__
__all__ = [
    "AbstractProblem",
    "Dataset",
    "Evaluation",
    "Preset",
    "ProblemError",
    "RefinementConfig",
    "RunDir",
    "TrainConfig",
    "VerifiedSynthesis",
    "__version__",
    "direct_optimize",
    "evaluate",
    "fit_direct",
    "fit_encoder",
    "fit_surrogate",
    "generate",
    "import_arrays",
    "load",
    "load_model",
    "network_method",
    "optimization_method",
    "save_model",
    "synthesize_verified",
]


__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)


class _Package(types.ModuleType):
    """The package module, keeping an exported name that is also a submodule's (``evaluate``).

    Importing the old path ``amorsyn.evaluate`` (now ``amorsyn.judge.evaluation``) sets the package
    attribute ``evaluate`` to that module; with the exports imported lazily this would hide the
    function ``amorsyn.evaluate`` behind its module for whoever imported the module first. The
    function stays the package's attribute, as it was when the package imported its exports
    eagerly; ``from amorsyn.evaluate import ...`` still reaches the module (through ``sys.modules``).
    """

    def __setattr__(self, name: str, value: Any) -> None:
        if name in _EXPORTS and isinstance(value, types.ModuleType):
            super().__setattr__(name, getattr(value, name))
            return
        super().__setattr__(name, value)


sys.modules[__name__].__class__ = _Package
_install_moved_paths()
