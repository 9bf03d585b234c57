"""Tables and figures of a reproduce run; the only module that imports matplotlib (Agg backend).

Drawing code elsewhere (an application's ``plots`` module) takes pyplot from :func:`pyplot`; a
problem's section asks for its figures as data (:class:`amorsyn.problem.PanelFigure`), drawn here
by :func:`panel_figure`. Numbers are formatted by :mod:`amorsyn.formatting`.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ..data.files import atomic_write_text
from ..formatting import fmt
from ..judge.exploitation import describe
from ..problem.base import AbstractProblem
from ..problem.conditions import goal_conditions, simulate_under
from ..problem.protocols import ReportSections, evaluation_goals
from ..store.environment import summary
from .methods import report_order

if TYPE_CHECKING:
    from . import Reproduction


def pyplot():
    """``matplotlib.pyplot`` on the non-interactive Agg backend (imported on first use: it is slow)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def methods_table(methods: dict[str, dict[str, Any]], paper: dict[str, dict[str, float]] | None = None) -> str:
    """Markdown table: one row per method, each metric as ours (mean ± s.e.) and the paper's."""
    paper = paper or {}
    names = []
    for m in methods.values():
        for k in m["metrics"]:
            if k not in names and k != "simulation_failures":
                names.append(k)
    header = ["method"]
    for k in names:
        header.append(k)
        if any(k in paper.get(m, {}) for m in methods):
            header.append(f"{k} (paper)")
    header += ["s / design (batch 1)", "designs / s"]
    if any("seconds_per_design" in paper.get(m, {}) for m in methods):
        header.append("s / design (paper)")
    header.append("seeds")
    rows = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for method, m in methods.items():
        cells = [f"`{method}`"]
        for k in names:
            cells.append(fmt(m["metrics"].get(k), m.get("metrics_se", {}).get(k)))
            if f"{k} (paper)" in header:
                cells.append(fmt(paper.get(method, {}).get(k)))
        cells += [fmt(m["seconds_per_design"]), fmt(m["designs_per_second"])]
        if "s / design (paper)" in header:
            cells.append(fmt(paper.get(method, {}).get("seconds_per_design")))
        cells.append(str(len(m.get("seeds", [0]))))
        rows.append("| " + " | ".join(cells) + " |")
    return "\n".join(rows)


EXPLOITATION_NOTE = (
    " The exploitation ratio, beside every row made through a surrogate, is that surrogate's error at"
    " the row's designs over its error on the held-out split (`amorsyn.judge.exploitation`); over 2, the"
    " row exploits it."
)


def gap_table(methods: dict[str, dict[str, Any]], metric_names: list[str]) -> str:
    """True-simulator figures beside what the surrogate predicts for the same designs."""
    rows = []
    header = (
        ["method"]
        + [f"{k} (true / surrogate)" for k in metric_names]
        + ["cost L_g (true / surrogate)", "amortization gap"]
    )
    # runs made before the diagnostic have none: their tables stay as they were
    exploited = any("exploitation" in m for m in methods.values())
    if exploited:
        header.append("exploitation ratio")
    rows.append("| " + " | ".join(header) + " |")
    rows.append("|" + "---|" * len(header))
    for method, m in methods.items():
        sm = m.get("surrogate_metrics")
        if sm is None:
            continue
        cells = [f"`{method}`"]
        for k in metric_names:
            cells.append(f"{fmt(m['metrics'].get(k))} / {fmt(sm.get(k))}")
        cells.append(f"{fmt(m.get('true_cost'))} / {fmt(m.get('surrogate_cost'))}")
        cells.append(fmt(m.get("amortization_gap")))
        if exploited:
            cells.append(describe(m.get("exploitation", {}).get("ratio")))
        rows.append("| " + " | ".join(cells) + " |")
    return "\n".join(rows) if len(rows) > 2 else ""


def tails_table(methods: dict[str, dict[str, Any]]) -> str:
    """The goals a mean hides: quantiles of the per-goal primary error over the test goals and the
    share of goals failing the problem's success test, per method (mean ± s.e. over seeds). Under a
    K-candidate row (its surrogate-ranked first candidate), the best of its K by the true simulator
    (r_K, K true simulations per goal). Methods whose parts recorded no tails are named, not filled."""
    with_tails = {m: row for m, row in methods.items() if row.get("tails")}
    missing = [m for m in methods if m not in with_tails]
    lines = []
    if with_tails:
        keys = [k for k in next(iter(with_tails.values()))["tails"] if k != "goals_without_primary"]
        header = ["method", *(k.replace("_", " ") for k in keys), "goals without the metric"]
        lines += ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]

        def row(name: str, values: dict[str, Any], se: dict[str, Any]) -> str:
            cells = [name, *(fmt(values.get(k), se.get(k)) for k in keys), fmt(values.get("goals_without_primary"))]
            return "| " + " | ".join(cells) + " |"

        for method, m in with_tails.items():
            lines.append(row(f"`{method}`", m["tails"], m.get("tails_se", {})))
            best = m.get("best_of_k")
            if best:
                label = f"`{method}`: best of {best['k']} by the true simulator"
                lines.append(row(label, best["best_of_k"]["mean"], best["best_of_k"]["se"]))
    if missing:
        lines += [
            "",
            "No tails for "
            + ", ".join(f"`{m}`" for m in missing)
            + ": their parts were made before evaluations recorded them (remaking those parts adds them).",
        ]
    return "\n".join(lines).strip()


def environment_lines(results: dict[str, Any]) -> list[str]:
    """Where the parts were made: one line per distinct environment (:mod:`amorsyn.store.environment`)."""

    made = results.get("part_environments") or []
    if not made:
        return []
    lines = [
        f"Made in (seeds {', '.join(map(str, e['seeds']))}, {e['parts']} parts): {summary(e['environment'])}."
        for e in made
    ]
    return [*lines, ""]


def write_report(repro: Reproduction, problem: AbstractProblem, results: dict[str, Any]) -> Path:
    """Write ``results.md`` and the figures of a reproduce directory."""
    out = repro.out
    paper = problem.paper_results or {}
    lines = [
        f"# {results['problem']} — preset `{results['preset']}`",
        "",
        f"Command: `amorsyn reproduce {results['problem']} --preset {results['preset']} --out {out}`",
        "",
        "Every figure below comes from re-simulating each method's designs with the **true simulator** "
        f"on {results['n_test_goals']} held-out test goals (direct-optimization: the first "
        f"{repro.preset.n_optimize or results['n_test_goals']}"
        + (
            f", direct-optimization-batched: the first {repro.preset.n_optimize_batched}"
            if repro.preset.batched_optimize and repro.preset.n_optimize_batched
            else ""
        )
        + (f"), mean ± {repro.preset.error_bars()}." if len(repro.preset.seeds) > 1 else "), one seed: no error bars."),
        "",
    ]
    if repro.preset.encoder_options:
        options = ", ".join(
            f"{k} = {v:g}" if isinstance(v, float) else f"{k} = {v}" for k, v in repro.preset.encoder_options.items()
        )
        lines += [
            f"Encoders (and their refinement and candidates) are trained with {options} in their "
            "training cost only; every method is judged by the true simulator, and direct-optimization "
            "and the BFGS refinement steps minimize the problem's own cost.",
            "",
        ]
    try:
        full = repro.splits()
        n_failed = full[0].n_failed
        data_seeds = results.get("data_seeds") or [repro.preset.data_seed]
        drawn = (
            f"per network seed {', '.join(map(str, repro.preset.seeds))}: data seeds {', '.join(map(str, data_seeds))}"
            if repro.preset.redraw_data
            else f"seed {repro.preset.data_seed}"
        )
        lines.append(
            f"Data: {repro.preset.n_samples} samples generated ({drawn}), "
            f"split {tuple(len(s) for s in full)}, simulation failures: {n_failed}"
            + (" (first data seed)." if repro.preset.redraw_data else ".")
        )
        lines.append("")
    except Exception:
        pass
    lines += environment_lines(results)
    lines += [
        f"## Methods at regularizer weight {fmt(results['reg_weight'])}",
        "",
        methods_table(results["methods"], paper.get("methods")),
        "",
    ]
    if paper.get("source"):
        lines += [f"Paper figures: {paper['source']}.", ""]
    names = [
        k
        for k in next(iter(results["methods"].values()), {}).get("metrics", {})
        if k not in ("simulation_failures", "n_goals")
    ][:2]
    gaps = gap_table(results["methods"], names)
    if gaps:
        lines += [
            "### Surrogate versus true simulator",
            "",
            "What the surrogate a method was judged by predicts for the same designs, beside the "
            "true-simulator figures; the amortization gap is the method's surrogate cost minus "
            "direct-optimization's per-goal optimum on the same surrogate and goals (methods on the "
            "refined surrogate are not comparable and left blank)."
            + (EXPLOITATION_NOTE if any("exploitation" in m for m in results["methods"].values()) else ""),
            "",
            gaps,
            "",
        ]
    if results["methods"]:
        primary = (results.get("primary_metric") or ["the primary metric"])[0]
        lines += [
            "### Tails",
            "",
            f"A mean hides the worst goals: quantiles over the test goals of each goal's `{primary}` "
            "(goals without it, such as a failed simulation, left out and counted), and the share of "
            "goals whose design fails the problem's success test. A K-candidate row is the surrogate's "
            "first choice; the row under it is the best of the K by the true simulator (r_K), which "
            "costs K true simulations per goal.",
            "",
            tails_table(results["methods"]),
            "",
        ]
    by_reg = results["tables"]["by_reg_weight"]
    if len(by_reg) > 1:
        lines += ["## Sweep over the regularizer weight", ""]
        for reg, methods in by_reg.items():
            if not methods:  # a weight with no finished part yet
                continue
            lines += [f"### weight {reg}", "", methods_table(methods, paper.get("by_reg_weight", {}).get(reg)), ""]
    for note in paper.get("notes", []):
        lines.append(f"- {note}")
    extra = section_text(repro, problem, results)
    if extra:
        lines += ["", extra]
    figures = write_figures(repro, problem)
    if figures:
        lines += ["", "## Figures", ""] + [f"![{f.stem}](figures/{f.name})" for f in figures]
    path = repro.runs.results_md
    atomic_write_text(path, "\n".join(lines) + "\n")
    return path


def section_text(repro: Reproduction, problem: AbstractProblem, results: dict[str, Any]) -> str:
    """The problem's own section of ``results.md``, its figures drawn and its tables written."""
    if not isinstance(problem, ReportSections):
        return ""
    section = problem.report_section(repro.runs, repro.preset_name, results)
    if isinstance(section, str):
        return section
    for figure in section.figures:
        panel_figure(problem, figure.goals, figure.designs, figure.realizations, repro.runs.figures / figure.file)
    for name, text in section.files.items():
        atomic_write_text(repro.runs.root / name, text)
    return section.markdown


def panel_figure(
    problem: AbstractProblem, goals: np.ndarray, designs: dict[str, np.ndarray], u: dict[str, np.ndarray], path: Path
) -> Path:
    """Goals (rows) by design sets (columns, titled by their names), each sample drawn by
    ``problem.draw`` from its stored true realization ``u[name]``; the last column has a colour bar."""
    plt = pyplot()
    methods = list(designs)
    fig, axes = plt.subplots(len(goals), len(methods), figsize=(2.8 * len(methods), 2.8 * len(goals)), squeeze=False)
    for j, method in enumerate(methods):
        for i in range(len(goals)):
            problem.draw(
                axes[i, j],
                designs[method][i],
                u[method][i],
                goals[i],
                title=method if i == 0 else "",
                colorbar=j == len(methods) - 1,
            )
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _part_array(repro: Reproduction, method: str, kind: str = "theta") -> np.ndarray | None:
    """An array saved beside a part (designs ``theta``, ``true_cost``) of the first seed, default weight."""
    return repro.runs.part_array(repro.preset.seeds[0], repro.default_reg, method, kind)


def _designs(repro: Reproduction, method: str) -> np.ndarray | None:
    return _part_array(repro, method, "theta")


def write_figures(repro: Reproduction, problem: AbstractProblem) -> list[Path]:
    """Figures of the first seed at the default weight: goal -> design curves or drawn samples, and
    the distribution of each method's per-goal error."""
    distribution = error_distribution_figure(repro, problem)
    try:
        _, _, test = repro.splits()
    except Exception:
        return distribution
    designs = {
        m: d
        for m in ("encoder", "direct-learning", "direct-optimization", "true-optimization")
        if (d := _designs(repro, m)) is not None
    }
    if not designs:
        return distribution
    fig_dir = repro.runs.figures
    fig_dir.mkdir(parents=True, exist_ok=True)
    if problem.design_shape == (1,) and problem.goal_shape == (1,):
        inverse = plot_scalar_inverse(problem, repro.splits()[0], test, designs, fig_dir / "goal_to_design.png")
        return [inverse, *distribution]
    first = {m: d for m, d in designs.items() if len(d) >= 4}
    figures = [plot_samples(problem, test, first, fig_dir / "samples.png", rows=range(4))] if first else []
    cost = _part_array(repro, "encoder", "true_cost")
    if cost is not None:  # failure cases: the encoder's worst goals, beside the other methods
        worst = [int(i) for i in np.argsort(np.nan_to_num(cost, nan=np.inf))[::-1][:4]]
        covering = {m: d for m, d in designs.items() if len(d) > max(worst)}
        if covering:  # designs for those goals may not be kept (a fresh clone keeps per-goal costs only)
            figures.append(plot_samples(problem, test, covering, fig_dir / "encoder_worst_cases.png", rows=worst))
    return figures + distribution


def error_distribution_figure(repro: Reproduction, problem: AbstractProblem) -> list[Path]:
    """The sorted per-goal errors of every part of the first seed at the default weight that kept
    them (``METHOD.primary.npy``), in report order; no figure when none did (older parts)."""

    folder = repro.runs.part(repro.preset.seeds[0], repro.default_reg, "any").parent
    table = repro.method_table()
    names = sorted(
        (p.name.removesuffix(".primary.npy") for p in folder.glob("*.primary.npy")),
        key=lambda m: report_order(m, table),
    )
    errors = {m: a for m in names if (a := _part_array(repro, m, "primary")) is not None}
    return [plot_error_distribution(problem, errors, repro.runs.figures / "error_distribution.png")] if errors else []


def plot_error_distribution(problem: AbstractProblem, errors: dict[str, np.ndarray], path: Path) -> Path:
    """Each method's per-goal primary error, sorted: the share of goals (x) at or below an error (y),
    so the tail a mean hides is the right end of each curve. Only called with at least one method;
    goals without the metric are left out."""
    plt = pyplot()
    name, direction = problem.primary_metric
    fig, ax = plt.subplots(figsize=(6, 4.2))
    positive = True
    for method, values in errors.items():
        finite = np.sort(values[np.isfinite(values)])
        if direction == "max":
            finite = finite[::-1]  # the worst (lowest) end on the right as well
        positive &= bool((finite > 0).all())
        ax.plot(np.arange(1, len(finite) + 1) / max(len(values), 1), finite, lw=1.5, label=method)
    if positive:
        ax.set_yscale("log")
    ax.set_xlabel("share of test goals")
    ax.set_ylabel(f"{name} of the goal (sorted)")
    ax.set_title(f"{problem.name}: per-goal error, first seed")
    ax.legend(fontsize=7)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_scalar_inverse(problem: AbstractProblem, train, test, designs: dict[str, np.ndarray], path: Path) -> Path:
    """The paper's Fig. 1a: data (goal vs design) and each method's goal -> design curve."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6, 4.2))
    k = min(len(train), 2000)
    ax.scatter(train.g[:k, 0], train.theta[:k, 0], s=3, c="0.7", label="data (true simulator)")
    styles = {"encoder": "C0", "direct-learning": "C3", "direct-optimization": "C2", "true-optimization": "C4"}
    for method, theta in designs.items():
        g = test.g[: len(theta), 0]
        o = np.argsort(g)
        ls = "-" if method != "direct-optimization" else "none"
        ax.plot(
            g[o],
            theta[o, 0],
            ls=ls,
            marker="." if ls == "none" else None,
            ms=3,
            color=styles.get(method),
            label=method,
            lw=2,
        )
    ax.set_xlabel("goal")
    ax.set_ylabel("design")
    ax.set_title(f"{problem.name}: goal -> design")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)
    return path


def plot_samples(
    problem: AbstractProblem, test, designs: dict[str, np.ndarray], path: Path, rows: Sequence[int] = range(4)
) -> Path:
    """A grid of test goals (rows) by method (columns), each drawn from its true realization."""
    plt = pyplot()
    methods, rows = list(designs), list(rows)
    goals = evaluation_goals(problem, test)
    fig, axes = plt.subplots(len(rows), len(methods), figsize=(3.2 * len(methods), 3.2 * len(rows)), squeeze=False)
    for j, method in enumerate(methods):
        theta = designs[method][rows]
        u = simulate_under(problem, theta, goal_conditions(problem, goals[rows]))
        for i, row in enumerate(rows):
            ax = axes[i, j]
            problem.draw(ax, theta[i], u[i], goals[row])
            ax.set_title(f"{method}, goal {row}" if i == 0 else f"goal {row}", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
