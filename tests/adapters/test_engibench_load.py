"""Where Beams2D's load really is: the index ``State.new`` rounds, checked against EngiBench's own
load vector and against its own simulate (a bar to the wall carries a horizontal load, not a
vertical one), the decoder's load features and the surrogate's load maps, checked against the
elements EngiBench's own element-to-freedom map connects to the loaded freedom."""

import numpy as np
import pytest
import torch

pytest.importorskip("engibench.problems.beams2d.v1")

from amorsyn.adapters.engibench.beams2d_load import (  # noqa: E402
    LoadFeatures,
    LoadMaps,
    load_dof,
    load_key,
    load_place,
)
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


def test_load_maps_mark_the_elements_engibench_connects_to_the_loaded_freedom():
    """For loads on the top (whole-grid fractions, the corners among them) and inside, vertical and
    horizontal: the hot elements are exactly those whose freedoms in EngiBench's ``edofMat`` hold
    the loaded one, in the channel of its direction."""
    from engibench.problems.beams2d.backend import State, design_to_image

    nelx, nely = 100, 50
    forcedist = np.concatenate([[0.0, 0.37, 1.0, 0.7233, 0.7234], np.random.default_rng(2).uniform(0, 1, 20)])
    g = np.zeros((len(forcedist), 4))
    g[:, 2] = forcedist
    maps = LoadMaps(2, nelx, nely)(torch.as_tensor(g)).numpy()
    assert maps.shape == (len(g), 2, nely, nelx) and LoadMaps.out_channels == 2
    edof = State.new(nelx, nely, 2.0, 0.0).edofMat
    directions = set()
    for f, m in zip(forcedist, maps, strict=True):
        dof = int(load_dof(np.array([f]), nelx, nely)[0])
        touching = design_to_image(np.any(edof == dof, axis=1).astype(float), nelx, nely)
        vertical = dof % 2 == 1
        np.testing.assert_array_equal(m[0 if vertical else 1], touching)
        assert not m[1 if vertical else 0].any()  # the other direction's channel stays empty
        assert int(touching.sum()) in (1, 2, 4)  # a corner, an edge or inside
        directions.add((bool(vertical), int(load_place(np.array([f]), nelx, nely)[1][0]) == 0))
    assert directions >= {(True, True), (True, False), (False, False)}  # top and inside, both directions


def test_beams2d_surrogate_with_load_inputs_reads_them_and_round_trips(tmp_path):
    problem = Beams2D()
    torch.manual_seed(0)
    plain = problem.make_surrogate(None)
    surrogate = problem.make_surrogate(None, features="load")
    assert surrogate.features[0].in_channels == 3 and plain.features[0].in_channels == 1
    assert sorted(surrogate.state_dict()) == sorted(plain.state_dict())  # the maps and features store nothing
    save_model(
        tmp_path, surrogate, problem=problem, role="surrogate", train_config={}, architecture={"features": "load"}
    )
    loaded = load_model(tmp_path / "model.pt", problem)[0]
    theta = torch.full((2, 50, 100), 0.3)
    g = torch.tensor([[0.3, 2.0, 0.7233, 0.0], [0.3, 2.0, 0.7234, 0.0]])  # one node, two directions
    with torch.no_grad():
        assert torch.equal(loaded(theta, g), surrogate(theta, g))
        out = surrogate(theta, g)
    assert out.shape == (2, 1) and not torch.equal(out[0], out[1])
    with pytest.raises(ProblemError, match="no goal features named 'wind'"):
        problem.make_surrogate(None, features="wind")


def test_the_load_key_separates_what_forcedist_alone_calls_neighbours():
    """0.7233 and 0.7234 are 1e-4 apart but load one node in two directions; 0.72 loads the top."""
    c = np.array([[0.3, 2.0, 0.7233, 0.0], [0.3, 2.0, 0.7234, 0.0], [0.3, 2.0, 0.72, 0.0]])
    key = load_key(c, 2, 100, 50)
    np.testing.assert_array_equal(key[:, :3], c[:, [0, 1, 3]])
    np.testing.assert_allclose(key[:, 3:], [[0.72, 17 / 50, 0.0], [0.72, 17 / 50, 1.0], [0.72, 0.0, 1.0]])
