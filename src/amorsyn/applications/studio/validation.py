"""Checks at the studio's HTTP boundary: every bad request becomes a :class:`RequestError` with its
HTTP status and a one-line message, before any numeric work starts.

The limits bound the work of one request: the goals or designs in one call, the points of a drawn
or uploaded target, the refinement steps, the verification budget, and the bytes of a request body.
"""

from __future__ import annotations

import json
import math
import re
from typing import Any

import numpy as np

from ...errors import AmorsynError

MAX_BODY_BYTES = 1_000_000
"""Largest request body accepted (413 above it)."""

MAX_DEPTH = 16
"""Deepest nesting of arrays and objects in a request body (the deepest request, an array of
designs of points, nests 4 deep): Python's parser recurses and a deeper body exhausts its stack."""

MAX_NUMBER_CHARS = 40
"""Longest number literal: 17 significant digits and an exponent fit many times over, while a
5,000-digit integer would cost the parser quadratic time and a 400-digit one overflow a float."""

MAX_BATCH = 64
"""Goals or designs per synthesize/simulate call: it bounds the soft robot's FEM solves per request."""

MAX_POINTS = 5_000
"""Points of a drawn or uploaded fiber target."""

MAX_REFINE_STEPS = 50
"""BFGS steps of a refine request through the surrogate."""

MAX_VERIFY_SIMULATIONS = 20
"""True simulations one verify request may spend on its goal (the ladder's budget at most): it bounds
the soft robot's FEM solves per request."""

MAX_VERIFY_SECONDS = 2.0
"""Seconds one verify request may spend on its goal at most."""

MIN_VERIFY_SECONDS = 0.05
"""The shortest seconds budget a verify request may ask for (enough for the encoder's own check)."""

SOFT_ROBOT_AREA = ((-11.0, -5.0), (11.0, 12.0))
"""(x, y) box, robot units, that targets and obstacle centres of the soft robot must lie in: the
robot (height 10, base at the origin) reaches no further."""


class RequestError(AmorsynError, ValueError):
    """A request the studio refuses: ``status`` (4xx) and a one-line message."""

    def __init__(self, message: str, status: int = 422):
        super().__init__(message)
        self.status = status


_STRING = re.compile(rb'"(?:[^"\\]|\\.)*"')
_NUMBER = re.compile(rb"[-+0-9.eE]{%d,}" % (MAX_NUMBER_CHARS + 1))


def check_shape(body: bytes) -> None:
    """Refuse a body nested deeper than :data:`MAX_DEPTH` or with a number literal longer than
    :data:`MAX_NUMBER_CHARS`, by a scan of its bytes before the parser sees it (400)."""
    bare = _STRING.sub(b'""', body)  # brackets and digits inside strings do not count
    if _NUMBER.search(bare):
        raise RequestError(f"the request body has a number longer than {MAX_NUMBER_CHARS} characters", 400)
    codes = np.frombuffer(bare, dtype=np.uint8)
    if len(codes):
        step = np.isin(codes, (ord("["), ord("{"))).astype(np.int32) - np.isin(codes, (ord("]"), ord("}")))
        if int(np.cumsum(step).max()) > MAX_DEPTH:
            raise RequestError(f"the request body nests deeper than {MAX_DEPTH} levels", 400)


def parse_json(body: bytes) -> dict[str, Any]:
    """The request body as a JSON object (400 when it is not one), after :func:`check_shape`."""
    check_shape(body)
    try:
        data = json.loads(body.decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise RequestError(f"the request body is not JSON: {str(e).splitlines()[0]}", 400) from None
    except (ValueError, RecursionError):  # a bound the scan did not catch: still the client's body
        raise RequestError("the request body is not JSON the studio reads", 400) from None
    if not isinstance(data, dict):
        raise RequestError(f"the request body must be a JSON object, got {type(data).__name__}", 400)
    return data


def field(data: dict[str, Any], name: str, kind: type | tuple[type, ...], default: Any = ...) -> Any:
    """``data[name]`` of type ``kind``; missing: ``default``, or 422 when there is none."""
    if name not in data or data[name] is None:
        if default is ...:
            raise RequestError(f"missing field {name!r}")
        return default
    value = data[name]
    if isinstance(value, bool) and bool not in (kind if isinstance(kind, tuple) else (kind,)):
        raise RequestError(f"field {name!r} must be {_kind_name(kind)}, got a boolean")
    if not isinstance(value, kind):
        raise RequestError(f"field {name!r} must be {_kind_name(kind)}, got {type(value).__name__}")
    return value


def _kind_name(kind: type | tuple[type, ...]) -> str:
    kinds = kind if isinstance(kind, tuple) else (kind,)
    names = {
        int: "an integer",
        float: "a number",
        str: "a string",
        list: "a list",
        dict: "an object",
        bool: "true/false",
    }
    return " or ".join(names.get(k, k.__name__) for k in kinds)


def choice(data: dict[str, Any], name: str, options: list[str] | tuple[str, ...], default: str | None = None) -> str:
    """``data[name]``, one of ``options`` (the names are the only way a client picks a model or material)."""
    value = field(data, name, str, default if default is not None else ...)
    if value not in options:
        raise RequestError(f"unknown {name} {value!r}; choose from {', '.join(options)}")
    return value


def number(data: dict[str, Any], name: str, low: float, high: float, default: float | None = None) -> float:
    """A finite number in ``[low, high]``."""
    value = float(field(data, name, (int, float), default if default is not None else ...))
    if not math.isfinite(value):
        raise RequestError(f"field {name!r} must be finite, got {value}")
    if not low <= value <= high:
        raise RequestError(f"field {name!r} must lie in [{low:g}, {high:g}], got {value:g}")
    return value


def count(data: dict[str, Any], name: str, high: int, default: int = 0, *, low: int = 0) -> int:
    """A whole number in ``[low, high]``."""
    value = field(data, name, int, default)
    if not low <= value <= high:
        raise RequestError(f"field {name!r} must be an integer in [{low}, {high}], got {value}")
    return value


def array(data: dict[str, Any], name: str, shape: tuple[int, ...], max_rows: int) -> np.ndarray:
    """``data[name]`` as float64 ``(n, *shape)`` with 1 <= n <= ``max_rows``, every value finite.

    JSON has no NaN, but Python's parser reads ``NaN`` and ``Infinity``; both are refused here.
    """
    value = field(data, name, list)
    if not value:
        raise RequestError(f"field {name!r} is empty")
    if len(value) > max_rows:
        raise RequestError(f"field {name!r} has {len(value)} rows; at most {max_rows} per request", 413)
    try:
        cells = np.asarray(value, dtype=object)
        if any(isinstance(c, bool) for c in cells.flat):
            raise RequestError(f"field {name!r} must hold numbers, not true/false")
        out = cells.astype(np.float64)
    except RequestError:
        raise
    except (ValueError, TypeError):
        raise RequestError(f"field {name!r} must be a rectangular array of numbers") from None
    if out.shape[1:] != shape:
        want = ", ".join(str(s) for s in ("n", *shape))
        raise RequestError(f"field {name!r} must have shape ({want}), got {tuple(out.shape)}")
    if not np.isfinite(out).all():
        bad = int(np.argmax(~np.isfinite(out.reshape(len(out), -1)).all(axis=1)))
        raise RequestError(f"field {name!r} has NaN or infinite values (first in row {bad})")
    return out


def point(data: dict[str, Any], name: str, box: tuple[tuple[float, float], tuple[float, float]]) -> np.ndarray:
    """An ``[x, y]`` pair inside ``box`` = ((x_low, y_low), (x_high, y_high))."""
    xy = array({name: [field(data, name, list)]}, name, (2,), 1)[0]
    (x0, y0), (x1, y1) = box
    if not (x0 <= xy[0] <= x1 and y0 <= xy[1] <= y1):
        raise RequestError(
            f"field {name!r} = ({xy[0]:g}, {xy[1]:g}) lies outside the area [{x0:g}, {x1:g}] x [{y0:g}, {y1:g}]"
        )
    return xy


def soft_robot_goals(goals: np.ndarray) -> np.ndarray:
    """Soft-robot goals ``(n, 4)`` whose target and obstacle lie in :data:`SOFT_ROBOT_AREA`."""
    (x0, y0), (x1, y1) = SOFT_ROBOT_AREA
    xs, ys = goals[:, [0, 2]], goals[:, [1, 3]]
    outside = ((xs < x0) | (xs > x1) | (ys < y0) | (ys > y1)).any(axis=1)
    if outside.any():
        row = int(np.argmax(outside))
        raise RequestError(
            f"goal row {row}: target and obstacle must lie in [{x0:g}, {x1:g}] x [{y0:g}, {y1:g}], "
            f"got {goals[row].tolist()}"
        )
    return goals
