"""The networks of a reproduce run: surrogates, encoders, K-head encoders and refinement rounds,
each trained once and then loaded, and every row of the method table built from them."""

from __future__ import annotations

import shutil
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ..config import TrainConfig
from ..fit.candidates import fit_candidates, ranked_candidates
from ..fit.train import fit_direct, fit_encoder, fit_surrogate
from ..judge.evaluation import (
    BATCHED_OPTIMIZATION_TIMING_REPEATS,
    candidates_method,
    nearest_neighbour_method,
    network_method,
    optimization_method,
)
from ..judge.refine import refine_with_true_simulations, refined_method
from ..problem.base import AbstractProblem
from ..problem.protocols import baselines
from ..store.checkpoints import load_model, save_model
from ..store.environment import environment
from ..store.rundir import REFINEMENT_ROUNDS, TRAINING_STATE
from .base import ReproductionBase
from .methods import Method, MethodSpec

if TYPE_CHECKING:
    pass


class NetworkBuilding(ReproductionBase):
    """The network half of :class:`~amorsyn.pipeline.Reproduction`."""

    # ---- networks -------------------------------------------------------------------------------
    def train(self, problem: AbstractProblem, role: str, config: TrainConfig, run_dir: Path, surrogate: Any = None):

        if (run_dir / "model.pt").exists():
            return load_model(run_dir, problem)[0]
        train, val, _ = self.splits(config.seed)  # the network seed picks the dataset too (redraw_data)
        config = config.replace(device=self.device)
        # Long fits write their state after every epoch, so a killed run resumes mid-model.
        resume = run_dir / TRAINING_STATE
        if role == "surrogate":
            fit = fit_surrogate(problem, train, val, config, progress=self.progress, checkpoint=resume)
        elif role == "encoder":
            fit = fit_encoder(problem, surrogate, train, val, config, progress=self.progress, checkpoint=resume)
        else:
            fit = fit_direct(problem, train, val, config, progress=self.progress, checkpoint=resume)
        save_fit(run_dir, fit, problem, role, config, surrogate if role == "encoder" else None, split=self.split)
        resume.unlink(missing_ok=True)
        return fit.model

    def surrogate(self, seed: int):
        cfg = self.preset.surrogate.replace(seed=seed)
        return self.train(self.problem(), "surrogate", cfg, self.runs.model(seed, "surrogate"))

    def train_candidates(self, problem: AbstractProblem, seed: int, reg: float, surrogate: Any):

        k = self.preset.candidates
        run_dir = self.runs.model(seed, f"encoder-candidates{k}", reg)
        if (run_dir / "model.pt").exists():
            return load_model(run_dir, problem)[0]
        train, val, _ = self.splits(seed)
        cfg = self.preset.encoder.replace(seed=seed)
        fit = fit_candidates(
            problem, surrogate, train, val, cfg.replace(device=self.device), k=k, progress=self.progress
        )
        save_model(
            run_dir,
            fit.model,
            problem=problem,
            role="encoder",
            train_config=cfg.to_dict(),
            architecture={**cfg.architecture, "candidates": k},
            history={**fit.history, "best_epoch": fit.best_epoch, "seconds": fit.seconds, "environment": environment()},
            companion=surrogate,
            split=self.split,
        )
        return fit.model

    def refined(self, seed: int, reg: float, surrogate: Any):
        """(surrogate, encoder) after the preset's refinement rounds, trained once and then loaded."""

        run_dir = self.runs.model(seed, "encoder-refined", reg)
        problem = self.encoder_problem(reg)
        if (run_dir / "model.pt").exists():
            return load_model(run_dir / "surrogate", problem)[0], load_model(run_dir, problem)[0]
        config = self.preset.refinement
        assert config is not None  # rows built on refinement rounds exist only in presets that have them
        encoder = self.train(
            problem, "encoder", self.preset.encoder.replace(seed=seed), self.runs.model(seed, "encoder", reg), surrogate
        )
        train, val, _ = self.splits(seed)
        new_surrogate, new_encoder, reports = refine_with_true_simulations(
            problem,
            surrogate,
            encoder,
            train,
            val,
            config,
            seed=seed,
            workers=self.workers,
            scheduler=self.scheduler,
            progress=self.progress,
            log=self.log,
            device=self.device,
            checkpoint=run_dir / REFINEMENT_ROUNDS,  # a killed run resumes after its last round
        )
        history = {"rounds": [r.to_dict() for r in reports], "environment": environment()}
        save_model(
            run_dir / "surrogate",
            new_surrogate,
            problem=problem,
            role="surrogate",
            train_config=config.surrogate.to_dict(),
            history=history,
            split=self.split,
        )
        save_model(
            run_dir,
            new_encoder,
            problem=problem,
            role="encoder",
            train_config=config.encoder.to_dict(),
            history=history,
            split=self.split,
        )
        shutil.rmtree(run_dir / REFINEMENT_ROUNDS, ignore_errors=True)  # as the training state: resume only
        return new_surrogate, new_encoder

    # ---- methods --------------------------------------------------------------------------------
    def build(
        self,
        seed: int,
        reg: float,
        method: Method,
        surrogate: Any,
        *,
        problem: AbstractProblem | None = None,
        optimize: dict[str, Any] | None = None,
    ) -> MethodSpec:
        """The goal -> design map of one row (training or loading what it needs).

        ``problem``: the problem whose objective the row's per-goal optimization and refinement
        minimize (default: the preset's at ``reg``); ``optimize``: its BFGS options (default: the
        preset's). Networks are trained and loaded at ``reg`` either way.
        """

        preset = self.preset
        problem = self.problem(reg) if problem is None else problem
        options = preset.optimize if optimize is None else optimize
        kind = method.kind
        if kind in ("encoder", "ablation"):
            trains = preset.encoder if kind == "encoder" else method.trains
            assert trains is not None  # an ablation row carries its own schedule
            config = trains.replace(seed=seed)
            model = self.train(
                self.encoder_problem(reg), "encoder", config, self.runs.model(seed, method.name, reg), surrogate
            )
            return MethodSpec(network_method(model), surrogate=surrogate)
        if kind == "direct-learning":
            model = self.train(
                self.problem(reg),
                "direct-learning",
                preset.direct.replace(seed=seed),
                self.runs.model(seed, "direct-learning", reg),
            )
            return MethodSpec(network_method(model), surrogate=surrogate)
        if kind == "direct-optimization":
            return MethodSpec(
                optimization_method(problem, surrogate, **options),
                batched=False,
                n_goals=method.n_goals,
                surrogate=surrogate,
            )
        if kind == "direct-optimization-batched":
            through = self.refined(seed, reg, surrogate)[0] if method.refined_surrogate else surrogate
            return MethodSpec(
                optimization_method(problem, through, batched=True, **options),
                n_goals=method.n_goals,
                surrogate=through,
                timing_repeats=BATCHED_OPTIMIZATION_TIMING_REPEATS,
            )
        if kind in ("nearest-neighbour", "nearest-lookup"):
            rerank = kind == "nearest-neighbour"  # nearest-lookup: the single nearest goal's design
            return MethodSpec(
                nearest_neighbour_method(problem, self.splits(seed)[0], rerank=rerank), surrogate=surrogate
            )
        if kind == "baseline":
            return MethodSpec(baselines(problem)[method.name], surrogate=surrogate)
        if kind == "encoder-refined":
            sur, enc = self.refined(seed, reg, surrogate)
            return MethodSpec(network_method(enc), surrogate=sur)
        if kind == "refine-after":
            if method.refined_surrogate:
                sur, enc = self.refined(seed, reg, surrogate)
                start = network_method(enc)
            else:
                assert method.start is not None  # a refine-after row names the row it starts from
                sur, start = surrogate, self.build(seed, reg, self.method_table()[method.start], surrogate).synthesize
            return MethodSpec(
                refined_method(problem, start, sur, method.steps, corrections=method.corrections),
                batched=False,
                surrogate=sur,
            )
        if kind == "candidates":
            sur = self.refined(seed, reg, surrogate)[0] if method.refined_surrogate else surrogate
            model = self.train_candidates(self.encoder_problem(reg), seed, reg, sur)

            return MethodSpec(
                candidates_method(problem, model, sur),
                surrogate=sur,
                candidates=lambda g, model=model, sur=sur: ranked_candidates(problem, model, sur, g)[0],
            )
        raise ValueError(f"no builder for method kind {kind!r}")


def save_fit(
    run_dir: Path,
    fit: Any,
    problem: AbstractProblem,
    role: str,
    config: TrainConfig,
    companion: Any = None,
    *,
    split: dict[str, Any] | None = None,
    **history: Any,
) -> None:
    """Save a fitted model where its parts load it, with its schedule, history and data split."""

    save_model(
        run_dir,
        fit.model,
        problem=problem,
        role=role,
        train_config=config.to_dict(),
        architecture=config.architecture,
        history={
            **fit.history,
            "best_epoch": fit.best_epoch,
            "seconds": fit.seconds,
            **history,
            "environment": environment(),
        },
        companion=companion,
        split=split,
    )
