"""Refinement rounds on disk: resuming gives an unbroken run's networks, bit for bit; foreign or
damaged round files are refused; replay keeps a round's fine-tuning data at a fixed size."""

import numpy as np
import pytest
import torch

import amorsyn.data as datamod
import amorsyn.judge.refine as refine
from amorsyn.errors import CheckpointError
from amorsyn.fit.train import TrainConfig, fit_encoder, fit_surrogate
from amorsyn.judge.refine import RefinementConfig, refine_with_true_simulations
from amorsyn.judge.round_store import load_rounds, round_path
from amorsyn.problem.registry import make_problem

QUICK = TrainConfig(epochs=2, batch_size=32, lr=3e-3, lr_decay=0.95)


@pytest.fixture(scope="module")
def start(tmp_path_factory):
    d = tmp_path_factory.mktemp("rounds") / "data"
    problem = make_problem("ballistic")
    datamod.generate(problem, 700, d, seed=0, progress=False)
    train, val, _ = datamod.load(d).split((600, 100, 0))
    surrogate = fit_surrogate(problem, train, val, QUICK, progress=False).model
    encoder = fit_encoder(problem, surrogate, train, val, QUICK, progress=False).model
    return problem, surrogate, encoder, train, val


def _rounds(start, rounds, **kw):
    problem, surrogate, encoder, train, val = start
    config = RefinementConfig(rounds=rounds, samples=100, surrogate=QUICK, encoder=QUICK, **kw.pop("config", {}))
    return refine_with_true_simulations(problem, surrogate, encoder, train, val, config, progress=False, **kw)


def _same(a: torch.nn.Module, b: torch.nn.Module) -> bool:
    sa, sb = a.state_dict(), b.state_dict()
    return sa.keys() == sb.keys() and all(torch.equal(sa[k], sb[k]) for k in sa)


@pytest.mark.parametrize("replay", [0, 50])
def test_a_resumed_run_ends_where_an_unbroken_one_does(start, tmp_path, replay):
    s_full, e_full, r_full = _rounds(start, 3, config={"replay": replay})
    _rounds(start, 1, config={"replay": replay}, checkpoint=tmp_path)  # stopped after round 1
    assert round_path(tmp_path, 1).is_file() and not round_path(tmp_path, 2).exists()
    s_res, e_res, r_res = _rounds(start, 3, config={"replay": replay}, checkpoint=tmp_path)
    assert _same(s_full, s_res) and _same(e_full, e_res)
    assert [r.surrogate_mse_at_new_designs_after for r in r_res] == [
        r.surrogate_mse_at_new_designs_after for r in r_full
    ]
    # a finished run asked again does no round twice and returns the same networks
    s_again, e_again, r_again = _rounds(start, 3, config={"replay": replay}, checkpoint=tmp_path)
    assert _same(s_again, s_res) and _same(e_again, e_res) and len(r_again) == 3
    # and the inputs are untouched
    assert not _same(start[2], e_res)


def test_rounds_made_with_other_settings_or_damaged_are_refused(start, tmp_path):
    _rounds(start, 1, checkpoint=tmp_path)
    with pytest.raises(CheckpointError, match="samples: 100 there, 80 here"):
        problem, surrogate, encoder, train, val = start
        config = RefinementConfig(rounds=2, samples=80, surrogate=QUICK, encoder=QUICK)
        refine_with_true_simulations(
            problem, surrogate, encoder, train, val, config, progress=False, checkpoint=tmp_path
        )
    assert len(load_rounds(tmp_path, None, 5)) == 1  # read back whatever they were made with
    round_path(tmp_path, 1).write_bytes(b"not a round")
    with pytest.raises(CheckpointError, match="cannot read .*round-001.pt"):
        load_rounds(tmp_path, {}, 1)


def test_replay_fine_tunes_on_the_first_data_the_new_samples_and_a_draw_of_earlier_ones(start, monkeypatch):
    problem, surrogate, encoder, train, val = start
    seen = []
    real_fit = refine.fit_surrogate
    monkeypatch.setattr(
        refine, "fit_surrogate", lambda problem, data, *a, **k: seen.append(data) or real_fit(problem, data, *a, **k)
    )
    _rounds(start, 3, config={"replay": 50, "repeat": 2})
    new = 100 - 10  # the samples less the holdout
    assert [len(d) for d in seen] == [600 + 2 * new, 600 + 50 + 2 * new, 600 + 50 + 2 * new]
    for data in seen:
        np.testing.assert_array_equal(data.theta[:600], train.theta)  # the first data, whole
    # round 3's draw comes from rounds 1 and 2, each sample once
    drawn = seen[2].theta[600:650]
    round1, round2 = seen[0].theta[600 : 600 + new], seen[1].theta[650 : 650 + new]
    earlier = np.concatenate([round1, round2])
    assert all((earlier == row).all(axis=1).sum() == 1 for row in drawn)
    with pytest.raises(ValueError, match="replay"):
        _rounds(start, 1, config={"replay": -1})
