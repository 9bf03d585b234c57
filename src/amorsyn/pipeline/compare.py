"""A reproduce report beside another: every method and metric they share, as the difference in units
of their combined uncertainty (``amorsyn reproduce ... --compare-to REPORT_DIR``).

The rule, for a metric with means ``a`` (this run) and ``b`` (the reference) and standard errors
``se_a``, ``se_b`` over seeds (0 where a row has one seed)::

    u = max(sqrt(se_a**2 + se_b**2), RELATIVE_FLOOR * max(|a|, |b|), ABSOLUTE_FLOOR)
    z = (a - b) / u                       (0 where a == b)

and the row agrees when ``|z| <= threshold``. The floor keeps single-seed rows (and metrics whose
seeds all agree, such as a success count of 1000 of 1000) from demanding bitwise equality: they
agree within 1 % per unit of z, so within 3 % at the default threshold. Timings are not compared
(they measure the machine, not the method).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..formatting import fmt
from ..store.environment import summary

DEFAULT_THRESHOLD = 3.0
"""|z| above which a row disagrees (``--compare-threshold``)."""
RELATIVE_FLOOR = 0.01
"""The least uncertainty of a row, relative to the larger of the two means."""
ABSOLUTE_FLOOR = 1e-12
"""The least uncertainty of any row (two zeros agree)."""


@dataclass(frozen=True)
class Comparison:
    """One metric of one method (at one regularizer weight) in both reports."""

    reg_weight: str
    method: str
    metric: str
    value: float
    se: float
    reference: float
    reference_se: float
    z: float

    def agrees(self, threshold: float = DEFAULT_THRESHOLD) -> bool:
        return abs(self.z) <= threshold


def load_results(where: Path | str) -> dict[str, Any]:
    """The ``results.json`` of a report directory (or that file itself)."""
    path = Path(where)
    path = path / "results.json" if path.is_dir() else path
    if not path.is_file():
        raise ValueError(f"{where} has no results.json to compare with (run or aggregate it first)")
    try:
        results = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise ValueError(f"cannot read {path}: {e}") from None
    if not isinstance(results, dict) or "methods" not in results:
        raise ValueError(f"{path} is not a reproduce report's results.json (no 'methods')")
    problem = structure_problem(results)
    if problem:
        raise ValueError(f"{path} is not a reproduce report's results.json: {problem}")
    return results


def structure_problem(results: dict[str, Any]) -> str:
    """What makes a parsed results.json unusable for a comparison ('' where nothing does): every
    table must map methods to rows whose ``metrics`` (and ``metrics_se``) map names to numbers."""
    by_weight = results.get("tables", {}).get("by_reg_weight") if isinstance(results.get("tables"), dict) else None
    candidates = by_weight if by_weight else {"default": results["methods"]}
    if not isinstance(candidates, dict):
        return "'tables.by_reg_weight' is not a mapping of weights to tables"
    for weight, methods in candidates.items():
        if not isinstance(methods, dict):
            return f"the table at weight {weight} is not a mapping of methods to rows"
        for method, row in methods.items():
            if not isinstance(row, dict) or not isinstance(row.get("metrics"), dict):
                return f"method {method!r} has no 'metrics' mapping"
            for key in ("metrics", "metrics_se"):
                values = row.get(key, {})
                if not isinstance(values, dict):
                    return f"method {method!r}: '{key}' is not a mapping"
                for name, value in values.items():
                    if value is not None and (isinstance(value, bool) or not isinstance(value, int | float)):
                        return f"method {method!r}: {key} {name!r} is {value!r}, not a number"
    return ""


def tables(results: dict[str, Any]) -> dict[str, dict[str, Any]]:
    """weight -> method -> row of a report (older reports: the default weight's table only)."""
    by_weight = results.get("tables", {}).get("by_reg_weight")
    if by_weight:
        return by_weight
    return {f"{results.get('reg_weight', 0):g}": results["methods"]}


def _number(value: Any) -> float:
    return 0.0 if value is None else float(value)  # a missing or null (one-seed) error is zero


def z_score(a: float, se_a: float, b: float, se_b: float) -> float:
    """(a - b) in units of the combined uncertainty, floored as the module says."""
    if a == b:
        return 0.0
    u = max(math.hypot(se_a, se_b), RELATIVE_FLOOR * max(abs(a), abs(b)), ABSOLUTE_FLOOR)
    return (a - b) / u


def compare(results: dict[str, Any], reference: dict[str, Any]) -> list[Comparison]:
    """Every metric of every method and weight both reports have, in this report's order."""
    rows: list[Comparison] = []
    theirs = tables(reference)
    for weight, methods in tables(results).items():
        for method, row in methods.items():
            other = theirs.get(weight, {}).get(method)
            if other is None:
                continue
            for metric, value in row["metrics"].items():
                if metric not in other["metrics"] or value is None or other["metrics"][metric] is None:
                    continue
                a, b = float(value), float(other["metrics"][metric])
                se_a = _number(row.get("metrics_se", {}).get(metric))
                se_b = _number(other.get("metrics_se", {}).get(metric))
                rows.append(Comparison(weight, method, metric, a, se_a, b, se_b, z_score(a, se_a, b, se_b)))
    if not rows:
        raise ValueError("the two reports have no method and metric in common: nothing to compare")
    return rows


def unmatched(results: dict[str, Any], reference: dict[str, Any]) -> tuple[list[str], list[str]]:
    """(methods only in this report, methods only in the reference), as ``weight/method``."""
    mine = {f"{w}/{m}" for w, ms in tables(results).items() for m in ms}
    theirs = {f"{w}/{m}" for w, ms in tables(reference).items() for m in ms}
    return sorted(mine - theirs), sorted(theirs - mine)


def comparison_lines(
    results: dict[str, Any], reference: dict[str, Any], rows: list[Comparison], threshold: float
) -> list[str]:
    """The printed comparison: a table of every row with its z and verdict, then a summary line."""

    several = len(tables(results)) > 1
    lines = [
        f"this run:  {summary(results.get('environment'))}",
        f"reference: {summary(reference.get('environment'))}",
        "",
        f"| {'weight | ' if several else ''}method | metric | this run | reference | z | |",
        f"|{'---|' if several else ''}---|---|---|---|---|---|",
    ]
    for r in rows:
        verdict = "agrees" if r.agrees(threshold) else "DISAGREES"
        lines.append(
            f"| {f'{r.reg_weight} | ' if several else ''}`{r.method}` | {r.metric} | {fmt(r.value, r.se or None)} | "
            f"{fmt(r.reference, r.reference_se or None)} | {r.z:+.2f} | {verdict} |"
        )
    only_mine, only_theirs = unmatched(results, reference)
    if only_mine:
        lines.append(f"only in this run: {', '.join(only_mine)}")
    if only_theirs:
        lines.append(f"only in the reference: {', '.join(only_theirs)}")
    bad = [r for r in rows if not r.agrees(threshold)]
    lines.append(
        f"{len(rows) - len(bad)} of {len(rows)} figures agree within |z| <= {threshold:g}"
        + (f"; {len(bad)} disagree: " + ", ".join(sorted({f"{r.method} {r.metric}" for r in bad})) if bad else "")
    )
    return lines


def needs_run(repro: Any) -> bool:
    """Whether ``reproduce --compare-to`` runs (resumes) the directory before comparing: not when it
    holds a ``results.json`` and either every part is done or it is a report without its parts
    (such as a committed one), which is then compared as it is."""
    if not repro.runs.results_json.is_file():
        return True
    if not (repro.runs.root / "parts").is_dir():
        return False
    # surrogate rows say "trained", not "done": they are models, not parts
    return any(row["state"] != "done" for row in repro.status() if row["method"] != "surrogate")


def print_comparison(results: dict[str, Any], reference: dict[str, Any], threshold: float) -> int:
    """Print the comparison; 0 when every row agrees, 1 when one does not (the exit code)."""
    rows = compare(results, reference)
    print("\n".join(comparison_lines(results, reference, rows, threshold)))
    return 0 if all(r.agrees(threshold) for r in rows) else 1
