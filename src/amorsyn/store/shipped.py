"""The models shipped inside the package (``store/shipped/NAME/encoder``) and how a model argument names one."""

from __future__ import annotations

from pathlib import Path

from ..errors import CheckpointError as CheckpointError
from .checkpoints import MODEL_FILE

SHIPPED = Path(__file__).parent / "shipped"


def shipped_model(problem_name: str, role: str = "encoder") -> Path:
    """The trained model that ships with amorsyn for a problem (see docs/shipped-models.md)."""
    path = SHIPPED / problem_name / role / MODEL_FILE
    if not path.is_file():
        raise CheckpointError(f"amorsyn ships no {role} model for {problem_name!r}; pass --model RUN_DIR")
    return path


def shipped_names() -> list[str]:
    """Names of the models that ship with amorsyn (folders of ``amorsyn/models``)."""
    return sorted(p.name for p in SHIPPED.iterdir() if (p / "encoder" / MODEL_FILE).is_file())


def resolve_model(model: str | None, problem_name: str, role: str = "encoder") -> Path:
    """``--model``: a run directory or checkpoint, else the name of a shipped model; none: the
    problem's default shipped model."""
    if model is None:
        return shipped_model(problem_name, role)
    if Path(model).exists():
        return Path(model)
    if (SHIPPED / model / role / MODEL_FILE).is_file():
        return SHIPPED / model / role / MODEL_FILE
    raise CheckpointError(
        f"no model checkpoint at {model}, nor a shipped model of that name (shipped: {', '.join(shipped_names())})"
    )
