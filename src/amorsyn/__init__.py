"""amorsyn: amortized synthesis of constrained physical designs through a differentiable surrogate.

The names below are imported on first use, so ``import amorsyn`` (and the command line's help)
does not pay for PyTorch and SciPy until they are needed.
"""

from __future__ import annotations

import importlib
from typing import Any

__version__ = "0.1.0"

_EXPORTS = {
    "AbstractProblem": "problem",
    "ProblemError": "problem",
    "Preset": "config",
    "RefinementConfig": "config",
    "TrainConfig": "config",
    "Dataset": "data",
    "generate": "data",
    "import_arrays": "data",
    "load": "data",
    "Evaluation": "evaluate",
    "evaluate": "evaluate",
    "network_method": "evaluate",
    "optimization_method": "evaluate",
    "direct_optimize": "optimize",
    "fit_direct": "train",
    "fit_encoder": "train",
    "fit_surrogate": "train",
    "RunDir": "runs",
    "load_model": "runs",
    "save_model": "runs",
}

__all__ = sorted([*_EXPORTS, "__version__"])


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        value = getattr(importlib.import_module(f".{_EXPORTS[name]}", __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'amorsyn' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted([*globals(), *_EXPORTS])
