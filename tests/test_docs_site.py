"""The documentation site builds with `mkdocs build --strict`: every page of the nav exists, no
link or anchor is broken, and every docstring mkdocstrings renders parses."""

import importlib.util
import logging
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).parents[1]


def _hooks():
    spec = importlib.util.spec_from_file_location("mkdocs_hooks", ROOT / "scripts" / "mkdocs_hooks.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_site_builds_strict(tmp_path):
    for module in ("mkdocs", "material", "mkdocstrings", "mkdocstrings_handlers.python"):
        if importlib.util.find_spec(module.split(".")[0]) is None or importlib.util.find_spec(module) is None:
            pytest.skip(f"{module} is not installed: pip install -e '.[docs]' to build the documentation site")
    env = {**os.environ, "NO_MKDOCS_2_WARNING": "1"}
    result = subprocess.run(
        [
            sys.executable,
            "-m",
            "mkdocs",
            "build",
            "--strict",
            "--config-file",
            str(ROOT / "mkdocs.yml"),
            "--site-dir",
            str(tmp_path / "site"),
        ],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )
    problems = [line for line in result.stderr.splitlines() if line.startswith(("WARNING", "ERROR"))]
    assert result.returncode == 0, "mkdocs build --strict failed:\n" + "\n".join(problems or [result.stderr[-3000:]])
    assert (tmp_path / "site" / "index.html").is_file()
    assert (tmp_path / "site" / "api" / "problem" / "index.html").is_file()


def test_links_to_repository_files(tmp_path, caplog):
    """Guides link to files beside docs/: an existing one becomes its text (or a link into the
    repository browser), a missing one is a warning, which fails the strict build."""
    hooks = _hooks()
    docs = ROOT / "docs"
    text = "see [`examples/two_link_arm.py`](../examples/two_link_arm.py) and [the concepts](concepts.md)\n"
    assert hooks.repository_links(text, docs, docs, ROOT, None, "page.md") == (
        "see `examples/two_link_arm.py` and [the concepts](concepts.md)\n"
    )
    linked = hooks.repository_links(text, docs, docs, ROOT, "https://example.org/amorsyn", "page.md")
    assert "(https://example.org/amorsyn/blob/main/examples/two_link_arm.py)" in linked
    fenced = "```\n[x](../nowhere.py)\n```\n"
    assert hooks.repository_links(fenced, docs, docs, ROOT, None, "page.md") == fenced
    with caplog.at_level(logging.WARNING):
        hooks.repository_links("[x](../nowhere.py)\n", docs, docs, ROOT, None, "page.md")
    assert "nowhere.py" in caplog.text
