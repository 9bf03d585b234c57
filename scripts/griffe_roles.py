"""A griffe extension for the documentation site: Sphinx roles in docstrings shown as code.

The docstrings cross-reference with Sphinx roles (``:func:`train_loop```, ``:class:`~amorsyn.store.rundir.RunDir```).
mkdocstrings renders docstrings as Markdown, where such a role would print its ``:func:`` prefix;
this extension, named in ``mkdocs.yml``, drops the prefix and keeps the name as a code span (the
last component only where the role starts with ``~``, as Sphinx shows it). The source is not touched.
"""

from __future__ import annotations

import re
from typing import Any

import griffe

ROLE = re.compile(r":(?:py:)?(?:func|class|meth|mod|data|attr|obj|exc|const):`(~?)([^`]+)`")


def plain_roles(text: str) -> str:
    """``text`` with every Sphinx role replaced by a Markdown code span of its target."""

    def code(match: re.Match[str]) -> str:
        short, target = match.groups()
        return f"`{target.rsplit('.', 1)[-1] if short else target}`"

    return ROLE.sub(code, text)


class PlainRoles(griffe.Extension):
    """Rewrite the roles of every docstring as griffe loads it."""

    def on_instance(self, *, obj: griffe.Object, **kwargs: Any) -> None:
        if obj.docstring is not None:
            obj.docstring.value = plain_roles(obj.docstring.value)
