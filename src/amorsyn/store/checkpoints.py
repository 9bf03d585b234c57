"""Self-describing checkpoints: weights plus everything needed to rebuild the model, no pickles."""

from __future__ import annotations

import json
import warnings
from pathlib import Path
from typing import Any

import torch
from torch import nn

from .._version import __version__
from ..data.files import atomic_torch_save, atomic_write_text
from ..errors import CheckpointError as CheckpointError
from ..fit.candidates import make_candidate_encoder
from ..nn.nets import inputs_in_model_dtype
from ..problem.base import AbstractProblem
from ..problem.registry import make_problem, problem_reference
from .environment import library_versions  # re-exported: checkpoints record it

FORMAT = "amorsyn-checkpoint-2"
"""Checkpoints whose description is checksummed too (``meta_sha256``). ``LEGACY_FORMAT`` ones (the
weights' checksum only) are refused: relabelling a file with the old name would skip the check of
an edited description. :func:`resave_checkpoint` brings a trusted one to this format."""
LEGACY_FORMAT = "amorsyn-checkpoint-1"
MODEL_FILE = "model.pt"
ROLES = ("surrogate", "encoder", "direct-learning")


def save_model(
    run_dir: Path,
    model: nn.Module,
    *,
    problem: AbstractProblem,
    role: str,
    train_config: dict[str, Any],
    history: dict[str, Any] | None = None,
    architecture: dict[str, Any] | None = None,
    companion: nn.Module | None = None,
    split: dict[str, Any] | None = None,
) -> Path:
    """Write ``run_dir/model.pt`` (weights + description) and ``run_dir/run.json`` (human-readable).

    ``companion``: the surrogate an encoder was trained through, saved in ``run_dir/surrogate`` so
    the run is self-contained (ranking candidates and refining designs need it).
    ``split``: the data split the model was trained on (:mod:`amorsyn.data.splits`), written into
    ``run.json`` only, where ``amorsyn evaluate --model`` finds it.
    """

    if role not in ROLES:
        raise ValueError(f"role must be one of {ROLES}, got {role!r}")
    meta = {
        "format": FORMAT,
        "role": role,
        "problem": problem_reference(problem),
        "problem_config": problem.config(),
        "architecture": architecture or {},
        "train_config": train_config,
        "amorsyn_version": __version__,
        "versions": library_versions(),
    }
    state = model.state_dict()
    meta["sha256"] = state_digest(state)
    meta = json.loads(json.dumps(meta))  # digested as the loader will read it back (tuples are lists)
    meta["meta_sha256"] = meta_digest(meta)
    run_dir = Path(run_dir)
    atomic_torch_save(run_dir / MODEL_FILE, {"meta": json.dumps(meta), "state_dict": state})
    record = {**meta, "history": history or {}, **({"split": split} if split is not None else {})}
    atomic_write_text(run_dir / "run.json", json.dumps(record, indent=2))
    if companion is not None:
        save_model(run_dir / COMPANION, companion, problem=problem, role="surrogate", train_config={})
    return run_dir / MODEL_FILE


def read_checkpoint(path: Path, *, trust_legacy: bool = False) -> tuple[dict[str, Any], dict[str, torch.Tensor]]:
    """(description, state_dict) of a checkpoint file or run directory, loaded without unpickling;
    a file of the old format only with ``trust_legacy`` (:func:`resave_checkpoint`)."""
    path = Path(path)
    if path.is_dir():
        path = path / MODEL_FILE
    if not path.is_file():
        raise CheckpointError(f"no model checkpoint at {path}")
    try:
        with warnings.catch_warnings():
            # a plain pickle (pickle.dumps' protocol 4, not torch.save's 2) is no checkpoint of ours: it
            # is refused below, so torch's advice to report the protocol to PyTorch is noise
            warnings.filterwarnings("ignore", message="Detected pickle protocol", category=UserWarning)
            raw = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:
        first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        raise CheckpointError(f"{path} is not a readable amorsyn checkpoint ({first[:160]})") from None
    try:
        meta = json.loads(raw["meta"])
        state = raw["state_dict"]
        assert meta["format"] in (FORMAT, LEGACY_FORMAT) and isinstance(state, dict)
    except Exception:
        raise CheckpointError(f"{path} is not an amorsyn checkpoint") from None
    if meta.get("sha256") != state_digest(state):
        raise CheckpointError(f"{path} has been modified or damaged (weights do not match their checksum)")
    if meta["format"] == LEGACY_FORMAT and not trust_legacy:
        raise CheckpointError(
            f"{path} is in the old format {LEGACY_FORMAT}, whose description has no checksum; if you trust it, "
            're-save it: python -c "from amorsyn.store.checkpoints import resave_checkpoint; '
            f"resave_checkpoint('{path}')\""
        )
    if meta["format"] == FORMAT and meta.get("meta_sha256") != meta_digest(meta):
        raise CheckpointError(f"{path} has been modified or damaged (its description does not match its checksum)")
    return meta, state


def resave_checkpoint(path: Path | str) -> Path:
    """Rewrite a checkpoint of the old format (:data:`LEGACY_FORMAT`) in the current one, its weights
    and description unchanged but for the format and the description's checksum; a checkpoint
    already current is left as it is. Only for a file whose description you trust."""
    meta, state = read_checkpoint(Path(path), trust_legacy=True)
    target = Path(path) / MODEL_FILE if Path(path).is_dir() else Path(path)
    if meta["format"] != FORMAT:
        meta = {k: v for k, v in meta.items() if k != "meta_sha256"}
        meta["format"] = FORMAT
        meta["meta_sha256"] = meta_digest(meta)
        atomic_torch_save(target, {"meta": json.dumps(meta), "state_dict": state})
    return target


def meta_digest(meta: dict[str, Any]) -> str:
    """SHA-256 of a checkpoint's whole description (every key but this digest, keys sorted): a key
    added to the description is covered without changing this function."""
    import hashlib

    body = {key: value for key, value in meta.items() if key != "meta_sha256"}
    return hashlib.sha256(json.dumps(body, sort_keys=True).encode()).hexdigest()


def state_digest(state: dict[str, torch.Tensor]) -> str:
    """SHA-256 over names, dtypes, shapes and bytes of every tensor, in name order."""
    import hashlib

    h = hashlib.sha256()
    for name in sorted(state):
        t = state[name].detach().cpu().contiguous()
        h.update(f"{name}|{t.dtype}|{tuple(t.shape)}|".encode())
        h.update(t.view(torch.uint8).numpy().tobytes() if t.numel() else b"")
    return h.hexdigest()


def load_model(
    path: Path, problem: AbstractProblem | None = None, *, role: str | tuple[str, ...] | None = None
) -> tuple[nn.Module, AbstractProblem, dict[str, Any]]:
    """Rebuild a model from its checkpoint: (module in eval mode, its problem, description).

    If ``problem`` is given, the checkpoint must belong to a problem of the same name.
    """

    meta, state = read_checkpoint(path)
    roles = (role,) if isinstance(role, str) else role
    if roles and meta["role"] not in roles:
        raise CheckpointError(f"{path} holds a {meta['role']} model, expected {' or '.join(roles)}")
    if problem is not None and problem_reference(problem) != meta["problem"]:
        raise CheckpointError(f"{path} was trained for problem {meta['problem']!r}, not {problem_reference(problem)!r}")
    built = make_problem(meta["problem"], **meta["problem_config"])
    arch = meta.get("architecture") or {}
    model = build_model(built, meta["role"], arch)
    try:
        model.load_state_dict(state)
    except RuntimeError as e:
        raise CheckpointError(
            f"{path} does not match the {meta['role']} network of {meta['problem']}: {str(e).splitlines()[0]}"
        ) from None
    model.eval()
    model.register_forward_pre_hook(inputs_in_model_dtype)
    return model, (problem if problem is not None else built), meta


def build_model(problem: AbstractProblem, role: str, architecture: dict[str, Any], data: Any = None) -> nn.Module:
    """An untrained network for ``role``; ``architecture["candidates"] = K`` builds K encoder heads."""
    arch = dict(architecture)
    if role == "surrogate":
        return problem.make_surrogate(data, **arch)
    k = arch.pop("candidates", None)
    if k is not None:
        return make_candidate_encoder(problem, data, int(k), **arch)
    return problem.make_encoder(data, **arch)


COMPANION = "surrogate"


def load_companion_surrogate(run_dir: Path, problem: AbstractProblem | None = None) -> nn.Module:
    """The surrogate stored beside an encoder (needed to rank candidates or refine designs)."""
    path = Path(run_dir)
    path = path.parent if path.is_file() else path
    if not (path / COMPANION / MODEL_FILE).is_file():
        raise CheckpointError(f"{path} holds no surrogate beside its encoder; pass --surrogate RUN_DIR")
    return load_model(path / COMPANION, problem, role="surrogate")[0]
