"""The extruder path's section of ``results.md``: the paper's extra tables, read from finished parts.

The no-planning baseline and the floor of the metric on the test goals, Table 6 (lambda_do tuning),
direct-optimization with L_do, each method at its best weight, the shape test (square, star, H)
on every seed, Fig. 3-like figures and the simulator cross-check. Every design it shows is an
extra part (:func:`extra_parts`) that ``amorsyn reproduce`` made and judged with the true
simulator; this module only reads them (their stored realizations and goals) and computes Chamfer
distances with the problem's geometry: no simulation, no optimization.
"""

from __future__ import annotations

import json
from typing import TYPE_CHECKING, Any

import numpy as np

from ...config import STORED_DESIGNS, ExtraPart
from ...formatting import fmt, mean_and_se
from ...problem.sections import PanelFigure, ReportSection
from .problem import DEFAULT_DO_WEIGHT, DO_WEIGHTS
from .shapes import SHAPES

if TYPE_CHECKING:
    from ...problem.protocols import FinishedRun
    from .problem import ExtruderPath

# BFGS to gtol 1e-7 on 292 variables runs on to precision loss long after the Chamfer distance has
# gone flat (a few hundred iterations); a cap of 1,000 iterations bounds its cost.
_PAPER_SETTINGS = {"n_tune": 40, "n_do": 50, "do_maxiter": 1000, "figure_goals": 4}
REPORT_SETTINGS: dict[str, dict[str, Any]] = {
    "quick": {"n_tune": 1, "n_do": 1, "do_maxiter": 15, "figure_goals": 2},
    "fast": {**_PAPER_SETTINGS, "n_tune": 20},
    "paper": _PAPER_SETTINGS,
}
"""Per preset: test goals for the lambda_do tuning (paper: 40) and for direct-optimization with
L_do, BFGS iteration cap, test goals drawn in the figures (other presets: the paper's)."""
REPORT_DO_GTOL = 1e-7
"""BFGS gradient tolerance of the report's L_do runs."""

L_DO = "direct-optimization (L_do)"
"""The report's name of direct-optimization on the appendix's objective L_do."""


def report_settings(preset_name: str) -> dict[str, Any]:
    return dict(REPORT_SETTINGS.get(preset_name, _PAPER_SETTINGS))


def tuning_name(weight: float) -> str:
    return f"tune-L_do-{weight:g}"


def extra_parts(problem: ExtruderPath, preset_name: str) -> list[ExtraPart]:
    """The parts the section reads: baselines and L_do runs on the test goals, the networks' designs
    of the figure's test goals, and every method on the shapes (names ``shapes-<method>``)."""
    settings, preset = report_settings(preset_name), type(problem).presets[preset_name]
    k = settings["figure_goals"]
    do = {"objective": "do"}
    options = {"gtol": REPORT_DO_GTOL, "maxiter": settings["do_maxiter"]}
    tuning = tuple(tuning_name(w) for w in DO_WEIGHTS)
    parts = [
        ExtraPart("test-no-planning", "no-planning", seeds="first"),
        ExtraPart("test-stored-designs", STORED_DESIGNS, seeds="first"),
        *[
            ExtraPart(
                name,
                "direct-optimization",
                n_goals=settings["n_tune"],
                seeds="first",
                objective={**do, "reg_weight": w},
                optimize=options,
            )
            for name, w in zip(tuning, DO_WEIGHTS, strict=True)
        ],
        ExtraPart(
            "test-L_do", "direct-optimization", n_goals=settings["n_do"], objective=do, optimize=options, best_of=tuning
        ),
        ExtraPart("test-direct-learning", "direct-learning", n_goals=k, seeds="first"),
        ExtraPart("test-encoder", "encoder", n_goals=k, seeds="first"),
    ]
    if settings["n_do"] < k:  # the figure's direct-optimization column: the table's own designs
        parts.append(ExtraPart("test-direct-optimization", "direct-optimization", n_goals=k, seeds="first"))
    shapes = [ExtraPart("shapes-no-planning", "no-planning", goals="shapes", seeds="first")]
    shapes += [ExtraPart(f"shapes-{m}", m, goals="shapes") for m in ("direct-learning", "encoder")]
    refined = preset.refinement is not None
    if refined:
        shapes.append(ExtraPart("shapes-encoder-refined", "encoder-refined", goals="shapes"))
    variants = preset.refine_variants()
    # the table refines the refined encoder where there is one; the shapes also refine the plain one
    plain = {"start": "encoder", "refined_surrogate": False} if refined else {}
    base = "encoder-refined" if refined else "encoder"
    shapes += [
        ExtraPart(f"shapes-encoder{suffix}", base + suffix, goals="shapes", variant=plain) for suffix, _, _ in variants
    ]
    if refined:
        shapes += [
            ExtraPart(f"shapes-encoder-refined{suffix}", base + suffix, goals="shapes") for suffix, _, _ in variants
        ]
    shapes.append(
        ExtraPart("shapes-L_do", "direct-optimization", goals="shapes", objective=do, optimize=options, best_of=tuning)
    )
    return parts + shapes


def shape_label(name: str) -> str:
    """The shape table's row of a ``shapes-...`` part."""
    method = name.removeprefix("shapes-")
    return L_DO if method == "L_do" else method


class ExtruderSection:
    """The section for one reproduce directory, from its finished extra parts and aggregated results."""

    def __init__(self, problem: ExtruderPath, runs: FinishedRun, preset_name: str, results: dict[str, Any]):
        self.problem = problem.training_problem(problem.reg_weight)
        self.runs, self.results = runs, results
        self.reg = problem.reg_weight  # the default weight, where extra parts live
        self.preset = type(problem).presets[preset_name]
        self.seeds = list(self.preset.seeds)
        self.settings = report_settings(preset_name)
        self.parts = {p.name: p for p in extra_parts(problem, preset_name)}

    def part(self, name: str, seed: int | None = None) -> dict[str, Any] | None:
        """A finished extra part: its record, designs, true realizations and goals (None if not done)."""
        if seed is None or self.parts[name].seeds == "first":
            seed = self.seeds[0]
        record = self.runs.read_extra(seed, self.reg, name)
        if record is None:
            return None
        return {"record": record, **{k: self.runs.extra_array(seed, self.reg, name, k) for k in ("theta", "u", "g")}}

    def chamfer(self, part: dict[str, Any]) -> np.ndarray:
        return self.problem.chamfers(part["u"], part["g"])["chamfer"]

    def section(self) -> ReportSection | str:
        base = self.part("test-no-planning")
        if base is None:  # nothing of the section has been made here
            return ""
        goals = base["g"]
        paper = self.problem.paper_results
        lines = [
            "## Extruder path: baselines, Table 6, direct-optimization with L_do, shape test",
            "",
            (
                "All figures: Chamfer distance (Eq. 8) between the target and the fiber laid by the true "
                f"simulator ({self.problem.simulator}, {self.problem.material}); see the notes above on how our "
                "simulator differs from the paper's."
            ),
            "",
        ]
        no_plan = self.chamfer(base)
        rows = [f"| `no-planning` (print the target itself) | {fmt(no_plan.mean(), no_plan.std())} | {len(goals)} |"]
        if (stored := self.part("test-stored-designs")) is not None:
            own = self.chamfer(stored)
            rows.append(
                f"| the design that made the target (floor of the point-set metric) | "
                f"{fmt(own.mean(), own.std())} | {len(own)} |"
            )
        lines += [
            "### Baselines on the test goals",
            "",
            "| design | chamfer (mean ± s.d. over goals) | goals |",
            "|---|---|---|",
            *rows,
            "",
        ]

        # Table 6
        tuning = {w: float(self.chamfer(p).mean()) for w in DO_WEIGHTS if (p := self.part(tuning_name(w))) is not None}
        chosen = min(tuning, key=lambda w: tuning[w]) if tuning else DEFAULT_DO_WEIGHT
        first_do = self.part("test-L_do")
        if first_do is not None:  # the weight its L_do runs were made with
            chosen = float(first_do["record"]["objective"]["reg_weight"])
        if tuning:
            n_tune = min(self.settings["n_tune"], len(goals))
            header = " | ".join(f"{w:g}" for w in DO_WEIGHTS)
            lines += [
                f"### Table 6: tuning lambda_do on the first {n_tune} test goals (seed {self.seeds[0]})",
                "",
                f"| lambda_do | {header} |",
                "|---|" + "---|" * len(DO_WEIGHTS),
                "| ours | " + " | ".join(fmt(tuning.get(w)) for w in DO_WEIGHTS) + " |",
                "| paper | "
                + " | ".join(fmt(paper["direct_optimization_tuning"][f"{w:g}"]) for w in DO_WEIGHTS)
                + " |",
                "",
                f"Selected lambda_do = {chosen:g} (paper: 6e-4).",
                "",
            ]

        # L_do on more test goals, every seed
        n_do = min(self.settings["n_do"], len(goals))
        runs = [p for s in self.seeds if (p := self.part("test-L_do", s)) is not None]
        do_row = None
        if runs:
            mean, se = mean_and_se([self.chamfer(r).mean() for r in runs])
            do_row = (float(mean), float(se), float(np.mean([r["record"]["seconds_per_design"] for r in runs])))
            lines += [
                f"### Direct-optimization with L_do (lambda_do = {chosen:g}) on the first {n_do} test goals",
                "",
                "| method | chamfer | chamfer (paper) | s / design | s / design (paper) | seeds |",
                "|---|---|---|---|---|---|",
                (f"| `{L_DO}` | {fmt(do_row[0], do_row[1])} | 0.0155 | {fmt(do_row[2])} | 1.17e+04 | {len(runs)} |"),
                "",
            ]

        lines += self.best_table(do_row)
        shape_lines, shape_figure, shapes_json = self.shape_test(chosen)
        lines += shape_lines
        figures = self.figures(base, first_do, shape_figure)
        lines += [
            "### Figures (Fig. 3 style: fiber points coloured by their distance to the target)",
            "",
            *[f"![{f.file.removesuffix('.png')}](figures/{f.file})" for f in figures],
            "",
        ]
        lines += self.crosscheck_lines()
        files = {} if shapes_json is None else {"extruder/shapes.json": shapes_json}
        return ReportSection("\n".join(lines), figures, files)

    def best_table(self, do_row: tuple[float, float, float] | None) -> list[str]:
        """Each method at its best weight, beside the paper's best (Table 1's bold entries)."""
        table = self.results.get("tables", {}).get("by_reg_weight", {})
        rows = []
        for method in ("encoder", "direct-learning", "direct-optimization"):
            scored = [
                (float(reg), m[method]["metrics"]["chamfer"], m[method].get("metrics_se", {}).get("chamfer"))
                for reg, m in table.items()
                if method in m and "chamfer" in m[method]["metrics"]
            ]
            if not scored:
                continue
            reg, value, se = min(scored, key=lambda r: r[1])
            # designs made once for the whole grid (an objective without the weight) have no best weight
            shared = any(
                "designs_from_reg_weight" in (self.runs.read_part(s, r, method) or {})
                for s in self.seeds
                for r, _, _ in scored
            )
            ours = "any (one run for the grid)" if shared else f"{reg:g}"
            weight, paper_value = self.problem.paper_results["best"][method]
            paper_weight = f"{weight:g}" + (" (L_do)" if method == "direct-optimization" else "")
            rows.append(f"| `{method}` | {ours} | {fmt(value, se)} | {paper_weight} | {fmt(paper_value)} |")
        if do_row is not None:
            rows.append(f"| `{L_DO}` | – | {fmt(do_row[0], do_row[1])} | 6e-4 (L_do) | 0.0155 |")
        if not rows:
            return []
        return [
            "### Each method at its best weight",
            "",
            "| method | best weight (ours) | chamfer (ours) | best weight (paper) | chamfer (paper) |",
            "|---|---|---|---|---|",
            *rows,
            "",
        ]

    def shape_test(self, weight: float) -> tuple[list[str], PanelFigure | None, str | None]:
        """Square, star and H: no-planning vs the networks vs L_do, laid by the true simulator, on
        every seed: the table's lines, the first seed's figure and every seed's figures as JSON."""
        names = [n for n in self.parts if n.startswith("shapes-")]
        per_seed: dict[int, dict[str, np.ndarray]] = {}
        figure = None
        for seed in self.seeds:
            found = {n: p for n in names if (p := self.part(n, seed)) is not None}
            if "shapes-no-planning" not in found:
                return [], None, None
            per_seed[seed] = {shape_label(n): self.chamfer(p) for n, p in found.items()}
            if seed == self.seeds[0]:
                goals = found["shapes-no-planning"]["g"]
                figure = PanelFigure(
                    "fig3_shapes.png",
                    goals,
                    {shape_label(n): p["theta"] for n, p in found.items()},
                    {shape_label(n): p["u"] for n, p in found.items()},
                )
        first = per_seed[self.seeds[0]]
        methods = [m for m in first if all(m in scores for scores in per_seed.values())]
        shapes = list(SHAPES)
        mean, se = {}, {}
        for m in methods:
            mean[m], se[m] = mean_and_se([per_seed[s][m] for s in self.seeds])
        lines = [
            "### Shape test (appendix): Chamfer distance of the fiber laid by the true simulator",
            "",
            (
                f"Mean ± standard error over seeds {', '.join(map(str, self.seeds))} (one design per shape and "
                f"seed), lambda = {self.reg:g}, lambda_do = {weight:g}; in brackets the ratio of the mean to "
                "no-planning (target: at most 0.5 for the encoder). Single shapes are single samples: a "
                "method's rank can change from seed to seed (`shapes.json` has every seed)."
            ),
            "",
            "| method | " + " | ".join(shapes) + " |",
            "|---|" + "---|" * len(shapes),
        ]
        for method in methods:
            cells = [
                fmt(float(v))
                if method == "no-planning"
                else f"{fmt(float(v), float(e))} ({v / mean['no-planning'][i]:.2f})"
                for i, (v, e) in enumerate(zip(mean[method], se[method], strict=True))
            ]
            lines.append(f"| `{method}` | " + " | ".join(cells) + " |")
        every_seed = json.dumps(
            {
                f"seed-{s}": {m: dict(zip(shapes, v.tolist(), strict=True)) for m, v in scores.items()}
                for s, scores in per_seed.items()
            },
            indent=2,
        )
        return [*lines, ""], figure, every_seed

    def figures(
        self, base: dict[str, Any], first_do: dict[str, Any] | None, shapes: PanelFigure | None
    ) -> list[PanelFigure]:
        """Fig. 3-like panels of the first test goals and of the shapes: target, planned extruder
        path, fiber coloured by per-point Chamfer."""
        k = min(self.settings["figure_goals"], len(base["g"]))
        cases = {"no-planning": base}
        for method in ("direct-learning", "encoder"):
            if (p := self.part(f"test-{method}")) is not None and len(p["theta"]) >= k:
                cases[method] = p
        if first_do is not None and len(first_do["theta"]) >= k:
            cases[L_DO] = first_do
        elif (
            "test-direct-optimization" in self.parts
            and (p := self.part("test-direct-optimization")) is not None
            and len(p["theta"]) >= k
        ):
            cases["direct-optimization"] = p
        test = PanelFigure(
            "fig3_test_paths.png",
            base["g"][:k],
            {m: p["theta"][:k] for m, p in cases.items()},
            {m: p["u"][:k] for m, p in cases.items()},
        )
        return [test] if shapes is None else [test, shapes]

    def crosscheck_lines(self) -> list[str]:
        """The Bullet-vs-leash cross-check written by experiments/extruder_crosscheck.py, if it was run."""
        path = self.runs.root / "extruder" / "crosscheck.json"
        if not path.exists():
            return [
                "### Cross-check of the two simulators",
                "",
                f"Not run for this directory: `python experiments/extruder_crosscheck.py {self.runs.root}`.",
                "",
            ]
        c = json.loads(path.read_text())
        rows = ["| case | Chamfer Bullet vs leash preset | Chamfer Bullet vs best-fit leash |", "|---|---|---|"]
        for name in c["chamfer_vs_preset"]:
            if not name.startswith("random-"):
                rows.append(f"| {name} | {fmt(c['chamfer_vs_preset'][name])} | {fmt(c['chamfer_vs_best_fit'][name])} |")
        if c["n_random_paths"]:
            rows.append(
                f"| {c['n_random_paths']} random paths (mean) | {fmt(c['random_mean_vs_preset'])} | "
                f"{fmt(c['random_mean_vs_best_fit'])} |"
            )
        return [
            "### Cross-check of the two simulators (`experiments/extruder_crosscheck.py`)",
            "",
            (
                f"Material {c['material']}; leash preset l = {c['leash_preset']['free_length']:.3f}, "
                f"lambda_b = {c['leash_preset']['bending_length']:.3f}; the leash that best fits the Bullet "
                f"fibers: l = {c['best_fit_leash']['free_length']:.3f}, lambda_b = "
                f"{c['best_fit_leash']['bending_length']:.4f}. Bullet: {c['seconds_per_path_bullet']:.1f} s per "
                f"path; failed runs: {c['failed']}."
            ),
            "",
            *rows,
            "",
        ]
