"""Material presets of the taut-fiber leash (``LeashParams``) and their TOML preset files.

**The shipped presets are assumptions, not calibrations.** No real printer has calibrated
them. They were chosen by hand, as placeholders until a printer calibrates them
(``amorsyn calibrate extruder-path``), for three reasons:

* The paper calibrated its Bullet simulator per material on printed sines of amplitude
  3.0-6.5 cm, but the fitted lines exist only in figures missing from the paper's LaTeX.
  So no real target is available.
* The authors' calibrated Bullet settings make carbon fiber the stiffer, more strongly
  dragged material (spring stiffness 15.2 vs 15.0, head friction 1.81 vs 1.51). So carbon
  fiber gets the longer free span.
* The magnitudes sit near the leash fitted to a pybullet link chain. Each bending length is
  l / 3, the stiffest setting allowed.

Their simulated response to sines of wavelength 1.0, amplitudes 0.30-0.65, is

* carbon-fiber: printed = 0.906 A - 0.017; the corners of the authors' square (side
  1.0875) are cut by 0.075;
* kevlar: printed = 0.932 A - 0.011; the square's corners are cut by 0.061.

Replace them with ``amorsyn calibrate extruder-path`` on measurements from your printer
(:mod:`amorsyn.applications.printing.calibrate`).

Preset file format: one flat TOML table. ``name`` and ``source`` are optional strings; the
other keys are ``LeashParams`` fields, and ``element_length`` and ``fiber_limit`` may be
omitted (their defaults apply):

    name = "carbon-fiber"
    source = "assumption: feasibility-study placeholder, not calibrated"
    free_length = 0.15
    bending_length = 0.05
    element_length = 0.01
    fiber_limit = 4.35

The file is written by hand, since the table is flat. No TOML writer dependency is needed.
"""

from __future__ import annotations

import json
import tomllib
from collections.abc import Mapping
from dataclasses import fields
from pathlib import Path
from types import MappingProxyType

from amorsyn.problems.extruder_path.leash import LeashParams

__all__ = [
    "MATERIALS",
    "MATERIAL_SOURCES",
    "load_material",
    "load_preset",
    "material",
    "save_preset",
]

_ASSUMED = "assumption: feasibility-study placeholder, not calibrated"

MATERIALS: Mapping[str, LeashParams] = MappingProxyType(
    {
        "carbon-fiber": LeashParams(free_length=0.15, bending_length=0.05, element_length=0.01),
        "kevlar": LeashParams(free_length=0.12, bending_length=0.04, element_length=0.01),
    }
)
"""Shipped presets by name. They are assumptions; see the module docstring."""

MATERIAL_SOURCES: Mapping[str, str] = MappingProxyType({name: _ASSUMED for name in MATERIALS})
"""Where each shipped preset's values come from."""

_PARAM_KEYS = tuple(f.name for f in fields(LeashParams))
_TEXT_KEYS = ("name", "source")


def material(name: str) -> LeashParams:
    """Return a shipped preset by name (``"carbon-fiber"`` or ``"kevlar"``).

    Raises:
        ValueError: if the name is unknown.
    """
    try:
        return MATERIALS[name]
    except KeyError:
        raise ValueError(f"unknown material {name!r}; known: {', '.join(sorted(MATERIALS))}") from None


def load_material(name_or_path: str | Path) -> LeashParams:
    """Return a shipped preset by name, or else load a preset TOML file from that path.

    Raises:
        ValueError: if it is neither a known name nor an existing file, or the file is invalid.
    """
    if isinstance(name_or_path, str) and name_or_path in MATERIALS:
        return MATERIALS[name_or_path]
    path = Path(name_or_path)
    if not path.is_file():
        raise ValueError(
            f"{str(name_or_path)!r} is neither a material ({', '.join(sorted(MATERIALS))}) nor a preset file"
        )
    return load_preset(path)


def load_preset(path: str | Path) -> LeashParams:
    """Read a preset TOML file (format in the module docstring).

    Raises:
        ValueError: on invalid TOML, unknown or missing keys, or invalid values.
    """
    path = Path(path)
    try:
        table = tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as err:
        raise ValueError(f"{path}: invalid TOML: {err}") from None
    unknown = sorted(set(table) - set(_PARAM_KEYS) - set(_TEXT_KEYS))
    if unknown:
        raise ValueError(f"{path}: unknown preset key(s): {', '.join(unknown)}")
    missing = [key for key in ("free_length", "bending_length") if key not in table]
    if missing:
        raise ValueError(f"{path}: missing preset key(s): {', '.join(missing)}")
    for key in _TEXT_KEYS:
        if key in table and not isinstance(table[key], str):
            raise ValueError(f"{path}: {key} must be a string")
    try:
        return LeashParams(**{key: table[key] for key in _PARAM_KEYS if key in table})
    except ValueError as err:
        raise ValueError(f"{path}: {err}") from None


def save_preset(path: str | Path, params: LeashParams, *, name: str | None = None, source: str | None = None) -> Path:
    """Write ``params`` as a preset TOML file that ``load_preset`` reads back exactly.

    Args:
        path: file to write (overwritten).
        params: the parameters.
        name: optional material name stored in the file.
        source: optional provenance note (e.g. "calibrated on printer X, 2025-01-31").

    Returns:
        The path written.
    """
    path = Path(path)
    lines = ["# amorsyn extruder-path material preset (taut-fiber leash model)"]
    for key, text in (("name", name), ("source", source)):
        if text is not None:
            # A JSON string literal is also a valid TOML basic string.
            lines.append(f"{key} = {json.dumps(text, ensure_ascii=False)}")
    for key in _PARAM_KEYS:
        # LeashParams values are finite floats; repr() is their shortest round-tripping
        # spelling and valid TOML.
        lines.append(f"{key} = {getattr(params, key)!r}")
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path
