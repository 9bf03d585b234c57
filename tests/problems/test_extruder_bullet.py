"""Bullet (pybullet) fiber-laying simulator: physics, contracts, failure and determinism.

A few short prints (a straight line of length 1 and an L of two 0.6 legs), each a few seconds.
"""

import subprocess
import sys

import numpy as np
import pytest

pytest.importorskip("pybullet")

from amorsyn.problems.extruder_path.bullet import (
    BulletParams,
    BulletSimulationError,
    bullet_material,
    lay_fiber_bullet,
    simulate_paths_bullet,
)

PARAMS = bullet_material("carbon-fiber")
CORNER = np.array([0.6, 0.0])


def line(length=1.0, points=101):
    return np.stack([np.linspace(0.0, length, points), np.zeros(points)], axis=1)


def l_path():
    leg = np.linspace(0.0, 0.6, 61)
    first = np.stack([leg, np.zeros_like(leg)], axis=1)
    second = np.stack([np.full(60, 0.6), leg[1:]], axis=1)
    return np.concatenate([first, second])


@pytest.fixture(scope="module")
def laid_line():
    return lay_fiber_bullet(line(), PARAMS)


@pytest.fixture(scope="module")
def laid_l():
    # Translated away from the origin: the simulator must translate in and out.
    return lay_fiber_bullet(l_path() + [0.3, -0.2], PARAMS)


def polyline_distance(points, polyline):
    """Distance of each point to a polyline, `(k,)`."""
    a, b = polyline[:-1], polyline[1:]
    ab = b - a
    t = np.clip(((points[:, None] - a) * ab).sum(-1) / (ab * ab).sum(-1).clip(1e-300), 0, 1)
    nearest = a + t[..., None] * ab
    return np.linalg.norm(points[:, None] - nearest, axis=-1).min(axis=1)


def test_straight_line_is_laid_almost_unchanged(laid_line):
    fiber, extruder = laid_line.fiber, laid_line.extruder
    assert not laid_line.ran_out_of_fiber
    assert fiber.shape == extruder.shape and fiber.shape[0] > 80
    assert np.array_equal(fiber[0], [0.0, 0.0]) and np.array_equal(extruder[0], [0.0, 0.0])
    assert np.abs(fiber[:, 1]).max() < 1e-3  # stays on the line
    steps = np.hypot(*np.diff(fiber, axis=0).T)
    # Joints are exact in 3-D; a link that lands tilted shows shorter in the plane. Where that
    # happens depends on the contact solver's rounding (another machine put one link 8 % short at
    # x = 0.78), so: most links exact, none stretched, none far short.
    assert np.median(np.abs(steps / PARAMS.link_length - 1)) < 2e-3
    assert steps.max() < PARAMS.link_length * 1.002 and steps.min() > PARAMS.link_length * 0.9
    assert 0.9 < fiber[-1, 0] < 1.1  # the cut tail lies near the path end
    # The fiber touches down a lag behind the nozzle, as a dragged fiber does.
    lag = extruder[20:-20, 0] - fiber[20:-20, 0]
    assert 0.03 < np.median(lag) < 0.2
    assert np.all(np.diff(laid_line.extruder_arclength) >= 0)


def test_corner_is_cut_inside(laid_l):
    fiber = laid_l.fiber - [0.3, -0.2]
    np.testing.assert_allclose(fiber[0], [0.0, 0.0], atol=1e-12)
    # Inside the corner, never bulging out of it.
    assert fiber[:, 0].max() < 0.6 + 0.01 and fiber[:, 1].min() > -0.01
    cut = np.hypot(*(fiber - CORNER).T).min()
    assert 0.03 < cut < 0.2
    assert np.hypot(*(fiber[-1] - [0.6, 0.6]).T) < 0.1


def test_bit_identical_reruns(laid_l):
    again = lay_fiber_bullet(l_path() + [0.3, -0.2], PARAMS)
    assert np.array_equal(again.fiber, laid_l.fiber)
    assert np.array_equal(again.extruder, laid_l.extruder)
    assert np.array_equal(again.extruder_arclength, laid_l.extruder_arclength)


def test_fixed_size_contract(laid_line):
    good = line()
    bad = good.copy()
    bad[5, 0] = np.nan
    paths = np.stack([good, bad, np.zeros_like(good)])  # the last never moves the nozzle
    u = simulate_paths_bullet(paths, PARAMS)
    assert u.shape == paths.shape
    assert np.isfinite(u[0]).all() and np.isnan(u[1:]).all()
    np.testing.assert_array_equal(u[0, 0], good[0])  # the anchor before the span is taut
    np.testing.assert_allclose(u[0, -1], laid_line.fiber[-1])  # the fiber end at the end
    assert polyline_distance(u[0], laid_line.fiber).max() < 1e-9  # on the laid fiber
    assert np.all(np.diff(u[0, :, 0]) >= -1e-12)  # never runs backward along the line
    with pytest.raises(ValueError, match="shape"):
        simulate_paths_bullet(good, PARAMS)
    with pytest.raises(ValueError, match="BulletParams"):
        simulate_paths_bullet(paths, [PARAMS])


def test_time_limits_report_failure():
    path = line(0.5, 51)
    short = BulletParams(time_limit=1.0)  # 200 steps: the nozzle cannot finish
    with pytest.raises(BulletSimulationError, match="time limit"):
        lay_fiber_bullet(path, short)
    assert np.isnan(simulate_paths_bullet(path[None], short)).all()
    with pytest.raises(BulletSimulationError, match="wall-clock"):
        lay_fiber_bullet(path, BulletParams(wall_time_limit=1e-9))


def test_no_pybullet_banner(capfd):
    code = "from amorsyn.problems.extruder_path.bullet import import_pybullet; import_pybullet(); print('ok')"
    done = subprocess.run([sys.executable, "-c", code], check=False, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    assert done.stdout == "ok\n" and "pybullet" not in done.stderr
    lay_fiber_bullet(line(0.05, 6), BulletParams(time_limit=20.0))
    out, err = capfd.readouterr()
    assert out == "" and err == ""


def test_missing_pybullet_says_how_to_install(monkeypatch):
    from amorsyn.problems.extruder_path.bullet import import_pybullet

    monkeypatch.setitem(sys.modules, "pybullet", None)  # makes `import pybullet` fail
    with pytest.raises(ImportError, match=r"pip install amorsyn\[bullet\]"):
        import_pybullet()


def test_params_presets_and_validation():
    carbon, kevlar = bullet_material("carbon-fiber"), bullet_material("kevlar")
    # T = mu_h x the weight of the 0.15 feed on the head (15 links of mass 1, g = 10).
    assert carbon.feed_tension == pytest.approx(1.81 * 15 * 10)
    assert kevlar.feed_tension < carbon.feed_tension
    assert kevlar.spring_stiffness == 15.0 and carbon.max_links == 435
    # The explicit springs must resolve the zigzag mode: omega dt = sqrt(4 k / J) dt < 1.
    assert np.sqrt(4 * carbon.spring_stiffness / carbon.rotational_inertia) * 0.005 < 1
    for bad in ({"link_length": 0.0}, {"speed": float("nan")}, {"keep_bonded": 1.5}):
        with pytest.raises(ValueError):
            BulletParams(**bad)
    with pytest.raises(ValueError, match="unknown material"):
        bullet_material("glass")


def test_array_quaternion_helpers_match_the_textbook_formulas_bit_for_bit():
    # The stepping loop's products are written on permuted columns for speed; they must give
    # exactly the floats of the component-wise formulas, so the engine's fibers stay the same.
    from amorsyn.problems.extruder_path import bullet

    rng = np.random.default_rng(3)
    a, b = rng.normal(size=(2, 19, 4))
    a[3, 1] = b[4, 2] = -0.0  # signed zeros must come out the same too
    (ax, ay, az, aw), (bx, by, bz, bw) = a.T, b.T
    textbook = np.stack(
        [
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz,
        ],
        axis=-1,
    )
    assert bullet._qmul(a, b).tobytes() == textbook.tobytes()
    conj = a * np.array([-1.0, -1.0, -1.0, 1.0])
    assert bullet._qconj_mul(a, b).tobytes() == bullet._qmul(conj, b).tobytes()
    u, v = a[:, :3], b[:, :3]
    (ux, uy, uz), (vx, vy, vz) = u.T, v.T
    cross = np.stack([uy * vz - uz * vy, uz * vx - ux * vz, ux * vy - uy * vx], axis=-1)
    assert bullet._cross(u, v).tobytes() == cross.tobytes()
    unit = a / np.linalg.norm(a, axis=1, keepdims=True)
    for q in unit:
        assert bullet._qaxis_one(q.tolist()).tobytes() == bullet._qaxis(q[None])[0].tobytes()
