"""EngiBench (``pip install amorsyn[engibench]``) problems as amorsyn problems.

:mod:`amorsyn.adapters.engibench.problem` holds the adapter; this module only says which of its
problems are installed, without importing EngiBench (``amorsyn problems`` reads it).
"""

from __future__ import annotations

import importlib.util

ADAPTED = {"engibench:beams2d": ("engibench.problems.beams2d.v0", "amorsyn.adapters.engibench.problem:Beams2D")}
"""The EngiBench problems with an adapter: amorsyn name -> (EngiBench module, ``module:Class``)."""


def installed_references() -> dict[str, str]:
    """amorsyn name -> ``module:Class`` of every adapted EngiBench problem whose module is installed."""
    out = {}
    for name, (module, reference) in ADAPTED.items():
        try:
            found = importlib.util.find_spec(module) is not None
        except ModuleNotFoundError:  # engibench itself is not installed
            found = False
        if found:
            out[name] = reference
    return out
