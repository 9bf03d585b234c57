"""The committed results/ directory: within its size budget, and only of the kinds results/README.md lists."""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "results"
BUDGET_BYTES = 40 * 10**6
"""What results/ may hold in all (40 MB): reports and the parts that rebuild them, not networks or data."""


def _git(*args: str) -> list[str] | None:
    """The NUL-separated output of a git command in the repository, or None outside a git checkout."""
    try:
        done = subprocess.run(["git", *args], cwd=ROOT, capture_output=True, check=True)
    except (OSError, subprocess.CalledProcessError):
        return None
    return [name for name in done.stdout.decode().split("\0") if name]


def committed_files() -> list[Path]:
    """The files under results/ a commit of the working tree would hold: tracked or new, not ignored
    (so a local rerun's data and networks do not count); every file where there is no git checkout."""
    names = _git("ls-files", "-z", "--cached", "--others", "--exclude-standard", "--", "results")
    if names is None:
        return sorted(p for p in RESULTS.rglob("*") if p.is_file())
    return sorted({ROOT / name for name in names if (ROOT / name).is_file()})


def glob_pattern(glob: str) -> re.Pattern[str]:
    """A README glob as a regular expression: ``*`` any name within one folder, ``**/`` any folders."""
    out, i = "", 0
    while i < len(glob):
        if glob.startswith("**/", i):
            out, i = out + "(?:[^/]+/)*", i + 3
        elif glob[i] == "*":
            out, i = out + "[^/]*", i + 1
        else:
            out, i = out + re.escape(glob[i]), i + 1
    return re.compile(out + r"\Z")


def listed_kinds() -> list[str]:
    """The globs in the first column of the README's "Kinds of file" table."""
    text = (RESULTS / "README.md").read_text()
    assert "## Kinds of file" in text, "results/README.md has no 'Kinds of file' section"
    section = text.split("## Kinds of file", 1)[1].split("\n## ", 1)[0]
    return re.findall(r"^\| `([^`]+)` \|", section, flags=re.MULTILINE)


def relative(path: Path) -> str:
    return path.relative_to(RESULTS).as_posix()


def test_the_readme_globs_match_within_folders_only():
    assert glob_pattern("*/figures/*.png").match("soft-robot-paper/figures/samples.png")
    assert not glob_pattern("*/figures/*.png").match("soft-robot-paper/figures/old/samples.png")
    assert glob_pattern("*/runs/**/run.json").match("a/runs/seed-0/reg-1.5/encoder/surrogate/run.json")
    assert glob_pattern("*/runs/**/run.json").match("a/runs/run.json")
    assert not glob_pattern("*/runs/**/run.json").match("a/runs/seed-0/model.pt")
    assert not glob_pattern("*/parts/seed-0/reg-0.05/*.theta.npy").match("a/parts/seed-0/reg-0.055/x.theta.npy")


def test_results_stay_within_their_budget():
    files = committed_files()
    assert files, "no committed results found"
    total = sum(p.stat().st_size for p in files)
    largest = sorted(files, key=lambda p: p.stat().st_size, reverse=True)[:5]
    assert total <= BUDGET_BYTES, (
        f"results/ holds {total / 1e6:.1f} MB, over {BUDGET_BYTES / 1e6:.0f} MB; largest: "
        + ", ".join(f"{relative(p)} ({p.stat().st_size / 1e6:.2f} MB)" for p in largest)
    )


def test_every_committed_result_is_of_a_kind_the_readme_lists():
    kinds = listed_kinds()
    assert kinds, "results/README.md lists no kinds of file"
    patterns = [glob_pattern(k) for k in kinds]
    files = [relative(p) for p in committed_files()]
    unlisted = [f for f in files if not any(p.match(f) for p in patterns)]
    assert not unlisted, f"{len(unlisted)} files of no kind results/README.md lists, e.g. {unlisted[:5]}"


def test_no_committed_result_is_of_a_kind_gitignore_drops():
    """A file forced past .gitignore (a network's weights, the data) would pass the kinds above
    only where a glob is broad; git knows which tracked files its rules exclude."""
    ignored = _git("ls-files", "-z", "--cached", "--ignored", "--exclude-standard", "--", "results")
    if ignored is None:
        pytest.skip("not a git checkout")
    assert not [name for name in ignored if (ROOT / name).is_file()]
