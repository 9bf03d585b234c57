"""Tests of the taut-fiber leash simulator and its material presets (its sine calibration: tests/applications)."""

from __future__ import annotations

import numpy as np
import pytest

from amorsyn.applications.printing.calibrate import sine_response
from amorsyn.problems.extruder_path.leash import (
    FIBER_LIMIT,
    LeashParams,
    lay_fiber,
    lay_fibers,
    printed_prefix,
    simulate_paths,
)
from amorsyn.problems.extruder_path.materials import (
    MATERIALS,
    load_material,
    load_preset,
    material,
    save_preset,
)

SIDE = FIBER_LIMIT / 4  # the authors' square: perimeter 4.35


# ---- helpers ------------------------------------------------------------------------------------


def line_path(length: float, direction=(0.6, 0.8), n: int = 301) -> np.ndarray:
    """Straight path from the origin, `(n, 2)`."""
    return np.linspace(0.0, length, n)[:, None] * np.asarray(direction)


def square_path(side: float = SIDE, per_side: int = 200) -> np.ndarray:
    """Closed square from the origin, counter-clockwise, `(4 * per_side + 1, 2)`."""
    corners = np.array([[0, 0], [side, 0], [side, side], [0, side], [0, 0]], dtype=float)
    t = np.linspace(0.0, 1.0, per_side, endpoint=False)[:, None]
    sides = [a + t * (b - a) for a, b in zip(corners[:-1], corners[1:], strict=True)]
    return np.concatenate([*sides, corners[-1:]])


def smooth_loop(seed: int, n: int = 800, perimeter: float = 8.0) -> np.ndarray:
    """A random smooth closed curve from the origin (radial Fourier series), `(n, 2)`."""
    rng = np.random.default_rng(seed)
    phi = np.linspace(0.0, 2.0 * np.pi, n)
    k = np.arange(2, 9)[:, None]  # harmonics, (7, 1)
    amplitude = rng.normal(size=k.shape) * 0.3 / k**2
    phase = rng.uniform(0.0, 2.0 * np.pi, size=k.shape)
    radius = 1.0 + (amplitude * np.cos(k * phi + phase)).sum(axis=0)  # (n,)
    curve = np.stack([radius * np.cos(phi), radius * np.sin(phi)], axis=1)
    curve *= perimeter / np.hypot(*np.diff(curve, axis=0).T).sum()
    return curve - curve[0]


def distance_to_polyline(points: np.ndarray, polyline: np.ndarray) -> np.ndarray:
    """Distance from each point `(k, 2)` to a polyline `(m, 2)`, `(k,)`."""
    a, step = polyline[:-1], np.diff(polyline, axis=0)  # (m - 1, 2)
    rel = points[:, None] - a[None]  # (k, m - 1, 2)
    t = np.clip((rel * step).sum(-1) / np.maximum((step * step).sum(-1), 1e-300), 0.0, 1.0)
    return np.hypot(*np.moveaxis(rel - t[..., None] * step, -1, 0)).min(axis=1)


def rotation(angle: float) -> np.ndarray:
    return np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])


CARBON = MATERIALS["carbon-fiber"]


# ---- physics ------------------------------------------------------------------------------------


def test_straight_path_is_laid_unchanged_with_the_fiber_lagging_by_the_free_length():
    direction = np.array([0.6, 0.8])
    path = line_path(2.0, direction)
    laid = lay_fiber(path, CARBON)

    normal = np.array([-direction[1], direction[0]])
    np.testing.assert_allclose(laid.fiber @ normal, 0.0, atol=1e-12)  # on the line
    along = laid.fiber @ direction
    np.testing.assert_allclose(np.diff(along), CARBON.element_length, rtol=1e-9)
    assert 2.0 - CARBON.element_length < along[-1] <= 2.0 + 1e-12  # reaches the end
    assert not laid.ran_out_of_fiber
    # While tracking, each element bonds a free length behind the nozzle.
    tracking = laid.extruder_arclength < 2.0
    lag = np.hypot(*(laid.extruder - laid.fiber)[tracking][1:].T)
    np.testing.assert_allclose(lag, CARBON.free_length, rtol=1e-9)

    # Fixed-size form: the touchdown point is exactly l behind every design point (the
    # interpolation between bonding events is exact on a line). It stays at the start
    # while the span is slack, and ends at the fiber's end.
    u = simulate_paths(path[None], CARBON)[0]
    s = path @ direction
    expected = np.append(np.clip(s[:-1] - CARBON.free_length, 0.0, None), along[-1])
    np.testing.assert_allclose(u @ direction, expected, atol=1e-12)


def test_zero_free_length_lays_the_fiber_on_the_path():
    loop = smooth_loop(seed=1, perimeter=4.0)
    laid = lay_fiber(loop, LeashParams(0.0, 0.0, element_length=0.005))
    assert distance_to_polyline(laid.fiber, loop).max() < 1e-3


@pytest.mark.parametrize("params", [CARBON, LeashParams(0.2, 0.0), LeashParams(0.05, 0.05 / 3)])
def test_translation_and_rotation_equivariance(params):
    loop = smooth_loop(seed=2)
    u = simulate_paths(loop[None], params)[0]
    turn, shift = rotation(0.7), np.array([3.0, -2.0])
    moved = simulate_paths((loop @ turn.T + shift)[None], params)[0]
    np.testing.assert_allclose(moved, u @ turn.T + shift, atol=1e-9)


def test_fiber_is_inextensible():
    params = LeashParams(0.15, 0.05, element_length=0.01)
    for laid in lay_fibers(np.stack([smooth_loop(seed) for seed in range(4)]), params):
        element = np.hypot(*np.diff(laid.fiber, axis=0).T)
        np.testing.assert_allclose(element, params.element_length, rtol=1e-9)
        assert laid.fiber_length == pytest.approx((len(laid.fiber) - 1) * 0.01, rel=1e-9)


def test_square_corners_are_cut_inward_and_more_so_for_a_longer_free_length():
    square = square_path()
    inner_corners = np.array([[SIDE, 0.0], [SIDE, SIDE], [0.0, SIDE]])
    cuts = []
    for free in (0.05, 0.1, 0.2):
        for ratio in (0.0, 1 / 4, 1 / 3):
            laid = lay_fiber(square, LeashParams(free, ratio * free, element_length=0.005))
            cut = distance_to_polyline(inner_corners, laid.fiber)
            assert cut.min() > 0.4 * free
            # Up to lambda_b = l / 4 the leash is critically damped and never leaves the
            # square. At l / 3 it overshoots slightly after each corner.
            bulge = max(-laid.fiber.min(), laid.fiber.max() - SIDE)
            assert bulge < (1e-9 if ratio <= 1 / 4 else 0.02 * free)
            if ratio == 0.0:
                cuts.append(cut.mean())
    # The feasibility study's prototype gave 0.037, 0.070 and 0.137 for the tractrix.
    np.testing.assert_allclose(cuts, [0.035, 0.068, 0.135], atol=0.005)
    assert cuts[0] < cuts[1] < cuts[2]


def test_hairpin_reversal_is_laid_with_a_kink_not_a_runaway():
    out = np.linspace(0.0, 1.0, 101)
    back = np.linspace(1.0, 0.0, 101)[1:]
    hairpin = np.concatenate([np.stack([out, 0 * out], 1), np.stack([back, np.full_like(back, 1e-3)], 1)])
    laid = lay_fiber(hairpin, CARBON)
    # The heading cannot follow the reversal and falls back to the chord. The fiber folds
    # back on itself, is shorter than the nozzle travel, and ends at the path end.
    assert np.abs(laid.fiber[:, 1]).max() < 1.1e-3
    assert laid.fiber_length < 2.0 - CARBON.free_length
    np.testing.assert_allclose(laid.fiber[-1], hairpin[-1], atol=CARBON.element_length)


def test_sine_amplitude_shrinks_linearly_with_the_commanded_amplitude():
    amplitudes = np.arange(30, 66, 5) / 100  # the paper's 3.0-6.5 cm
    printed = sine_response(LeashParams(0.1, 0.1 / 3), amplitudes, 1.0)
    slope, intercept = np.polyfit(amplitudes, printed, 1)
    residual = printed - (slope * amplitudes + intercept)
    r_squared = 1.0 - (residual**2).sum() / ((printed - printed.mean()) ** 2).sum()
    assert r_squared > 0.999
    assert 0.9 < slope < 1.0 and (printed < amplitudes).all()
    # A longer free length smooths more: the slope falls.
    stiffer = sine_response(LeashParams(0.2, 0.2 / 3), amplitudes, 1.0)
    assert np.polyfit(amplitudes, stiffer, 1)[0] < slope - 0.05


@pytest.mark.parametrize("free, ratio", [(0.1, 0.0), (0.2, 1 / 6), (0.3, 1 / 3)])
def test_small_sines_follow_the_linearised_transfer_function(free, ratio):
    # |H(k)| = 1 / |1 + i k l - k^2 l lambda_b|, the d -> 0 limit (see leash.py).
    k = 2.0 * np.pi
    gain = 1.0 / abs(1.0 + 1j * k * free - k * k * free * ratio * free)
    params = LeashParams(free, ratio * free, element_length=0.002)
    measured = sine_response(params, [0.01], 1.0)[0] / 0.01
    assert measured == pytest.approx(gain, rel=0.01)


# ---- pairing contract ---------------------------------------------------------------------------


def test_lay_fiber_pairs_each_element_with_the_nozzle_position_at_bonding():
    loop = smooth_loop(seed=3)
    laid = lay_fiber(loop, CARBON)
    assert laid.extruder.shape == laid.fiber.shape == (laid.extruder_arclength.size, 2)
    np.testing.assert_array_equal(laid.extruder[0], loop[0])
    np.testing.assert_array_equal(laid.fiber[0], loop[0])
    assert (np.diff(laid.extruder_arclength) >= 0).all()
    # Element j bonds when the nozzle is l + d from the previous bonded point.
    reach = np.hypot(*(laid.extruder[1:] - laid.fiber[:-1]).T)
    np.testing.assert_allclose(reach, CARBON.free_length + CARBON.element_length, rtol=1e-9)
    # The nozzle positions are on the commanded path.
    assert distance_to_polyline(laid.extruder, loop).max() < 1e-12


def test_simulate_paths_pairs_every_design_point_with_a_point_on_the_laid_fiber():
    path = printed_prefix(smooth_loop(seed=4), CARBON)
    u = simulate_paths(path[None], CARBON)[0]
    laid = lay_fiber(path, CARBON)
    assert u.shape == path.shape
    np.testing.assert_array_equal(u[0], path[0])
    np.testing.assert_allclose(u[-1], laid.fiber[-1], atol=1e-12)
    assert distance_to_polyline(u, laid.fiber).max() < 1e-9
    # Fiber is bonded in order: u walks forward along the fiber, never back.
    along = np.array([_fiber_arclength(laid.fiber, p) for p in u])
    assert (np.diff(along) > -1e-9).all()
    # While the span is slack (nozzle within l of the start), nothing has bonded yet.
    slack = np.hypot(*(path - path[0]).T) < CARBON.free_length - 1e-9
    slack &= np.cumsum(slack) == np.arange(1, slack.size + 1)  # the leading run only
    np.testing.assert_array_equal(u[slack], np.broadcast_to(path[0], u[slack].shape))


def _fiber_arclength(fiber: np.ndarray, point: np.ndarray) -> float:
    """Arc length along the fiber of its nearest point to ``point``."""
    seg = np.diff(fiber, axis=0)
    t = np.clip(((point - fiber[:-1]) * seg).sum(1) / (seg * seg).sum(1), 0.0, 1.0)
    j = np.argmin(np.hypot(*(fiber[:-1] + t[:, None] * seg - point).T))
    return float(np.hypot(*seg[:j].T).sum() + t[j] * np.hypot(*seg[j]))


def test_batched_and_per_path_params_match_single_runs_bitwise():
    loops = np.stack([smooth_loop(seed) for seed in range(5)])
    params = [LeashParams(0.05 * (i + 1), 0.01 * i) for i in range(5)]
    batch = simulate_paths(loops, params)
    for i in range(5):
        np.testing.assert_array_equal(batch[i], simulate_paths(loops[i : i + 1], params[i])[0])
    np.testing.assert_array_equal(batch, simulate_paths(loops, params))  # deterministic


# ---- fiber budget -------------------------------------------------------------------------------


def test_laying_stops_at_the_fiber_limit():
    path = line_path(6.0, n=601)
    laid = lay_fiber(path, CARBON)
    assert laid.ran_out_of_fiber
    assert len(laid.fiber) - 1 == 435  # not 434: 4.35 / 0.01 rounds below 435 in floats
    assert laid.fiber_length == pytest.approx(FIBER_LIMIT, rel=1e-9)

    u = simulate_paths(path[None], CARBON)[0]
    past_cut = np.linspace(0.0, 6.0, 601) > laid.extruder_arclength[-1]
    np.testing.assert_allclose(u[past_cut], np.broadcast_to(laid.fiber[-1], u[past_cut].shape))


def test_printed_prefix_lays_the_same_fiber_and_ends_where_the_fiber_runs_out():
    loop = smooth_loop(seed=5, perimeter=10.0)
    prefix = printed_prefix(loop, CARBON)
    full, cut = lay_fiber(loop, CARBON), lay_fiber(prefix, CARBON)
    np.testing.assert_allclose(prefix[-1], full.extruder[-1], atol=1e-12)
    assert len(cut.fiber) == len(full.fiber) == CARBON.max_elements + 1
    np.testing.assert_allclose(cut.fiber[:-1], full.fiber[:-1], atol=1e-9)
    np.testing.assert_allclose(cut.fiber[-1], full.fiber[-1], atol=CARBON.element_length)
    short = line_path(1.0)
    np.testing.assert_array_equal(printed_prefix(short, CARBON), short)


# ---- failures -----------------------------------------------------------------------------------


def test_bad_rows_give_nan_and_do_not_disturb_the_others():
    good = smooth_loop(seed=6, n=400)
    with_nan = good.copy()
    with_nan[100, 1] = np.nan
    no_length = np.zeros_like(good)
    too_short = line_path(0.5 * CARBON.element_length, n=400)
    u = simulate_paths(np.stack([good, with_nan, no_length, too_short, good]), CARBON)
    assert np.isfinite(u[[0, 4]]).all()
    assert np.isnan(u[1:4]).all()
    np.testing.assert_array_equal(u[0], simulate_paths(good[None], CARBON)[0])


def test_invalid_inputs_raise_value_errors():
    with pytest.raises(ValueError, match="non-finite"):
        lay_fiber(np.array([[0.0, 0.0], [np.inf, 1.0]]), CARBON)
    with pytest.raises(ValueError, match="too short"):
        lay_fiber(np.zeros((10, 2)), CARBON)
    with pytest.raises(ValueError, match="shape"):
        simulate_paths(np.zeros((4, 2)), CARBON)
    with pytest.raises(ValueError, match="2 LeashParams for 3 paths"):
        simulate_paths(np.zeros((3, 5, 2)), [CARBON, CARBON])


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"free_length": 0.1, "bending_length": 0.06}, "free_length / 3"),
        ({"free_length": -0.1}, "free_length must be >= 0"),
        ({"free_length": 0.1, "element_length": 0.0}, "element_length must be > 0"),
        ({"free_length": float("nan")}, "finite"),
        ({"free_length": 0.1, "fiber_limit": 0.001}, "fiber_limit"),
    ],
)
def test_leash_params_reject_unphysical_values(kwargs, message):
    with pytest.raises(ValueError, match=message):
        LeashParams(**kwargs)


# ---- materials ----------------------------------------------------------------------------------


def test_material_presets_round_trip_through_toml(tmp_path):
    for name, params in MATERIALS.items():
        path = save_preset(tmp_path / f"{name}.toml", params, name=name, source='a "quoted" note')
        assert load_preset(path) == params
        assert load_material(str(path)) == params == load_material(name) == material(name)
    assert material("carbon-fiber").free_length > material("kevlar").free_length


def test_load_preset_rejects_bad_files(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("free_length = 0.1\nbending_length = 0.01\nstiffness = 3\n")
    with pytest.raises(ValueError, match="unknown preset key"):
        load_preset(bad)
    bad.write_text("free_length = 0.1\n")
    with pytest.raises(ValueError, match="missing preset key"):
        load_preset(bad)
    bad.write_text("free_length = 0.1\nbending_length = 0.2\n")
    with pytest.raises(ValueError, match="free_length / 3"):
        load_preset(bad)
    with pytest.raises(ValueError, match="neither a material"):
        load_material("graphene")
