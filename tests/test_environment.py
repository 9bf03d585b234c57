"""The environment record: what it holds, and what it says where it cannot know."""

from __future__ import annotations

import json
import subprocess

import numpy
import torch

from amorsyn import __version__
from amorsyn.store import environment


def test_the_record_names_versions_blas_threads_and_cpu():
    record = environment.environment()
    json.dumps(record)  # JSON-ready
    assert record["amorsyn"] == __version__
    assert record["versions"] == environment.library_versions()
    assert record["versions"]["torch"] == torch.__version__ and record["versions"]["numpy"] == numpy.__version__
    assert record["torch_threads"] == torch.get_num_threads()
    assert any(b["user_api"] == "blas" and b["num_threads"] >= 1 for b in record["blas"])
    assert record["cpu"] and record["cpu_count"] >= 1
    line = environment.summary(record)
    assert f"torch {torch.__version__}" in line and record["cpu"] in line


def test_the_source_commit_is_this_checkouts(monkeypatch):
    environment.source_revision.cache_clear()
    revision = environment.source_revision()
    head = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, check=False)
    if head.returncode == 0:  # the suite runs in a git checkout of the project
        assert revision["commit"] == head.stdout.strip() and isinstance(revision["dirty"], bool)


def test_without_git_the_commit_is_unknown_not_guessed(monkeypatch):
    def no_git(*args, **kwargs):
        raise FileNotFoundError("git")

    environment.source_revision.cache_clear()
    monkeypatch.setattr(subprocess, "run", no_git)
    try:
        assert environment.source_revision() == {"commit": None, "dirty": None}
        assert "source commit unknown" in environment.summary(environment.environment())
    finally:
        environment.source_revision.cache_clear()


def test_an_unrecorded_environment_says_so():
    assert environment.summary(None) == "not recorded"
