"""The tutorials under docs/tutorials run as written, at smoke size, so they cannot go stale.

A page's ```python blocks run in order in one namespace, in a fresh working directory (the files
they write land there). A block whose first line is ``# file: NAME.py`` is the content of a file
the reader saves: it is written to NAME.py there (importable, as for a reader who runs Python in
that directory) instead of being run. Each page has one line of sizes ending in
``# smoke: VALUES``; here the values after ``# smoke:`` replace the ones before it.
"""

from __future__ import annotations

import linecache
import re
import sys
from pathlib import Path

import pytest
import torch

ROOT = Path(__file__).parents[1]
TUTORIALS = ROOT / "docs" / "tutorials"
PAGES = ("ball-toy.md", "your-own-problem.md")

BLOCK = re.compile(r"^```python\n(.*?)^```[ \t]*$", re.S | re.M)
SIZES = re.compile(
    r"^(?P<names>[A-Za-z_][\w, ]*?)\s*=\s*(?P<values>[^#\n]+?)\s*#\s*smoke:\s*(?P<smoke>[^#\n]+?)\s*$", re.M
)
FILE = re.compile(r"\A# file: (?P<name>[\w.-]+\.py)\n")
IMAGE = re.compile(r"!\[[^\]]*\]\((?P<target>[^)\s]+)\)")
LINK = re.compile(r"(?<!!)\[[^\]]*\]\((?P<target>[^)\s]+)\)")


def python_blocks(page: Path) -> list[str]:
    return BLOCK.findall(Path(page).read_text())


def smoke_sized(code: str) -> str:
    """``code`` with its sizes line's values replaced by the ones after ``# smoke:``."""
    return SIZES.sub(lambda m: f"{m['names']} = {m['smoke']}", code)


def run_page(page: Path, directory: Path, *, smoke: bool = True, echo=None) -> dict:
    """Run a page's blocks in ``directory`` (the working directory, first on ``sys.path``); returns
    the namespace. ``echo(i, code)`` is called before each block that runs. A block that raises
    raises here, its traceback showing the page's lines."""
    import os

    page = Path(page)
    namespace: dict = {"__name__": "__tutorial__"}
    before = set(sys.modules)
    cwd = os.getcwd()
    os.chdir(directory)
    sys.path.insert(0, str(directory))
    try:
        for i, code in enumerate(python_blocks(page), 1):
            if smoke:
                code = smoke_sized(code)
            written = FILE.match(code)
            if written:
                (directory / written["name"]).write_text(code)
                continue
            filename = f"<{page.name}, python block {i}>"
            # tracebacks show the page's own lines
            linecache.cache[filename] = (len(code), None, code.splitlines(True), filename)
            if echo is not None:
                echo(i, code)
            exec(compile(code, filename, "exec"), namespace)
    finally:
        os.chdir(cwd)
        sys.path.remove(str(directory))
        for name in set(sys.modules) - before:  # the page's own modules, written in directory
            if str(directory) in str(getattr(sys.modules[name], "__file__", "") or ""):
                del sys.modules[name]
    return namespace


@pytest.mark.parametrize("page", PAGES)
def test_tutorial_runs_at_smoke_size(page, tmp_path):
    import matplotlib

    matplotlib.use("Agg")
    torch.set_num_threads(1)
    run_page(TUTORIALS / page, tmp_path)
    import matplotlib.pyplot as plt

    plt.close("all")


@pytest.mark.parametrize("page", PAGES)
def test_tutorial_has_one_sizes_line_in_its_first_block(page):
    blocks = python_blocks(TUTORIALS / page)
    assert blocks, f"{page} has no python blocks"
    text = "\n".join(blocks)
    assert len(SIZES.findall(text)) == 1, f"{page} needs exactly one line of sizes ending in '# smoke: VALUES'"
    assert SIZES.search(blocks[0]), f"{page}: the sizes line belongs in the first python block"
    assert smoke_sized(blocks[0]) != blocks[0]


@pytest.mark.parametrize("page", PAGES)
def test_tutorial_links_stay_inside_docs(page):
    text = (TUTORIALS / page).read_text()
    docs = (ROOT / "docs").resolve()
    for pattern, kind in ((IMAGE, "image"), (LINK, "link")):
        for m in pattern.finditer(text):
            target = m["target"].split("#")[0]
            if not target:
                continue
            assert "://" not in target, f"{page}: {kind} {target} points outside the repository"
            path = (TUTORIALS / target).resolve()
            assert path.is_relative_to(docs), f"{page}: {kind} {target} leaves docs/"
            assert path.exists(), f"{page}: {kind} {target} does not exist"
            if kind == "image":
                assert path.stat().st_size < 200_000, f"{page}: image {target} is over 200 KB"


def test_the_runner_writes_files_substitutes_sizes_and_fails_on_a_raising_block(tmp_path):
    page = tmp_path / "page.md"
    page.write_text(
        "```python\nN, EPOCHS = 1000, 50  # smoke: 3, 1\n```\n\n"
        "```python\n# file: tiny_module.py\nVALUE = 7\n```\n\n"
        "```python\nfrom tiny_module import VALUE\nfrom pathlib import Path\n"
        "Path('out.txt').write_text(str(N * VALUE))\n```\n\n"
        "```text\nnot run\n```\n"
    )
    work = tmp_path / "work"
    work.mkdir()
    namespace = run_page(page, work)
    assert (namespace["N"], namespace["EPOCHS"]) == (3, 1)
    assert (work / "out.txt").read_text() == "21" and (work / "tiny_module.py").is_file()
    assert "tiny_module" not in sys.modules
    assert run_page(page, work, smoke=False)["N"] == 1000

    page.write_text(page.read_text() + "```python\nraise RuntimeError('a broken step')\n```\n")
    with pytest.raises(RuntimeError, match="a broken step"):
        run_page(page, work)
