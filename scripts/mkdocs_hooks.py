"""mkdocs hooks for the documentation site (named in ``mkdocs.yml``): links to repository files.

The guides are written to be read in the repository too, so they link to files beside ``docs/``
(``[examples/two_link_arm.py](../examples/two_link_arm.py)``), which the site does not contain and
mkdocs reports as broken. This hook checks each such link against the repository: a file that
exists becomes a link into the repository browser when ``repo_url`` is set, else its text alone;
a file that does not exist is a warning, so ``mkdocs build --strict`` still fails on it.
Links inside the docs, and links in code, are left to mkdocs.
"""

from __future__ import annotations

import logging
import re
from pathlib import Path
from typing import Any

log = logging.getLogger("mkdocs.hooks.repository_links")

LINK = re.compile(r"(?<!!)\[(?P<text>[^\]\n]*)\]\((?P<target>[^)\s#]+)(?P<anchor>#[^)\s]*)?\)")
FENCE = re.compile(r"^\s*(```|~~~)")
BRANCH = "main"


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

    out, fenced = [], False
    for line in markdown.splitlines(keepends=True):
        if FENCE.match(line):
            fenced = not fenced
            out.append(line)
            continue
        out.append(line if fenced else LINK.sub(rewrite, line))
    return "".join(out)


def on_page_markdown(markdown: str, *, page: Any, config: Any, files: Any, **kwargs: Any) -> str:
    docs_dir = Path(config["docs_dir"]).resolve()
    root = Path(config["config_file_path"]).resolve().parent
    page_dir = (docs_dir / page.file.src_uri).parent
    return repository_links(markdown, page_dir, docs_dir, root, config.get("repo_url"), page.file.src_uri)
