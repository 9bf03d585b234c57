"""mkdocs hooks for the documentation site (named in ``mkdocs.yml``): the version, and links to
repository files.

The version is read from ``src/amorsyn/_version.py`` (where it is defined once) without importing
amorsyn, and shown in every page's footer.

The guides are written to be read in the repository too, so they link to files beside ``docs/``
(``[examples/two_link_arm.py](../examples/two_link_arm.py)``), which the site does not contain and
mkdocs reports as broken. This hook checks each such link against the repository: a file that
exists becomes a link into the repository browser when ``repo_url`` is set, else its text alone;
a file that does not exist is a warning, so ``mkdocs build --strict`` still fails on it.
An image beside ``docs/`` (a committed report's figure,
``![...](../../results/extruder-path-paper/figures/fig3_shapes.png)``) is copied into the site
under ``repository/`` and its link pointed there, so the page shows the committed figure itself
and no copy of it is kept in ``docs/``. Links inside the docs, and links in code, are left to mkdocs.

A problem's constructor takes its hyperparameters as keywords, which its docstring describes in an
``Options:`` list that mkdocstrings does not read as a section. ``<!-- parameters CLASS -->`` in a
page becomes a table of the constructor's parameters, with their types and defaults from the
source (griffe, which mkdocstrings uses, reads it without importing it) and each one's meaning
from the class docstring's ``Options:`` or ``Attributes:`` list; parameters it does not describe
are described in the comment itself (``name: meaning`` lines). A parameter described nowhere, or a
description of none, is a warning, so the table cannot drift from the signature.
"""

from __future__ import annotations

import logging
import os
import re
from pathlib import Path
from typing import Any

log = logging.getLogger("mkdocs.hooks.repository_links")

LINK = re.compile(r"(?<!!)\[(?P<text>[^\]\n]*)\]\((?P<target>[^)\s#]+)(?P<anchor>#[^)\s]*)?\)")
IMAGE = re.compile(r"!\[(?P<text>[^\]\n]*)\]\((?P<target>[^)\s#]+)\)")
FENCE = re.compile(r"^\s*(```|~~~)")
VERSION = re.compile(r"^__version__\s*=\s*[\"']([^\"']+)[\"']", re.M)
BRANCH = "main"
# where the site keeps the repository's images that pages show
COPIED = "repository"
PARAMETERS = re.compile(r"^<!-- parameters (?P<path>[\w.]+)\n?(?P<extra>.*?)-->$", re.M | re.S)
ENTRY = re.compile(r"^(?P<indent>\s*)(?P<name>\w+): (?P<text>.*)$")
# the base class's own parameter (amorsyn.problem.AbstractProblem.__init__)
REG_WEIGHT = "lambda, the weight of the regularizer in the cost; `None` takes the class's `default_reg_weight` ({})"


def version(root: Path) -> str:
    """amorsyn's version as ``src/amorsyn/_version.py`` defines it."""
    match = VERSION.search((root / "src" / "amorsyn" / "_version.py").read_text())
    if not match:
        raise ValueError("src/amorsyn/_version.py defines no __version__")
    return match[1]


def _unfenced(markdown: str):
    """The lines of ``markdown`` with whether each is outside a fenced code block."""
    fenced = False
    for line in markdown.splitlines(keepends=True):
        if FENCE.match(line):
            fenced = not fenced
            yield line, False
            continue
        yield line, not fenced


def outside_images(markdown: str, page_dir: Path, docs_dir: Path, root: Path) -> list[Path]:
    """The files of the repository outside ``docs_dir`` that ``markdown`` shows as images."""
    found = []
    for line, live in _unfenced(markdown):
        for match in IMAGE.finditer(line) if live else ():
            if _is_relative(match["target"]):
                path = (page_dir / match["target"]).resolve()
                if not path.is_relative_to(docs_dir) and path.is_relative_to(root) and path.is_file():
                    found.append(path)
    return found


def copied_images(markdown: str, page_dir: Path, docs_dir: Path, root: Path, page: str) -> str:
    """``markdown`` with every image outside ``docs_dir`` pointed at its copy under ``COPIED``."""

    def rewrite(match: re.Match[str]) -> str:
        target = match["target"]
        if not _is_relative(target):
            return match[0]
        path = (page_dir / target).resolve()
        if path.is_relative_to(docs_dir):
            return match[0]
        if not path.is_relative_to(root) or not path.is_file():
            log.warning(f"Doc file '{page}' shows the image '{target}', which is not a file of the repository")
            return match[0]
        copy = docs_dir / COPIED / path.relative_to(root)
        return f"![{match['text']}]({Path(os.path.relpath(copy, page_dir)).as_posix()})"

    return "".join(IMAGE.sub(rewrite, line) if live else line for line, live in _unfenced(markdown))


def _is_relative(target: str) -> bool:
    return not (re.match(r"^[a-zA-Z][a-zA-Z0-9+.-]*:", target) or target.startswith("/"))


def repository_links(markdown: str, page_dir: Path, docs_dir: Path, root: Path, repo_url: str | None, page: str) -> str:
    """``markdown`` with every relative link that leaves ``docs_dir`` checked and rewritten."""

    def rewrite(match: re.Match[str]) -> str:
        target = match["target"]
        if not _is_relative(target):
            return match[0]
        path = (page_dir / target).resolve()
        if path.is_relative_to(docs_dir):
            return match[0]
        if not path.is_relative_to(root) or not path.exists():
            log.warning(f"Doc file '{page}' links to '{target}', which is not a file of the repository")
            return match[0]
        if repo_url:
            kind = "tree" if path.is_dir() else "blob"
            url = f"{repo_url.rstrip('/')}/{kind}/{BRANCH}/{path.relative_to(root).as_posix()}"
            return f"[{match['text']}]({url}{match['anchor'] or ''})"
        return match["text"]

    return "".join(LINK.sub(rewrite, line) if live else line for line, live in _unfenced(markdown))


def _described(text: str, headers: tuple[str, ...] = ("Options:", "Attributes:")) -> dict[str, str]:
    """``name: meaning`` entries of a docstring's lists under ``headers`` (of all ``text`` if none)."""
    found: dict[str, str] = {}
    inside, name, indent = not headers, None, 0
    for line in text.splitlines():
        if headers and line.strip() in headers:
            inside, name, indent = True, None, -1
            continue
        if not inside or not line.strip():
            inside = inside and not (headers and name is not None)  # a blank line ends a list
            continue
        match, depth = ENTRY.match(line), len(line) - len(line.lstrip())
        if match and indent in (-1, depth):
            name, indent = match["name"], depth
            found[name] = match["text"].strip()
        elif name is not None and depth > indent:
            found[name] += " " + line.strip()
        else:
            inside, name = not headers, None
    return found


def _griffe_class(path: str, root: Path) -> Any:
    import griffe

    package = _griffe_class.__dict__.setdefault("package", {})
    top = path.split(".")[0]
    if top not in package:
        package[top] = griffe.load(top, search_paths=[str(root / "src")])
    return package[top][path.split(".", 1)[1]]


def parameter_table(path: str, extra: str, root: Path, page: str) -> str:
    """The markdown table of ``path``'s constructor parameters (see the module docstring)."""
    cls = _griffe_class(path, root)
    init = cls.all_members["__init__"]
    meanings = {**_described(extra, ()), **_described(cls.docstring.value if cls.docstring else "")}
    rows = ["| parameter | type | default | meaning |", "|---|---|---|---|"]
    for parameter in init.parameters:
        if parameter.name == "self" or parameter.kind.value.startswith("variadic"):
            continue
        meaning = meanings.pop(parameter.name, None)
        if meaning is None and parameter.name == "reg_weight" and "default_reg_weight" in cls.all_members:
            meaning = REG_WEIGHT.format(cls.all_members["default_reg_weight"].value)
        if meaning is None:
            log.warning(f"Doc file '{page}': {path}'s parameter '{parameter.name}' is described nowhere")
            meaning = ""
        kind = f"`{str(parameter.annotation).replace('|', '&#124;')}`" if parameter.annotation else ""
        default = str(parameter.default) if parameter.default is not None else None
        constant = cls.module.members.get(default) if default else None
        if constant is not None and getattr(constant, "value", None) is not None:
            default = str(constant.value)  # a module constant, shown as its value
        default = f"`{default}`" if default is not None else "required"
        cell = meaning.replace("|", "\\|")
        rows.append(f"| `{parameter.name}` | {kind} | {default} | {cell} |")
    for name in _described(extra, ()):
        if name in meanings:
            log.warning(f"Doc file '{page}' describes '{name}', which is not a parameter of {path}")
    return "\n".join(rows)


def parameter_tables(markdown: str, root: Path, page: str) -> str:
    return PARAMETERS.sub(lambda m: parameter_table(m["path"], m["extra"], root, page), markdown)


def _paths(config: Any) -> tuple[Path, Path]:
    return Path(config["docs_dir"]).resolve(), Path(config["config_file_path"]).resolve().parent


def on_config(config: Any, **kwargs: Any) -> Any:
    _, root = _paths(config)
    config["extra"]["version"] = version(root)
    config["copyright"] = f"amorsyn {config['extra']['version']}, MIT License"
    return config


def on_files(files: Any, *, config: Any, **kwargs: Any) -> Any:
    from mkdocs.structure.files import File

    docs_dir, root = _paths(config)
    wanted: set[Path] = set()
    for file in files.documentation_pages():
        page_dir = (docs_dir / file.src_uri).parent
        wanted.update(outside_images(Path(file.abs_src_path).read_text(), page_dir, docs_dir, root))
    for path in sorted(wanted):
        uri = f"{COPIED}/{path.relative_to(root).as_posix()}"
        files.append(File.generated(config, uri, abs_src_path=str(path)))
    return files


def on_page_markdown(markdown: str, *, page: Any, config: Any, files: Any, **kwargs: Any) -> str:
    docs_dir, root = _paths(config)
    page_dir = (docs_dir / page.file.src_uri).parent
    markdown = copied_images(markdown, page_dir, docs_dir, root, page.file.src_uri)
    markdown = parameter_tables(markdown, root, page.file.src_uri)
    return repository_links(markdown, page_dir, docs_dir, root, config.get("repo_url"), page.file.src_uri)
