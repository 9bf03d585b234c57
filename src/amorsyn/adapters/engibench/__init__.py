"""EngiBench (``pip install amorsyn[engibench]``) problems as amorsyn problems.

:mod:`amorsyn.adapters.engibench.problem` holds the adapter; this module only says which of its
problems are installed and what ``amorsyn problems`` shows of them, without importing EngiBench
(whose import pulls in PyTorch and SciPy).
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

_BEAMS2D_CARD = {
    "requires": ("cvxopt",),  # engibench[beams2d]
    "presets": ("smoke", "quick"),
    "simulators": (),
}
ADAPTED = {
    "engibench:beams2d": {
        "reference": "amorsyn.adapters.engibench.problem:Beams2D",
        "module_file": "problems/beams2d/v1.py",
        "summary": (
            "EngiBench Beams2D: 50 x 100 densities of an MBB half-beam -> compliance, given volfrac, rmin, forcedist."
        ),
        **_BEAMS2D_CARD,
    },
    "engibench:beams2d-v0": {
        "reference": "amorsyn.adapters.engibench.problem:Beams2DV0",
        "module_file": "problems/beams2d/v0.py",
        "summary": (
            "EngiBench Beams2D v0: as engibench:beams2d, but its optimizer's warm start keeps a density at 0 at 0."
        ),
        **_BEAMS2D_CARD,
    },
    "engibench:thermoelastic2d": {
        "reference": "amorsyn.adapters.engibench.thermoelastic2d:ThermoElastic2D",
        "module_file": "problems/thermoelastic2d/v0.py",
        "summary": (
            "EngiBench ThermoElastic2D: 64 x 64 densities -> structural and thermal compliance, given volfrac, weight."
        ),
        "requires": ("mmapy",),  # engibench[thermoelastic2d]
        "presets": ("smoke", "quick"),
        "simulators": (),
    },
}
"""The EngiBench problems with an adapter, by amorsyn name: the class, the EngiBench file and the
packages its extra installs, and the card ``amorsyn problems`` shows (tests check it against the class)."""


def _installed(entry: dict) -> bool:
    spec = importlib.util.find_spec("engibench")
    if spec is None or not spec.submodule_search_locations:
        return False
    root = Path(next(iter(spec.submodule_search_locations)))
    return (root / entry["module_file"]).is_file() and all(importlib.util.find_spec(m) for m in entry["requires"])


def installed_references() -> dict[str, str]:
    """amorsyn name -> ``module:Class`` of every adapted EngiBench problem that is installed."""
    return {name: entry["reference"] for name, entry in ADAPTED.items() if _installed(entry)}
