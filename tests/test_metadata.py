"""The project's metadata says one thing in every place: version, exports, license, citation."""

import re
import subprocess
import sys
import tomllib
from pathlib import Path

import amorsyn

ROOT = Path(__file__).parents[1]


def _cff_field(text: str, key: str, indent: str = "") -> str:
    match = re.search(rf"^{indent}{key}: *(.+)$", text, re.M)
    assert match, f"CITATION.cff has no top-level {key}"
    return match.group(1).strip().strip("\"'")


def test_the_version_is_defined_once_in_the_package():
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())
    assert "version" not in project["project"] and "version" in project["project"]["dynamic"]
    assert project["tool"]["setuptools"]["dynamic"]["version"] == {"attr": "amorsyn._version.__version__"}
    assert re.fullmatch(r"\d+\.\d+\.\d+", amorsyn.__version__)


def test_the_version_is_read_without_pytorch():
    code = "import sys, amorsyn; print(amorsyn.__version__, 'torch' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()
    assert out == [amorsyn.__version__, "False"]


def test_citation_and_changelog_follow_the_version():
    cff = (ROOT / "CITATION.cff").read_text()
    assert _cff_field(cff, "cff-version") == "1.2.0"
    assert _cff_field(cff, "version") == amorsyn.__version__
    assert _cff_field(cff, "license") == "MIT"
    assert _cff_field(cff, "type", "  ") == "conference-paper"
    changelog = (ROOT / "CHANGELOG.md").read_text()
    assert "## [Unreleased]" in changelog
    assert re.search(rf"^## \[{re.escape(amorsyn.__version__)}\] - \d{{4}}-\d{{2}}-\d{{2}}$", changelog, re.M)


def test_the_license_is_the_one_pyproject_names():
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    assert project["license"] == {"text": "MIT"}
    assert (ROOT / "LICENSE").read_text().startswith("MIT License")


def test_the_spelled_out_exports_are_the_lazy_ones():
    assert amorsyn.__all__ == sorted([*amorsyn._EXPORTS, "__version__"])
    assert all(getattr(amorsyn, name) is not None for name in amorsyn._EXPORTS)


def test_an_exported_function_is_not_hidden_by_its_module():
    """``amorsyn.judge.evaluation`` is the function even when its module was imported first."""
    import subprocess
    import sys

    code = (
        "import amorsyn.pipeline, types; from amorsyn import evaluate; "
        "assert isinstance(evaluate, types.FunctionType), evaluate; "
        "from amorsyn.judge.evaluation import network_method; assert callable(network_method)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
