"""Extruder path planning for continuous-fiber printing (paper Sec. 5, Eqs. 6-8, appendix A).

A stiff fiber is dragged out of the nozzle and bonds to the bed behind it, so the laid fiber is a
smoothed, corner-cutting version of the extruder path. Given a target fiber shape g, find an
extruder path theta whose printed fiber u follows g.

**Fixed-size arrays.** Every array has ``n_points`` rows (default 146) so that samples batch:

* design theta ``(n_points, 2)``: an extruder path (a polyline, printed in order from row 0, where
  the fiber is anchored);
* realization u ``(n_points, 2)``: the true simulator's output in the fixed-size pairing contract
  of :func:`~amorsyn.problems.extruder_path.leash.simulate_paths`: u_i is the fiber's touchdown
  (bonding) point at the moment the nozzle is at theta_i; u_{n-1} is the end of the laid fiber;
* goal g ``(n_points, 2)``: the target fiber, a polyline resampled uniformly by arc length (the data's
  goal is the realized fiber u resampled so). 146 points put the goal points 0.03 = s0 apart on a
  4.35-long fiber, as the authors' targets (the laid fiber resampled at 0.03, about 146 points).

**Design sampler.** A random loop from the authors' GP + elliptical-slice-sampling generator
(:func:`~amorsyn.problems.extruder_path.sampling.sample_paths`, ``iterations`` updates) is laid
once by the leash with the material's parameters; the design points are the nozzle positions at
which the fiber reaches arc lengths 0, L/(n-1), ..., L (L the laid length, 4.35 when the budget
runs out), read off the commanded path at the interpolated nozzle arc length. This is the
authors' data convention ("rope-initial" point i = where the nozzle was when fiber element i was
laid; their decoder and direct-learning were trained on those points, never on the commanded
1,000-point loop), made fixed-size. The obvious alternative, the printed prefix resampled
uniformly in nozzle arc length (option ``spacing="nozzle"``), is worse: on these wiggly loops the
leash skips the return legs of hairpins (4.35 of fiber takes 8-9.5 units of nozzle travel for carbon fiber),
so uniform nozzle spacing would pair g_i with an extruder point far along the path from where
g_i bonds and make direct-learning's supervised pairs (g_i, theta_i) meaningless. The design is
then re-simulated as it is: u = U(theta) exactly, so every stored sample is a true (design,
realization) pair. The first design segment is about l + s0 long (the slack span), the rest are
roughly the fiber spacing; the leash defines this reparametrization whichever simulator is selected.

**Pairing in the cost.** The cost compares index by index, ||g - u||^2 = sum_i |g_i - u_i|^2
(Eq. 6; a sum over points, as the authors' losses): "when the nozzle is at theta_i the fiber
should be bonding at g_i". That is the authors' encoder loss (their decoder pairs extruder and
fiber points per fiber element, and their encoder compares its output point i with target point i
after the sliding windows), it is exactly achievable by a design parametrized like the data's
(design point i = where the nozzle is when target point i bonds), and it gives the encoder a
dense, well-conditioned gradient. The paper notes that g_i and u_i "might not be synchronized" on
the true printer; that is why evaluation uses the Chamfer distance, which ignores the pairing.

**Cost.** L_g(theta, u) = sum_i |g_i - u_i|^2 + lambda R(theta) with the smoothing regularizer
of Eq. (7) at the authors' scale (s0^4 times Eq. (7), :func:`geometry.smoothness`), so the paper's
grid lambda in {0.1, 0.3, 0.6, 1.0, 1.5} applies; the default lambda = 1.5 is the paper's best
encoder (Table 1: 0.0156). Option ``objective="do"`` switches to the appendix's direct-optimization
objective L_do = d_do(g, u) + lambda_do R_do(theta), the exact arc-length distance and the
even-spacing regularizer (authors' normalization), with ``reg_weight`` playing lambda_do
(:meth:`ExtruderPath.direct_optimization_problem`; the paper tuned lambda_do = 6e-4, Table 6).

**Metric.** Chamfer distance of Eq. (8), plain distances, mean of both directional means, between
the target points g and the fiber laid by the true simulator: the polyline through u sampled every
0.01 (the leash's element length, like the authors' simulator points); the headline ``chamfer`` is
its mean over goals. Two point sets this dense cannot reach 0 even for identical curves (about
s/4 per direction for spacing s); the report lists the floor that the data's own designs reach.

**Simulators.** ``simulator="leash"`` (default, :mod:`.leash`) or ``"bullet"`` (the optional
pybullet engine, imported only when selected). Designs are translated to start at the origin for
the engine and the fiber translated back, as the authors did. The paper's simulator, a closed
C++ Bullet program calibrated on a Markforged Mark Two, cannot be obtained: our figures come from
our own simulator and are not comparable to the paper's in absolute terms.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np
import torch
from torch import Tensor, nn

from ...config import Preset, load_presets
from ...errors import ProblemError
from ...problem.base import AbstractProblem

if TYPE_CHECKING:
    from ...config import ExtraPart
    from ...problem.protocols import FinishedRun
    from ...problem.sections import ReportSection
from . import bullet, geometry
from .leash import LeashParams, lay_fibers, simulate_paths
from .materials import load_material
from .nets import HIDDEN, window_mlp
from .polylines import (
    CHAMFER_SPACING,
    dense_outline,
    fiber_points,
    polyline_lengths,
    shape_goals,
    uniform_resample,
)
from .sampling import DEFAULT_ITERATIONS
from .sampling import DEFAULT_N_POINTS as GP_POINTS
from .shapes import random_polygons, random_rectilinear

DEFAULT_N_POINTS = 146
"""Points per design, realization and goal: s0 = 0.03 apart on a 4.35-long target."""

REG_WEIGHTS = (0.1, 0.3, 0.6, 1.0, 1.5)
"""The paper's grid of smoothing weights lambda (at the authors' s0^4 scale)."""

DO_WEIGHTS = (1e-4, 3e-4, 6e-4, 1e-3)
"""The paper's grid of direct-optimization weights lambda_do (Table 6)."""

DEFAULT_DO_WEIGHT = 6e-4
"""lambda_do the paper selected on the first 40 test paths."""


OBJECTIVES = ("train", "do", "chamfer")
SPACINGS = ("fiber", "nozzle")

_DEPLOYMENT_SAMPLERS = {"polygons": random_polygons, "rectilinear": random_rectilinear}
"""``ExtruderPath.deployment_goals``'s families, the first its default."""


class ExtruderPath(AbstractProblem):
    """Continuous-fiber extruder path planning: extruder path -> laid fiber; match a target fiber.

    Options:
        n_points: points per design, realization and goal (default 146).
        material: ``"carbon-fiber"``, ``"kevlar"`` or a preset TOML file (``amorsyn calibrate``).
        simulator: ``"leash"`` (default) or ``"bullet"`` (optional pybullet engine).
        iterations: elliptical slice sampling updates per random loop (paper: 1,000).
        gp_points: vertices of each random loop (paper: 1,000).
        objective: ``"train"`` (Eq. 6 with R of Eq. 7), ``"do"`` (d_do + lambda_do R_do, the
            appendix's direct-optimization objective; ``reg_weight`` is then lambda_do) or
            ``"chamfer"`` (Eq. 8 between the n fiber and target points, + lambda R of Eq. 7: what
            refine-after-amortize minimizes; the metric measures to densely resampled fibers).
        spacing: where the sampled designs put their points along a random loop: ``"fiber"``
            (default: where the nozzle is as each 1/(n-1) of the fiber bonds) or ``"nozzle"``
            (uniformly in nozzle arc length over the printed prefix; for comparison).
    """

    name = "extruder-path"
    design_shape = (DEFAULT_N_POINTS, 2)
    realization_shape = (DEFAULT_N_POINTS, 2)
    goal_shape = (DEFAULT_N_POINTS, 2)
    default_reg_weight = 1.5
    primary_metric = ("chamfer", "min")
    success_tolerance = 0.01  # Chamfer distance (Eq. 8) of the laid fiber to the target
    verification_rungs = ("refine", "corrections")  # BFGS on 292 variables through the surrogate is slow
    simulators: ClassVar[tuple[str, ...]] = ("leash", "bullet")

    presets: ClassVar[dict[str, Preset]] = load_presets(Path(__file__).parent / "presets.toml")

    paper_results: ClassVar[dict[str, Any]] = {
        "source": "Sun et al. 2021, Tables 1, 2 and 6 (carbon fiber, 500 test paths, mean over 3 runs; "
        "direct-optimization with the appendix's L_do at lambda_do = 6e-4)",
        "methods": {  # at the default weight lambda = 1.5
            "encoder": {"chamfer": 0.0156, "seconds_per_design": 7.96e-4},
            "direct-learning": {"chamfer": 0.1457, "seconds_per_design": 7.96e-4},
            "direct-optimization": {"chamfer": 0.0155, "seconds_per_design": 1.17e4},
        },
        "by_reg_weight": {
            "0.1": {
                "direct-learning": {"chamfer": 0.0314},
                "encoder": {"chamfer": 0.0180},
                "direct-optimization": {"chamfer": 0.0155},
            },
            "0.3": {
                "direct-learning": {"chamfer": 0.0319},
                "encoder": {"chamfer": 0.0157},
                "direct-optimization": {"chamfer": 0.0155},
            },
            "0.6": {
                "direct-learning": {"chamfer": 0.0502},
                "encoder": {"chamfer": 0.0164},
                "direct-optimization": {"chamfer": 0.0155},
            },
            "1": {
                "direct-learning": {"chamfer": 0.1007},
                "encoder": {"chamfer": 0.0158},
                "direct-optimization": {"chamfer": 0.0155},
            },
            "1.5": {
                "direct-learning": {"chamfer": 0.1457},
                "encoder": {"chamfer": 0.0156},
                "direct-optimization": {"chamfer": 0.0155},
            },
        },
        "best": {"encoder": [1.5, 0.0156], "direct-learning": [0.1, 0.0314], "direct-optimization": [6e-4, 0.0155]},
        "direct_optimization_tuning": {"0.0001": 0.0171, "0.0003": 0.0161, "0.0006": 0.0153, "0.001": 0.0167},
        "notes": [
            "Our true simulator is the taut-fiber leash of `leash.py`, a kinematic model of our own whose "
            "material presets are assumptions, not calibrations; the paper's is a closed C++ Bullet program "
            "calibrated on a Markforged Mark Two, which cannot be obtained. Absolute Chamfer distances are "
            "therefore not comparable with the paper's; the ordering of the methods and their ratios are.",
            "`direct-optimization` is, as in the paper, per-goal BFGS through the surrogate on the appendix's "
            "objective L_do (arc-length distance + lambda_do R_do, lambda_do = 6e-4), started at the target; "
            "its pointwise error and L_g are therefore not what it minimizes, and it has no amortization gap "
            "(that needs the per-goal optimum of L_g). The Table 6 tuning of lambda_do is in the "
            "extruder-path section below.",
            "The `...+bfgsN` rows (refine after amortize) take N BFGS steps through the surrogate on the "
            "Chamfer distance itself (+ the training smoothness), not on the paired training cost, so their "
            "Chamfer falls while their pointwise error and L_g may rise.",
            "Inference times are measured on this machine (2-core CPU, one thread); the paper's on two Xeon "
            "E5-2699 v3.",
        ],
    }

    def __init__(
        self,
        reg_weight: float | None = None,
        *,
        n_points: int = DEFAULT_N_POINTS,
        material: str = "carbon-fiber",
        simulator: str = "leash",
        iterations: int = DEFAULT_ITERATIONS,
        gp_points: int = GP_POINTS,
        objective: str = "train",
        spacing: str = "fiber",
    ):

        if isinstance(n_points, bool) or not isinstance(n_points, int) or n_points < 4:
            raise ProblemError(f"extruder-path needs an integer n_points >= 4, got {n_points!r}")
        if simulator not in self.simulators:
            raise ProblemError(f"extruder-path has simulators {', '.join(self.simulators)}, not {simulator!r}")
        if objective not in OBJECTIVES:
            raise ProblemError(f"extruder-path objective must be one of {', '.join(OBJECTIVES)}, not {objective!r}")
        if spacing not in SPACINGS:
            raise ProblemError(f"extruder-path spacing must be one of {', '.join(SPACINGS)}, not {spacing!r}")
        if int(iterations) < 0 or int(gp_points) < 3:
            raise ProblemError("extruder-path needs iterations >= 0 and gp_points >= 3")
        try:
            params = load_material(str(material))
        except ValueError as e:
            raise ProblemError(str(e)) from None
        super().__init__(
            reg_weight,
            n_points=int(n_points),
            material=str(material),
            simulator=simulator,
            iterations=int(iterations),
            gp_points=int(gp_points),
            objective=objective,
            spacing=spacing,
        )
        self.n_points = int(n_points)
        self.material = str(material)
        self.params: LeashParams = params
        self.simulator = simulator
        self.iterations = int(iterations)
        self.gp_points = int(gp_points)
        self.objective = objective
        self.spacing = spacing
        shape = (self.n_points, 2)
        self.design_shape = self.realization_shape = self.goal_shape = shape

    def direct_optimization_problem(self, weight: float = DEFAULT_DO_WEIGHT) -> ExtruderPath:
        """The same problem with the appendix's direct-optimization objective L_do at lambda_do = ``weight``."""
        return type(self)(**{**self.config(), "objective": "do", "reg_weight": float(weight)})

    def optimization_problem(self) -> ExtruderPath:
        """Per-goal direct-optimization minimizes the appendix's L_do (d_do + lambda_do R_do), as in the paper."""
        return self if self.objective == "do" else self.direct_optimization_problem()

    def refinement_problem(self) -> ExtruderPath:
        """Refine-after-amortize minimizes the Chamfer distance itself (+ the training smoothness).

        The training cost pairs fiber point i with target point i, so lowering it can move a fiber
        that already covers the target along itself and raise the (unpaired) Chamfer metric
        (``docs/notes/extruder-path.md`` compares the two objectives).
        """
        if self.objective == "chamfer":
            return self
        weight = self.reg_weight if self.objective == "train" else None
        return type(self)(**{**self.config(), "objective": "chamfer", "reg_weight": weight})

    def baselines(self) -> dict[str, Any]:
        """``no-planning``: print the target itself (the designs are the goals)."""
        return {"no-planning": lambda g: np.asarray(g, dtype=np.float64).copy()}

    def training_problem(self, reg_weight: float | None = None) -> ExtruderPath:
        """The same problem with the training objective (Eq. 6) at ``reg_weight`` (default: the default)."""
        return type(self)(**{**self.config(), "objective": "train", "reg_weight": reg_weight})

    # ---- data side ------------------------------------------------------------------------------
    def sample(self, n: int, rng: np.random.Generator) -> np.ndarray:
        from .sampling import sample_paths

        loops = sample_paths(n, rng, n_points=self.gp_points, iterations=self.iterations)
        return self.designs_from_paths(loops)

    def designs_from_paths(self, paths: np.ndarray) -> np.ndarray:
        """Fixed-size designs from commanded extruder paths ``(b, k, 2)`` (see the module docstring).

        Design point i is where the nozzle is when the leash has laid i/(n-1) of the fiber (option
        ``spacing="nozzle"``: the printed prefix resampled uniformly in nozzle arc length); a path on
        which no fiber can be laid is resampled uniformly by arc length instead.
        """
        paths = np.asarray(paths, dtype=np.float64)
        laid = lay_fibers(paths - paths[:, :1], self.params)
        arc = np.empty((len(paths), self.n_points))
        for p, fiber in enumerate(laid):
            count = len(fiber.fiber) - 1
            if count < 1:
                arc[p] = np.linspace(0.0, 1.0, self.n_points) * polyline_lengths(paths[p : p + 1])[0]
                continue
            if self.spacing == "nozzle":
                arc[p] = np.linspace(0.0, fiber.extruder_arclength[-1], self.n_points)
                continue
            fiber_arc = np.arange(count + 1) * self.params.element_length
            wanted = np.linspace(0.0, fiber_arc[-1], self.n_points)
            arc[p] = np.interp(wanted, fiber_arc, fiber.extruder_arclength)
        with torch.no_grad():
            return geometry.resample_by_arc_length(torch.as_tensor(paths), torch.as_tensor(arc)).numpy()

    def simulate(self, theta: np.ndarray) -> np.ndarray:
        return self.lay(np.asarray(theta, dtype=np.float64))

    def lay(self, paths: np.ndarray, strict: bool = False) -> np.ndarray:
        """The true simulator on extruder paths of any length ``(b, k, 2)`` -> paired fiber points.

        Paths are moved to start at the origin for the engine and the fiber moved back. ``strict``:
        Bullet raises its failure's cause instead of returning a NaN row."""
        paths = np.asarray(paths, dtype=np.float64)
        start = paths[:, :1].copy()
        start[~np.isfinite(start)] = 0.0
        if self.simulator == "bullet":
            u = _bullet_engine(self.material)(paths - start, strict)
        else:
            u = simulate_paths(paths - start, self.params)
        return np.asarray(u, dtype=np.float64) + start

    def goal(self, theta: np.ndarray, u: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        return uniform_resample(u, self.n_points)

    deployment_families = tuple(_DEPLOYMENT_SAMPLERS)

    def deployment_goals(self, n: int, rng: np.random.Generator, family: str = "polygons") -> np.ndarray:
        """Closed outlines of straight sides and corners, as printed parts have, half of them with
        filleted corners. ``polygons``: random polygons about a centre, convex corners and spikes
        (``shapes.random_polygons``); ``rectilinear``: unions of cells of a random grid, with narrow
        slots and waists and U-turns where they end (``shapes.random_rectilinear``). The data's
        goals are fibers laid along random smooth nozzle loops: curved throughout, and more than
        half of them ending away from their start. Made like the shape test's goals (``shape_goals``)."""
        if family not in _DEPLOYMENT_SAMPLERS:
            raise ProblemError(f"unknown deployment family {family!r}; choose from {', '.join(_DEPLOYMENT_SAMPLERS)}")
        outlines = _DEPLOYMENT_SAMPLERS[family](n, rng, rounded=0.5)
        return np.concatenate([uniform_resample(dense_outline(p)[None], self.n_points) for p in outlines])

    # ---- cost side ------------------------------------------------------------------------------
    def goal_cost(self, theta: Tensor, u: Tensor, g: Tensor) -> Tensor:
        if self.objective == "do":
            return geometry.arc_length_distance(g, u)
        if self.objective == "chamfer":
            return geometry.batched_chamfer_distance(u, g)
        return (g - u).pow(2).sum((1, 2))

    def regularizer(self, theta: Tensor) -> Tensor:
        if self.objective == "do":
            return geometry.direct_optimization_regularizer(theta, "code")
        return geometry.smoothness(theta)

    def initial_design(self, g: Tensor) -> Tensor:
        return g.clone()  # no planning: print the target itself

    # ---- evaluation -----------------------------------------------------------------------------
    def chamfers(self, u: np.ndarray, g: np.ndarray) -> dict[str, np.ndarray]:
        """Per-goal Chamfer distance (Eq. 8) and its two halves between targets and laid fibers, ``(n,)`` each."""
        fibers = fiber_points(u)
        targets = np.asarray(g, dtype=np.float64)
        to_target = np.array([geometry.directional_chamfer(f, t) for f, t in zip(fibers, targets, strict=True)])
        to_fiber = np.array([geometry.directional_chamfer(t, f) for f, t in zip(fibers, targets, strict=True)])
        return {"chamfer": 0.5 * (to_target + to_fiber), "fiber_to_target": to_target, "target_to_fiber": to_fiber}

    def succeeded(self, theta: np.ndarray, u: np.ndarray, g: np.ndarray, *, tolerance: float | None = None):
        """The laid fiber's Chamfer distance to the target at most ``tolerance`` (default 0.01), ``(n,)``."""
        ok, chamfer = self.simulated_rows(u), np.full(len(u), np.inf)
        chamfer[ok] = self.chamfers(np.asarray(u)[ok], np.asarray(g)[ok])["chamfer"] if ok.any() else 0.0
        return chamfer <= (self.success_tolerance if tolerance is None else float(tolerance))

    def metrics(self, theta: np.ndarray, u: np.ndarray, g: np.ndarray) -> dict[str, float]:
        # A failed simulation (NaN row) laid no fiber to measure: every figure is over the simulated
        # rows, and the core reports the failures beside them.
        ok = self.simulated_rows(u)
        if not ok.any():
            return dict.fromkeys(
                (
                    "chamfer",
                    "pointwise_error",
                    "chamfer_median",
                    "fiber_to_target",
                    "target_to_fiber",
                    "fiber_length_ratio",
                ),
                float("nan"),
            )
        u, g = np.asarray(u)[ok], np.asarray(g)[ok]
        c = self.chamfers(u, g)
        pointwise = np.linalg.norm(np.asarray(u) - np.asarray(g), axis=-1).mean(1)
        ratio = polyline_lengths(u) / np.maximum(polyline_lengths(g), 1e-12)
        return {
            "chamfer": float(c["chamfer"].mean()),
            "pointwise_error": float(pointwise.mean()),
            "chamfer_median": float(np.median(c["chamfer"])),
            "fiber_to_target": float(c["fiber_to_target"].mean()),
            "target_to_fiber": float(c["target_to_fiber"].mean()),
            "fiber_length_ratio": float(ratio.mean()),
        }

    # ---- models ---------------------------------------------------------------------------------
    def make_surrogate(self, data: Any | None = None, **architecture: Any) -> nn.Module:
        """Windows of the extruder path -> fiber offset from each extruder point (the paper's decoder).

        ``architecture``: ``hidden`` sizes (default the paper's), ``anchor`` (default True: u_0 = theta_0).
        """
        hidden = tuple(architecture.get("hidden", HIDDEN))
        return window_mlp(
            None if data is None else data.theta,
            None if data is None else data.u,
            hidden,
            anchor=bool(architecture.get("anchor", True)),
        )

    def make_encoder(self, data: Any | None = None, **architecture: Any) -> nn.Module:
        """Windows of the target fiber -> extruder offset from each target point (encoder, direct-learning).

        ``architecture`` as for the surrogate; ``anchor`` makes the design start where the target starts.
        """
        hidden = tuple(architecture.get("hidden", HIDDEN))
        return window_mlp(
            None if data is None else data.g,
            None if data is None else data.theta,
            hidden,
            anchor=bool(architecture.get("anchor", True)),
        )

    # ---- plotting -------------------------------------------------------------------------------
    def draw(self, ax: Any, theta: np.ndarray, u: np.ndarray, g: np.ndarray, **style: Any) -> None:
        """The target (dashed), the extruder path (red) and the laid fiber coloured by the distance of each
        of its points to the nearest target point (the per-point Chamfer term of Fig. 3)."""
        from scipy.spatial import KDTree

        g = np.asarray(g, dtype=np.float64)
        ax.plot(*g.T, color="k", lw=1.0, ls="--", alpha=0.6, label="target")
        ax.plot(*np.asarray(theta).T, color="C3", lw=0.7, alpha=0.8, label="extruder path")
        fiber = fiber_points(np.asarray(u)[None])[0]
        distance, _ = KDTree(g).query(fiber)
        points = ax.scatter(*fiber.T, c=distance, s=2, cmap="viridis", vmin=0.0, vmax=style.get("vmax", 0.05), zorder=3)
        title = style.get("title")
        if title is not None:
            chamfer = geometry.chamfer_distance(fiber, g)
            ax.set_title(f"{title}\nChamfer {chamfer:.4f}", fontsize=8)
        ax.set_aspect("equal")
        ax.set_xticks([])
        ax.set_yticks([])
        if style.get("colorbar"):
            ax.figure.colorbar(points, ax=ax, shrink=0.7, label="distance to target")

    # ---- the report's section (:mod:`.report`; extra parts: amorsyn.problem.ExtraParts) -------
    goal_sets = ("shapes",)

    def goal_set(self, name: str, test: Any) -> np.ndarray:
        """``"shapes"``: the shape test's square, star and H (:func:`shape_goals`)."""
        if name != "shapes":
            raise ProblemError(f"extruder-path has no goal set {name!r} (has: test, shapes)")
        return shape_goals(self.n_points)

    def extra_parts(self, preset_name: str) -> list[ExtraPart]:
        from .report import extra_parts

        return extra_parts(self, preset_name)

    def report_section(self, runs: FinishedRun, preset_name: str, results: dict[str, Any]) -> str | ReportSection:
        from .report import ExtruderSection

        return ExtruderSection(self, runs, preset_name, results).section()


# ---- helpers ------------------------------------------------------------------------------------
def _bullet_engine(material: str):
    """The optional pybullet engine with the material's Bullet preset, as ``paths -> u`` (imported lazily)."""

    try:
        bullet.import_pybullet()
    except ImportError as e:
        raise ProblemError(f"simulator 'bullet' needs pybullet (pip install 'amorsyn[bullet]'): {e}") from None
    try:
        params = bullet.bullet_material(material)
    except ValueError as e:
        raise ProblemError(f"simulator 'bullet' has no preset for material {material!r}: {e}") from None
    return lambda paths, strict=False: bullet.simulate_paths_bullet(paths, params, strict)


__all__ = [
    "CHAMFER_SPACING",
    "DEFAULT_DO_WEIGHT",
    "DEFAULT_N_POINTS",
    "DO_WEIGHTS",
    "REG_WEIGHTS",
    "ExtruderPath",
    "fiber_points",
    "shape_goals",
    "uniform_resample",
]
