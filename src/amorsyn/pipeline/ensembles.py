"""Scheduling a reproduce run's networks as ensembles: one per method over the requested seeds and weights."""

from __future__ import annotations

import json
from collections.abc import Sequence
from typing import TYPE_CHECKING

from ..config import finite_or_null
from ..data.files import atomic_write_text
from ..fit.ensemble import Member, fit_ensemble
from ..store.rundir import format_weight
from .base import ReproductionBase
from .jobs import EvaluatePart, Job, TrainEnsemble, TrainSurrogate, TrueOptimization
from .methods import ablation_weights
from .networks import save_fit

if TYPE_CHECKING:
    pass


class EnsembleTraining(ReproductionBase):
    """The ensemble half of :class:`~amorsyn.pipeline.Reproduction`."""

    def ensemble_groups(
        self, seeds: Sequence[int], reg_filter: Sequence[float] | None = None
    ) -> list[tuple[str, list[tuple[int, float]]]]:
        """(method, [(seed, weight)]) of every network still to train, one group per method."""
        ablations = ablation_weights(self.method_table())
        groups = []
        for method in ["direct-learning", "encoder", *ablations]:
            if method in ablations:
                if reg_filter is not None and not _close_to_any(ablations[method], reg_filter):
                    continue
                regs = [ablations[method]]
            else:
                regs = self.wanted_weights(reg_filter)
            keys = [
                (seed, reg)
                for seed in seeds
                for reg in regs
                if not (self.runs.has_model(seed, method, reg) or self.runs.has_part(seed, reg, method))
            ]
            if keys:
                groups.append((method, keys))
        return groups

    def train_ensemble(self, method: str, keys: Sequence[tuple[int, float]]) -> None:
        """Fit the networks of one method at these (seed, weight) pairs as one ensemble; save each
        where a lone fit would have been saved (so the evaluation parts load it)."""

        preset, table = self.preset, self.method_table()
        members, roles = [], set()
        for seed, reg in keys:
            if method == "direct-learning":
                role, problem, config, surrogate = method, self.problem(reg), preset.direct, None
            else:
                config = table[method].trains if table[method].kind == "ablation" else preset.encoder
                assert config is not None  # an ablation row carries its own schedule
                role, problem, surrogate = "encoder", self.encoder_problem(reg), self.surrogate(seed)
            members.append(Member(problem, config.replace(seed=seed, device=self.device), surrogate))
            roles.add(role)
        (role,) = roles
        name = method + "".join(f"-s{seed}r{format_weight(reg)}" for seed, reg in keys)
        where = self.runs.ensembles
        atomic_write_text(
            where / f"{name}.json",
            json.dumps(
                finite_or_null(
                    {
                        "method": method,
                        "epochs": members[0].config.epochs,
                        "members": [
                            self.runs.model(seed, method, reg).relative_to(self.runs.root).as_posix()
                            for seed, reg in keys
                        ],
                    }
                ),
                indent=2,
                default=float,
            ),
        )
        train, val, _ = self.splits()
        self.log(f"training {len(members)} {method} networks as one ensemble ({name})")
        fits = fit_ensemble(role, members, train, val, progress=self.progress, checkpoint=where / f"{name}.pt")
        for (seed, reg), member, fit in zip(keys, members, fits, strict=True):
            save_fit(
                self.runs.model(seed, method, reg),
                fit,
                member.problem,
                role,
                member.config,
                member.surrogate,
                split=self.split,
                ensemble=name,
            )
        (where / f"{name}.pt").unlink(missing_ok=True)
        (where / f"{name}.json").unlink(missing_ok=True)

    def train_ensembles(self, seeds: Sequence[int], reg_filter: Sequence[float] | None = None) -> None:
        """Every network the requested parts still need: missing surrogates (lone fits, one per
        seed), then one ensemble per method. With several workers these run in parallel processes;
        each finished ensemble's parts are evaluated next, and the parts that need no trained
        network (per-goal optimization, lookups, true-optimization) fill the cores meanwhile, so
        no core idles and no finished network waits behind hours of per-goal optimization."""

        self.run_jobs([TrainSurrogate(s) for s in seeds if not self.runs.has_model(s, "surrogate")])
        jobs: list[Job] = [
            TrainEnsemble(method, tuple(keys)) for method, keys in self.ensemble_groups(seeds, reg_filter)
        ]
        if self.workers > 1 and jobs:
            table = self.method_table()
            jobs += [
                EvaluatePart(seed, reg, name)
                for seed, reg, name in self.part_keys(seeds, reg_filter)
                if not table[name].needs_network and not self.runs.has_part(seed, reg, name)
            ]
            if self.preset.n_true_optimize and self.preset.seeds[0] in seeds:
                jobs += [
                    TrueOptimization((reg,))
                    for reg in self.wanted_weights(reg_filter)
                    if not self.runs.has_part(self.preset.seeds[0], reg, "true-optimization")
                ]
        self.run_jobs(jobs)


def _close_to_any(reg: float, regs: Sequence[float]) -> bool:
    import math

    return any(math.isclose(reg, r) for r in regs)
