"""amorsyn: amortized synthesis of constrained physical designs through a differentiable surrogate."""

__version__ = "0.1.0"

from .data import Dataset, generate, load
from .evaluate import Evaluation, evaluate, network_method, optimization_method
from .optimize import direct_optimize
from .pipeline import Preset
from .problem import AbstractProblem, ProblemError
from .train import TrainConfig, fit_direct, fit_encoder, fit_surrogate

__all__ = [
    "AbstractProblem",
    "Dataset",
    "Evaluation",
    "Preset",
    "ProblemError",
    "TrainConfig",
    "__version__",
    "direct_optimize",
    "evaluate",
    "fit_direct",
    "fit_encoder",
    "fit_surrogate",
    "generate",
    "load",
    "network_method",
    "optimization_method",
]
