"""Where Beams2D's load really is: the index ``State.new`` rounds, checked against EngiBench's own
load vector and against its own simulate (a bar to the wall carries a horizontal load, not a
vertical one), and the decoder's load features."""

import numpy as np
import pytest
import torch

pytest.importorskip("engibench.problems.beams2d.v1")

from amorsyn.adapters.engibench.beams2d_load import LoadFeatures, load_dof, load_place  # noqa: E402
from amorsyn.adapters.engibench.problem import Beams2D  # noqa: E402
from amorsyn.errors import ProblemError  # noqa: E402
from amorsyn.store.checkpoints import load_model, save_model  # noqa: E402

torch.set_num_threads(1)


def test_the_loaded_freedom_is_engibench_own():
    from engibench.problems.beams2d.backend import State

    forcedist = np.concatenate([np.random.default_rng(0).uniform(0, 1, 60), np.arange(0, 101, 7) / 100])
    dof = load_dof(forcedist, 100, 50).numpy()
    for f, d in zip(forcedist, dof, strict=True):
        assert np.flatnonzero(State.new(100, 50, 2.0, float(f)).f[:, 0]).tolist() == [d]


def test_whole_grid_fractions_load_the_top_vertically_and_others_move_inside():
    column, row, vertical = load_place(np.array([0.0, 0.37, 1.0]), 100, 50)
    assert column.tolist() == [0, 37, 100] and row.tolist() == [0, 0, 0] and vertical.all()
    column, row, vertical = load_place(np.array([0.7233, 0.7234]), 100, 50)
    assert column.tolist() == [72, 72] and row.tolist() == [17, 17]  # inside the beam, not on its top
    assert vertical.tolist() == [False, True]  # the same node: 1e-4 apart, one horizontal, one vertical


def test_a_bar_to_the_wall_carries_a_horizontal_load_only():
    """EngiBench's own simulate: a bar along the loaded row from the symmetry wall (fixed in x) to
    the load is stiff for the horizontal load and nearly a mechanism for the vertical one."""
    problem = Beams2D()
    compliance = {}
    for f in (0.7233, 0.7234):
        column, row, vertical = (int(v[0]) for v in load_place(np.array([f]), 100, 50))
        bar = np.zeros((50, 100))
        bar[max(row - 3, 0) : row + 3, : column + 2] = 1.0
        condition = np.array([[bar.mean(), 2.0, f, 0.0]])
        compliance[bool(vertical)] = float(problem.simulate(bar[None], condition)[0, 0])
    assert compliance[False] < 1e3 < 1e6 < compliance[True]


def test_features_follow_the_load_and_keep_the_checkpoint():
    features = LoadFeatures(4, 2, 100, 50)
    g = torch.tensor([[0.3, 2.0, 0.7233, 0.0], [0.3, 2.0, 0.7234, 0.0]], dtype=torch.float64)
    out = features(g)
    assert out.shape == (2, features.out_dim) and torch.equal(out[:, :4], g)
    assert out[:, 6].tolist() == [0.0, 1.0]  # the direction: horizontal, vertical
    assert not list(features.state_dict())  # nothing stored: the function is the problem's


def test_beams2d_decoder_with_load_features_round_trips(tmp_path):
    problem = Beams2D()
    torch.manual_seed(0)
    encoder = problem.make_encoder(None, budget="volfrac", features="load")
    g = torch.as_tensor(problem.sample_conditions(3, np.random.default_rng(1)), dtype=torch.float32)
    arch = {"budget": "volfrac", "features": "load"}
    save_model(tmp_path, encoder, problem=problem, role="encoder", train_config={}, architecture=arch)
    loaded = load_model(tmp_path / "model.pt", problem)[0]
    with torch.no_grad():
        assert torch.equal(loaded(g), encoder(g))
        assert torch.allclose(encoder(g).mean((1, 2)), g[:, 0], atol=1e-5)  # the budget still holds
    with pytest.raises(ProblemError, match="no goal features named 'wind'"):
        problem.make_encoder(None, budget="volfrac", features="wind")
