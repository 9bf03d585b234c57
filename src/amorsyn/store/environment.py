"""The environment a figure or a model was made in: what a rerun elsewhere needs to know.

Training amplifies the last bits of rounding into visibly different models, and those bits depend
on library builds, BLAS kernels and thread counts, and the CPU. So every part, report and trained
model of a reproduce run records :func:`environment` beside its numbers; two runs whose records
differ may differ in their figures by more than their seeds' spread (``amorsyn reproduce
--compare-to`` says by how much).
"""

from __future__ import annotations

import functools
import os
import platform
import subprocess
from pathlib import Path
from typing import Any

from .._version import __version__

ENVIRONMENT_FILE = "environment.json"
"""The environment record beside a trained model's ``model.pt`` in a reproduce directory."""


def library_versions() -> dict[str, str]:
    """Versions of what the numbers depend on: per-goal BFGS amplifies rounding differences between
    NumPy / SciPy / PyTorch releases (and BLAS thread counts) into visibly different designs."""
    import numpy
    import scipy
    import torch

    return {
        "python": platform.python_version(),
        "numpy": numpy.__version__,
        "scipy": scipy.__version__,
        "torch": torch.__version__,
    }


@functools.cache
def source_revision() -> dict[str, Any]:
    """The git commit of the package's source tree and whether tracked files differ from it
    (``{"commit": None, "dirty": None}`` where the package is not in a git checkout of amorsyn,
    e.g. installed from a wheel, or git is missing)."""
    package = Path(__file__).resolve().parent
    unknown: dict[str, Any] = {"commit": None, "dirty": None}

    def git(*args: str) -> str | None:
        try:
            done = subprocess.run(
                ["git", "-C", str(package), *args], capture_output=True, text=True, timeout=10, check=False
            )
        except (OSError, subprocess.SubprocessError):
            return None
        return done.stdout.strip() if done.returncode == 0 else None

    top = git("rev-parse", "--show-toplevel")
    # a git checkout that holds this package's source, not some repository a wheel was installed under
    if top is None or not (Path(top) / "src" / "amorsyn" / "__init__.py").is_file():
        return unknown
    commit = git("rev-parse", "HEAD")
    changes = git("status", "--porcelain", "--untracked-files=no")
    if commit is None:
        return unknown
    return {"commit": commit, "dirty": None if changes is None else bool(changes)}


def blas_threads() -> list[dict[str, Any]]:
    """The BLAS and OpenMP libraries loaded in this process and their thread counts (threadpoolctl)."""
    import numpy  # noqa: F401  (loaded first, so every record lists the same libraries
    import scipy.linalg  # noqa: F401  whatever the process happened to import before)
    from threadpoolctl import threadpool_info

    keys = ("user_api", "internal_api", "version", "num_threads", "threading_layer", "architecture")
    found = [{k: info[k] for k in keys if k in info} for info in threadpool_info()]
    return sorted(found, key=lambda b: (str(b.get("user_api")), str(b.get("internal_api")), str(b.get("version"))))


@functools.cache
def cpu_model() -> str:
    """The CPU's model name (Linux: /proc/cpuinfo; elsewhere what :mod:`platform` says)."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            key, _, value = line.partition(":")
            if key.strip() in ("model name", "Model", "Hardware") and value.strip():
                return value.strip()
    except OSError:
        pass
    return platform.processor() or platform.machine() or "unknown"


def environment() -> dict[str, Any]:
    """The record: package version and source commit, Python, library versions, BLAS and its
    threads, torch's threads, CPU model and count, operating system. JSON-ready."""
    import torch

    return {
        "amorsyn": __version__,
        "source": source_revision(),
        "python": f"{platform.python_implementation()} {platform.python_version()}",
        "versions": library_versions(),
        "blas": blas_threads(),
        "torch_threads": torch.get_num_threads(),
        "cpu": cpu_model(),
        "cpu_count": os.cpu_count(),
        "platform": platform.platform(),
    }


def summary(record: dict[str, Any] | None) -> str:
    """One line of an environment record, for reports and tables."""
    if not record:
        return "not recorded"
    source = record.get("source") or {}
    commit = source.get("commit")
    where = (
        "source commit unknown"
        if commit is None
        else f"commit {commit[:10]}{' (dirty)' if source.get('dirty') else ''}"
    )
    versions = record.get("versions", {})
    blas = ", ".join(
        f"{b.get('internal_api')} {b.get('version') or ''} x{b.get('num_threads')}".replace("  ", " ")
        for b in record.get("blas", [])
    )
    libs = ", ".join(f"{k} {v}" for k, v in versions.items() if k != "python")
    return (
        f"amorsyn {record.get('amorsyn')} ({where}), {record.get('python')}, {libs}; BLAS: {blas or 'none seen'}; "
        f"torch threads {record.get('torch_threads')}; CPU: {record.get('cpu')} x{record.get('cpu_count')}"
    )
