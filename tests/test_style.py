"""The tree passes its linter and type checker as pyproject.toml configures them ([tool.ruff], [tool.pyright])."""

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).parents[1]


def _run(*argv: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", *argv], cwd=ROOT, capture_output=True, text=True)


def test_ruff_finds_nothing():
    result = _run("ruff", "check", "--no-cache", ".")
    assert result.returncode == 0, result.stdout + result.stderr


def test_the_tree_is_formatted():
    result = _run("ruff", "format", "--check", ".")
    assert result.returncode == 0, result.stdout + result.stderr


@pytest.mark.skipif(shutil.which("node") is None, reason="pyright runs on Node.js")
def test_pyright_finds_nothing_in_the_package():
    # the interpreter running the tests is the one whose packages pyright resolves imports against
    result = _run("pyright", "--pythonpath", sys.executable)
    assert result.returncode == 0, result.stdout[-5000:] + result.stderr[-2000:]
