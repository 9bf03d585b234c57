"""Closing the gaps a feed-forward encoder leaves: surrogate refinement rounds and refine-after-amortize.

An encoder trained through a surrogate drifts to designs unlike the training data (smoother, say)
where the surrogate was never fitted, and exploits its errors there. A *refinement round*
re-simulates the encoder's own designs for a sample of training goals with the true simulator,
adds them to the surrogate's data, fine-tunes the surrogate, then fine-tunes the encoder through
it. This uses the true simulator during training, which the paper does not.

*Refine after amortize* starts per-goal BFGS from the encoder's design for a few steps. Where
the surrogate is wrong at those designs, BFGS follows its error; *corrections* then check each
step against the true simulator and shift the surrogate by the misfit it shows (defect
correction, as in space mapping and trust-region model management), one true simulation per goal
and correction.

Where the problem declares exact gradients, :func:`tune_through_true_gradients` trains a network
through the true simulator itself, which no surrogate blind spot can mislead.
"""

from __future__ import annotations

import copy
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
from torch import nn

from ..config import RefinementConfig
from ..data import generation
from ..data.dataset import Dataset
from ..errors import ProblemError
from ..fit.optimize import clip_to_design_space, direct_optimize
from ..fit.train import FitResult, TrainConfig, fit_encoder, fit_surrogate
from ..nn.nets import as_float64, frozen, predict
from ..problem.base import AbstractProblem
from ..problem.conditions import condition_args
from ..problem.protocols import (
    DeploymentGoals,
    deployment_families,
    refinement_problem,
    surrogate_space,
    training_goals,
)
from .evaluation import Synthesize, network_method, per_goal_cost, required_true_realization
from .round_store import load_rounds, save_round


@dataclass
class RoundReport:
    """What one refinement round cost and bought (``simulate_seconds``: making the round's designs and
    simulating them)."""

    round: int
    simulations: int
    failed_simulations: int
    simulate_seconds: float
    surrogate_seconds: float
    encoder_seconds: float
    surrogate_mse_at_new_designs_before: float
    surrogate_mse_at_new_designs_after: float

    def to_dict(self) -> dict:
        return asdict(self)


def _mse(problem: AbstractProblem, surrogate: nn.Module, held: Dataset) -> float:
    """The surrogate's mean squared error on ``held``, in the space it is fitted in."""
    space = surrogate_space(problem)
    predicted = torch.as_tensor(predict(surrogate, held.theta, *condition_args(problem, held.g)))
    return float(np.mean((space(predicted) - space(torch.as_tensor(held.u))).numpy() ** 2))


def sample_training_goals(problem: AbstractProblem, train: Dataset, n: int, seed: int) -> np.ndarray:
    """``n`` training goals, with their random parts redrawn as during encoder training."""
    generator = torch.Generator().manual_seed(seed)
    rows = torch.randperm(len(train), generator=generator)[: min(n, len(train))].numpy()
    f = torch.float64
    goals = training_goals(
        problem,
        torch.as_tensor(train.theta[rows], dtype=f),
        torch.as_tensor(train.u[rows], dtype=f),
        torch.as_tensor(train.g[rows], dtype=f),
        generator,
        supervised=False,
    )
    return goals.numpy()


def refine_with_true_simulations(
    problem: AbstractProblem,
    surrogate: nn.Module,
    encoder: nn.Module,
    train: Dataset,
    val: Dataset,
    config: RefinementConfig,
    *,
    seed: int = 0,
    workers: int = 1,
    scheduler: str | None = None,
    progress: bool = True,
    log: Callable[[str], None] = lambda message: None,
    device: str = "cpu",
    checkpoint: Path | None = None,
) -> tuple[nn.Module, nn.Module, list[RoundReport]]:
    """K refinement rounds; returns the fine-tuned (surrogate, encoder) and one report per round.

    ``device``: where the fine-tuning runs. The inputs are not modified. New designs are simulated
    through the same parallel path as dataset generation (local processes or a Dask cluster).
    ``checkpoint``: a directory each finished round is written to (:mod:`amorsyn.judge.round_store`);
    a run given it resumes after the last round there, with the same result as an unbroken run.
    """
    if config.pool and config.pool < config.samples:
        raise ValueError(f"the refinement pool ({config.pool}) must hold at least its samples ({config.samples})")
    if config.replay < 0:
        raise ValueError(
            f"the refinement replay must be 0 (all earlier data) or a number of samples, got {config.replay}"
        )
    if config.deployment and not isinstance(problem, DeploymentGoals):
        raise ProblemError(f"{type(problem).__name__} has no deployment-goal sampler (deployment_goals)")
    if config.deployment and config.deployment_family and config.deployment_family not in deployment_families(problem):
        offered = ", ".join(deployment_families(problem)) or "none"
        raise ProblemError(
            f"{type(problem).__name__} has no deployment family {config.deployment_family!r} (it offers: {offered})"
        )
    settings = {"problem": type(problem).__name__, "seed": seed, **asdict(config)}
    settings.pop("rounds")  # more rounds extend a finished run
    saved = load_rounds(checkpoint, settings, config.rounds) if checkpoint is not None else []
    if saved:
        log(f"refinement: resuming after round {len(saved)} from {checkpoint}")
    data = _RoundData(train, val, config)
    reports: list[RoundReport] = []
    for k in range(config.rounds):
        round_seed = seed * 1000 + k
        if k < len(saved):
            data.add(saved[k].parts)
            reports.append(RoundReport(**saved[k].report))
            if k == len(saved) - 1:  # the networks as the last saved round left them
                surrogate, encoder = _with_state(surrogate, saved[k].surrogate), _with_state(encoder, saved[k].encoder)
            continue
        t0 = time.perf_counter()
        goals = sample_training_goals(problem, train, config.pool or config.samples, seed=round_seed)
        keep_hardest = config.samples if config.pool else 0
        new, held, simulated, failed = _simulate_designs(
            problem, encoder, goals, keep_hardest, config.holdout, workers, scheduler
        )
        parts = {"new": new, "held": held}
        if config.deployment and isinstance(problem, DeploymentGoals):  # refused on entry otherwise
            # a random stream of its own, apart from the torch generator drawing the training goals
            family = {"family": config.deployment_family} if config.deployment_family else {}
            extra = problem.deployment_goals(config.deployment, np.random.default_rng([round_seed, 7]), **family)
            new_d, held_d, n_d, failed_d = _simulate_designs(
                problem, encoder, extra, 0, config.holdout, workers, scheduler
            )
            parts = {"new": Dataset.concatenate([new, new_d]), "held": Dataset.concatenate([held, held_d])}
            # the encoder trains on these goals from now on; their designs are the encoder's own,
            # but an unsupervised encoder only reads the goals
            parts |= {"encoder_new": new_d, "encoder_held": held_d}
            simulated, failed = simulated + n_d, failed + failed_d
        simulate_seconds = time.perf_counter() - t0
        before = _mse(problem, surrogate, parts["held"])
        data.add(parts)
        surrogate_data = data.fit_data(round_seed)
        fit_s = fit_surrogate(
            problem,
            surrogate_data,
            Dataset.concatenate([val, parts["held"]]),
            config.surrogate.replace(seed=round_seed, device=device),
            init=surrogate,
            progress=progress,
        )
        surrogate = fit_s.model
        after = _mse(problem, surrogate, parts["held"])
        fit_e = fit_encoder(
            problem,
            surrogate,
            data.encoder_goals,
            data.encoder_val,
            config.encoder.replace(seed=round_seed, device=device),
            init=encoder,
            progress=progress,
        )
        encoder = fit_e.model
        report = RoundReport(k + 1, simulated, failed, simulate_seconds, fit_s.seconds, fit_e.seconds, before, after)
        reports.append(report)
        if checkpoint is not None:
            save_round(checkpoint, k + 1, settings, report.to_dict(), parts, surrogate, encoder)
        log(
            f"refinement round {k + 1}: {simulated} true simulations in {simulate_seconds:.1f} s; surrogate MSE at "
            f"the encoder's designs {before:.3g} -> {after:.3g}"
        )
    return surrogate, encoder, reports


class _RoundData:
    """What the rounds have simulated so far, and the data each round's fine-tuning reads."""

    def __init__(self, train: Dataset, val: Dataset, config: RefinementConfig):
        self.train, self.config = train, config
        self.surrogate_data = train  # replay 0: everything so far, the new samples repeated
        self.rounds: list[Dataset] = []  # each round's new samples, once
        self.encoder_goals, self.encoder_val = train, val

    def add(self, parts: dict[str, Dataset]) -> None:
        """Take in a round's samples."""
        if "encoder_new" in parts:
            self.encoder_goals = Dataset.concatenate([self.encoder_goals, parts["encoder_new"]])
            self.encoder_val = Dataset.concatenate([self.encoder_val, parts["encoder_held"]])
        if not self.config.replay:
            self.surrogate_data = Dataset.concatenate([self.surrogate_data, *[parts["new"]] * self.config.repeat])
        self.rounds.append(parts["new"])

    def fit_data(self, round_seed: int) -> Dataset:
        """The surrogate's fine-tuning data for the round added last."""
        replay = self.config.replay
        if not replay:
            return self.surrogate_data
        *earlier, new = self.rounds
        drawn = []
        if earlier:
            pool = Dataset.concatenate(earlier)
            rng = np.random.default_rng([round_seed, 11])
            drawn = [pool.subset(np.sort(rng.choice(len(pool), size=min(replay, len(pool)), replace=False)))]
        return Dataset.concatenate([self.train, *drawn, *[new] * self.config.repeat])


def _with_state(module: nn.Module, state: dict[str, torch.Tensor]) -> nn.Module:
    """A copy of ``module`` holding a saved round's weights (the input is not modified)."""
    restored = copy.deepcopy(module)
    restored.load_state_dict(state)
    return restored


class TrueRealization(nn.Module):
    """A problem's differentiable true simulator (:class:`amorsyn.problem.TrueGradients`) as a
    module without parameters, so it stands where a frozen surrogate does: values and gradients
    in the module's caller's dtype, evaluated in float64."""

    def __init__(self, problem: AbstractProblem):
        super().__init__()
        self.realize = required_true_realization(problem)

    def forward(self, theta: torch.Tensor, *conditions: torch.Tensor) -> torch.Tensor:
        more = tuple(c.double() for c in conditions)
        return self.realize(theta.double(), *more).to(theta.dtype)


def tune_through_true_gradients(
    problem: AbstractProblem,
    encoder: nn.Module,
    train: Dataset,
    val: Dataset,
    config: TrainConfig,
    *,
    progress: bool = True,
    checkpoint: Path | None = None,
) -> FitResult:
    """Fine-tune ``encoder`` through the true simulator itself (Eq. 3 with U in place of U_hat),
    for a problem that declares its gradients: every training and validation goal of an epoch
    costs one true simulation, so ``train`` and ``val`` are best small (a few hundred goals).
    Where the surrogate is wrong at the encoder's designs, no surrogate round can fix what this
    sees directly; it needs exact sensitivities, which the paper's setting (a black-box U) lacks.
    ``checkpoint``: resume file, as :func:`amorsyn.fit.train.fit_encoder`'s."""
    realization = TrueRealization(problem)
    return fit_encoder(problem, realization, train, val, config, init=encoder, progress=progress, checkpoint=checkpoint)


def _simulate_designs(
    problem: AbstractProblem,
    encoder: nn.Module,
    goals: np.ndarray,
    keep_hardest: int,
    holdout: float,
    workers: int,
    scheduler: str | None,
) -> tuple[Dataset, Dataset, int, int]:
    """The encoder's designs for ``goals`` with their true realizations, as (new, held-out) samples,
    the simulations run and how many failed. ``keep_hardest`` > 0 keeps only the goals where the
    designs' true cost is highest."""
    theta = clip_to_design_space(problem, network_method(encoder)(goals))
    u = generation.simulate(problem, theta, workers=workers, scheduler=scheduler, goals=goals)
    ok = problem.simulated_rows(u)
    theta, u, goals = theta[ok], u[ok], goals[ok]
    if keep_hardest:
        hardest = np.argsort(-per_goal_cost(problem, theta, u, goals), kind="stable")[:keep_hardest]
        hardest = np.sort(hardest)  # back to draw order, so the holdout is a random part of the hard set
        theta, u, goals = theta[hardest], u[hardest], goals[hardest]
    n_hold = max(1, int(holdout * len(theta)))
    new = Dataset(theta[n_hold:], u[n_hold:], goals[n_hold:], np.arange(n_hold, len(theta)))
    held = Dataset(theta[:n_hold], u[:n_hold], goals[:n_hold], np.arange(n_hold))
    return new, held, len(ok), int((~ok).sum())


def refined_method(
    problem: AbstractProblem,
    method: Synthesize,
    surrogate: nn.Module,
    steps: int,
    *,
    corrections: int = 0,
    gtol: float = 1e-7,
    backtrack: bool = True,
) -> Synthesize:
    """Refine after amortize: ``steps`` BFGS iterations through ``surrogate`` from ``method``'s design,
    on the problem's refinement objective (``problem.refinement_problem()``, usually L_g itself).

    With ``corrections`` K > 0 the steps are instead taken K times through the surrogate shifted by
    its misfit at the current design (see :func:`corrected_designs`): K + 1 true simulations per goal.
    """
    if steps < 1:
        raise ValueError(f"refine-after-amortize needs at least one BFGS step, got {steps}")
    if corrections < 0:
        raise ValueError(f"corrections must be >= 0, got {corrections}")
    objective = refinement_problem(problem)

    def synthesize(g: np.ndarray) -> np.ndarray:
        start = clip_to_design_space(problem, method(g))
        if corrections:
            return corrected_designs(problem, surrogate, g, start, steps, corrections, gtol=gtol, backtrack=backtrack)
        return direct_optimize(objective, surrogate, g, theta0=start, maxiter=steps, gtol=gtol).theta

    return synthesize


def corrected_designs(
    problem: AbstractProblem,
    surrogate: nn.Module | Callable,
    g: np.ndarray,
    theta: np.ndarray,
    steps: int,
    corrections: int,
    *,
    gtol: float = 1e-7,
    backtrack: bool = True,
    method: str = "BFGS",
) -> np.ndarray:
    """Refine designs through the surrogate, checked and corrected by the true simulator.

    Each correction simulates the current design theta_c of every goal, shifts the surrogate by its
    misfit there, U_hat'(theta) = U_hat(theta) + U(theta_c) - U_hat(theta_c) (so it is exact at
    theta_c), takes ``steps`` BFGS steps on the refinement objective through U_hat' to a proposal,
    and keeps the new design only where the true simulator confirms a lower cost with a goal term
    no higher (the regularizer alone cannot buy a step away from the target). Where it does not,
    the next round tries half the step towards the same proposal (a backtracking line search judged
    by the true simulator: the corrected surrogate is exact at theta_c but only approximately right
    around it, so its full step can overshoot); an accepted design gets a fresh proposal and a full
    step. The result is never worse on the true simulator than ``theta``, in the objective nor in
    its goal term (ties and failed simulations keep the current design). ``method``: SciPy's
    minimizer of the steps (L-BFGS-B for thousands of variables, where BFGS's dense inverse
    Hessian costs O(d^3) a step). ``backtrack=False``: the
    scheme before the line search, where a rejected goal keeps its design for good (its next
    proposal would be the same).
    """
    objective = refinement_problem(problem)
    base = frozen(as_float64(surrogate)) if isinstance(surrogate, nn.Module) else surrogate
    theta = np.array(theta, dtype=np.float64)
    u = generation.simulate(problem, theta, goals=g)
    cost, goal_cost = _true_costs(objective, theta, u, g)
    conditions = condition_args(problem, torch.as_tensor(np.asarray(g, dtype=np.float64)))
    proposal, fresh = theta.copy(), np.ones(len(g), dtype=bool)
    step = np.ones((len(g),) + (1,) * (theta.ndim - 1))
    for _ in range(corrections):
        if fresh.any():
            with torch.no_grad():
                misfit = torch.nan_to_num(torch.as_tensor(u) - base(torch.as_tensor(theta), *conditions), nan=0.0)
            for i in np.flatnonzero(fresh):
                proposal[i] = direct_optimize(
                    objective,
                    lambda d, *c, m=misfit[i : i + 1]: base(d, *c) + m,
                    g[i : i + 1],
                    theta0=theta[i : i + 1],
                    maxiter=steps,
                    gtol=gtol,
                    method=method,
                ).theta[0]
        trial = theta + step * (proposal - theta)
        u_trial = generation.simulate(problem, trial, goals=g)
        cost_trial, goal_trial = _true_costs(objective, trial, u_trial, g)
        # lower objective, and no worse on the goal term: a step whose gain is all regularizer
        # (a smoother extruder path laying a fiber further from the target) is no correction
        better = (cost_trial < cost) & (goal_trial <= goal_cost)
        theta[better], u[better], cost[better] = trial[better], u_trial[better], cost_trial[better]
        goal_cost[better] = goal_trial[better]
        step[better], step[~better] = 1.0, 0.5 * step[~better] if backtrack else 0.0
        fresh = better
    return theta


def _true_costs(
    objective: AbstractProblem, theta: np.ndarray, u: np.ndarray, g: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The objective and its goal term on true realizations, per goal; +inf where the simulation failed."""
    cost = per_goal_cost(objective, theta, u, np.asarray(g, dtype=np.float64))
    with torch.no_grad():
        goal = objective.goal_cost(
            torch.as_tensor(theta), torch.as_tensor(u), torch.as_tensor(np.asarray(g, dtype=np.float64))
        ).numpy()
    ok = np.isfinite(cost) & np.isfinite(goal)
    return np.where(ok, cost, np.inf), np.where(ok, goal, np.inf)
