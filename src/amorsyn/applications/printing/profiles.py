"""Printer profiles of ``amorsyn plan --printer``: TOML files saying how a printer runs a fiber job.

A profile is a shipped name (``generic-marlin``, ``cutter-mcode-axis``, ``servo-cut-e``: the files
in ``profiles/`` beside this module) or a path to a ``.toml`` file with the fields of
:class:`PrinterProfile`. Every length is in the profile's ``units`` (``mm`` or ``in``), speeds in
those units per minute. The fields and the conventions of the shipped profiles are described on the
fiber-printing page of the documentation.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, fields
from pathlib import Path

PROFILE_DIR = Path(__file__).with_name("profiles")
"""The shipped profiles, one ``NAME.toml`` each."""

FEED_MODES = ("relative", "absolute")
FIRMWARES = ("marlin", "klipper", "any")

MIN_EXTRUDE_TEMPERATURE = 170.0
"""Marlin's ``EXTRUDE_MINTEMP`` and Klipper's ``min_extrude_temp`` default: colder, E moves are refused."""

LIMITS_MM = {
    "bed": (1.0, 10_000.0),
    "print_height": (0.0, 1000.0),
    "travel_height": (0.0, 1000.0),
    "print_speed": (1.0, 60_000.0),
    "travel_speed": (1.0, 60_000.0),
    "min_fiber_length": (0.0, 10_000.0),
    "cutter_offset": (0.0, 1000.0),
}
"""The range of each length (mm) and speed (mm/min) a profile may hold; outside it the value is a typo."""

__all__ = ["PROFILE_DIR", "PrinterProfile", "load_profile", "shipped_profiles", "with_print_speed"]


@dataclass(frozen=True)
class PrinterProfile:
    """How one printer runs a fiber job (lengths in ``units``, speeds in ``units`` per minute).

    Attributes:
        name: the profile's name (its file's stem).
        description: one line on the convention it follows.
        units: ``mm`` (G21) or ``in`` (G20).
        bed: ``(x, y)`` size of the bed; moves must stay in ``[0, x] x [0, y]``.
        print_height: nozzle height Z while laying fiber.
        print_speed: feed rate F of the laying moves.
        travel_height: nozzle height Z for travel between paths.
        travel_speed: feed rate F of travel moves.
        min_fiber_length: shortest fiber path the printer can lay (and cut).
        cutter_offset: fiber length between the cutter and the nozzle tip: the cut is issued
            when this much of the path's fiber is left to leave the nozzle, and this much is
            re-fed before the next path (0: at the path's end, nothing re-fed).
        cut_gcode: the line(s) that cut the fiber.
        feed_axis: the axis letter driving the fiber (``E`` or a separate axis such as ``A``).
        feed_ratio: feed-axis units per unit of fiber.
        feed_mode: ``relative`` (each move carries its own feed) or ``absolute`` (the axis
            position, set to 0 by ``G92`` at each path's start).
        start_gcode: lines before the job (after the units and positioning lines).
        end_gcode: lines after the job.
        nozzle_temperature: degrees C the nozzle is heated to before the job (0: not heated; an
            ``E``-fed profile needs at least ``MIN_EXTRUDE_TEMPERATURE``, below which Marlin and
            Klipper refuse E moves, unless its start G-code allows cold extrusion with ``M302``).
        bed_temperature: degrees C of the bed (0: not heated).
        firmware: the firmware the program is written for (``marlin``, ``klipper`` or ``any``).
        requires: the firmware features the program relies on, one line each (printed in the
            program's header and in ``plan.json``).
        macros: firmware configuration that defines the program's custom commands (a Klipper
            ``[gcode_macro CUT]`` section, a Marlin ``M810`` definition), written beside the job as
            ``macros.txt``.
    """

    name: str
    description: str
    units: str
    bed: tuple[float, float]
    print_height: float
    print_speed: float
    travel_height: float
    travel_speed: float
    min_fiber_length: float
    cutter_offset: float
    cut_gcode: str
    feed_axis: str
    feed_ratio: float
    feed_mode: str
    start_gcode: str = ""
    end_gcode: str = ""
    nozzle_temperature: float = 0.0
    bed_temperature: float = 0.0
    firmware: str = "any"
    requires: tuple[str, ...] = ()
    macros: str = ""

    @property
    def mm_per_unit(self) -> float:
        return 25.4 if self.units == "in" else 1.0

    @property
    def bed_mm(self) -> tuple[float, float]:
        return (self.bed[0] * self.mm_per_unit, self.bed[1] * self.mm_per_unit)


def shipped_profiles() -> list[str]:
    """The names of the shipped profiles."""
    return sorted(p.stem for p in PROFILE_DIR.glob("*.toml"))


def load_profile(name_or_path: str | Path) -> PrinterProfile:
    """A shipped profile by name, or a profile TOML file.

    Raises:
        ValueError: an unknown name, an unreadable file, a missing, unknown or invalid field, with a
            one-line message.
    """
    text = str(name_or_path)
    path = Path(text)
    if not (text.endswith(".toml") or path.is_file()):
        path = PROFILE_DIR / f"{text}.toml"
        if not path.is_file():
            raise ValueError(
                f"unknown printer profile {text!r}; shipped: {', '.join(shipped_profiles())}, or a .toml file"
            )
    if not path.is_file():
        raise ValueError(f"printer profile {path} does not exist")
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError, OSError) as e:
        raise ValueError(f"cannot read printer profile {path}: {str(e).splitlines()[0]}") from None
    known = {f.name for f in fields(PrinterProfile)} - {"name"}
    unknown = sorted(set(data) - known)
    if unknown:
        raise ValueError(f"printer profile {path}: unknown field {unknown[0]!r} (fields: {', '.join(sorted(known))})")
    optional = ("name", "start_gcode", "end_gcode", "nozzle_temperature", "bed_temperature", "firmware", "requires")
    required = {f.name for f in fields(PrinterProfile) if f.name not in (*optional, "macros")}
    missing = sorted(required - set(data))
    if missing:
        raise ValueError(f"printer profile {path}: missing field {missing[0]!r}")
    try:
        profile = PrinterProfile(name=path.stem, **_typed(data))
    except (TypeError, ValueError) as e:
        raise ValueError(f"printer profile {path}: {e}") from None
    _check(profile, path)
    return profile


def _typed(data: dict) -> dict:
    """The TOML values as the dataclass's types (numbers as floats, text as str)."""
    out = dict(data)
    numbers = ("print_height", "print_speed", "travel_height", "travel_speed", "min_fiber_length")
    for key in (*numbers, "cutter_offset", "feed_ratio"):
        out[key] = _number(data[key], key)
    bed = data["bed"]
    if not (isinstance(bed, list) and len(bed) == 2):
        raise ValueError(f"bed must be [x, y], got {bed!r}")
    out["bed"] = (_number(bed[0], "bed x"), _number(bed[1], "bed y"))
    for key in ("nozzle_temperature", "bed_temperature"):
        if key in data:
            out[key] = _number(data[key], key)
    texts = ("description", "units", "cut_gcode", "feed_axis", "feed_mode", "start_gcode", "end_gcode", "firmware")
    for key in (*texts, "macros"):
        if key in data and not isinstance(data[key], str):
            raise ValueError(f"{key} must be text, got {data[key]!r}")
    if "requires" in data:
        if not (isinstance(data["requires"], list) and all(isinstance(r, str) for r in data["requires"])):
            raise ValueError(f"requires must be a list of text, got {data['requires']!r}")
        out["requires"] = tuple(data["requires"])
    return out


def _number(value: object, key: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ValueError(f"{key} must be a finite number, got {value!r}")
    return float(value)


def _check(p: PrinterProfile, path: Path) -> None:
    problems = []
    if p.units not in ("mm", "in"):
        problems.append(f"units must be mm or in, got {p.units!r}")
    if min(p.bed) <= 0:
        problems.append(f"bed sizes must be > 0, got {list(p.bed)}")
    for key in ("print_speed", "travel_speed", "feed_ratio"):
        if getattr(p, key) <= 0:
            problems.append(f"{key} must be > 0, got {getattr(p, key)}")
    for key in ("print_height", "cutter_offset", "min_fiber_length"):
        if getattr(p, key) < 0:
            problems.append(f"{key} must be >= 0, got {getattr(p, key)}")
    if p.travel_height < p.print_height:
        problems.append(f"travel_height {p.travel_height} is below print_height {p.print_height}")
    if p.min_fiber_length < p.cutter_offset:
        problems.append(f"min_fiber_length {p.min_fiber_length} is shorter than cutter_offset {p.cutter_offset}")
    if len(p.feed_axis) != 1 or not p.feed_axis.isalpha() or p.feed_axis.upper() in "XYZFGMNPST":
        problems.append(f"feed_axis must be one axis letter other than X, Y, Z, got {p.feed_axis!r}")
    if p.feed_mode not in FEED_MODES:
        problems.append(f"feed_mode must be one of {', '.join(FEED_MODES)}, got {p.feed_mode!r}")
    if not p.cut_gcode.strip():
        problems.append("cut_gcode is empty")
    for key, (low, high) in LIMITS_MM.items():
        values = p.bed if key == "bed" else (getattr(p, key),)
        for value in values:
            if not low <= value * p.mm_per_unit <= high:
                per = "/min" if key.endswith("speed") else ""
                problems.append(f"{key} {value:g} {p.units}{per} is outside {low:g}..{high:g} mm{per}")
    if not 0 < p.feed_ratio <= 100:
        problems.append(f"feed_ratio must be in (0, 100], got {p.feed_ratio:g}")
    for key, high in (("nozzle_temperature", 500.0), ("bed_temperature", 200.0)):
        if not 0 <= getattr(p, key) <= high:
            problems.append(f"{key} must be in 0..{high:g} degrees C, got {getattr(p, key):g}")
    if p.firmware not in FIRMWARES:
        problems.append(f"firmware must be one of {', '.join(FIRMWARES)}, got {p.firmware!r}")
    cold_ok = "M302" in p.start_gcode.upper()
    if p.feed_axis.upper() == "E" and p.nozzle_temperature < MIN_EXTRUDE_TEMPERATURE and not cold_ok:
        problems.append(
            f"the fiber is fed on E but nozzle_temperature is {p.nozzle_temperature:g} C: Marlin and Klipper "
            f"refuse E moves below {MIN_EXTRUDE_TEMPERATURE:g} C; set nozzle_temperature or allow cold "
            "extrusion with M302 in start_gcode"
        )
    if problems:
        raise ValueError(f"printer profile {path}: {problems[0]}")


def with_print_speed(profile: PrinterProfile, speed: float) -> PrinterProfile:
    """``profile`` laying fiber at ``speed`` (its units per minute; ``--feed-rate``), range-checked."""
    from dataclasses import replace

    changed = replace(profile, print_speed=_number(speed, "feed rate"))
    try:
        _check(changed, Path(profile.name))
    except ValueError as e:
        raise ValueError(f"--feed-rate: {str(e).split(': ', 1)[-1]}") from None
    return changed
