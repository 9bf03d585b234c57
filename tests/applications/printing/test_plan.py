"""``amorsyn plan``: reading targets, validation messages, and every output file of a plan."""

import json

import numpy as np
import pytest

from amorsyn.applications.printing.gcode import write_gcode
from amorsyn.applications.printing.plan import DENSIFY_STEP, densify, laid_fiber, laid_fibers, plan
from amorsyn.applications.printing.targets import check_target, read_target
from amorsyn.data.dataset import Dataset
from amorsyn.fit.train import TrainConfig, fit_encoder, fit_surrogate
from amorsyn.problems.extruder_path.materials import material
from amorsyn.problems.extruder_path.problem import ExtruderPath
from amorsyn.problems.extruder_path.shapes import shape
from amorsyn.store.checkpoints import save_model

OUTPUTS = (
    "extruder_path.csv",
    "extruder_path.gcode",
    "plan.png",
    "fiber_planned.csv",
    "fiber_unplanned.csv",
    "plan.json",
)


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    """A tiny encoder run (with its surrogate beside it), trained in a few seconds."""
    p = ExtruderPath(n_points=64, iterations=30)
    theta = p.sample(24, np.random.default_rng(0))
    u = p.simulate(theta)
    data = Dataset(theta, u, p.goal(theta, u, None), np.arange(24))
    train, val = data.subset(slice(0, 20)), data.subset(slice(20, 24))
    config = TrainConfig(epochs=1, batch_size=4)
    surrogate = fit_surrogate(p, train, val, config, progress=False).model
    encoder = fit_encoder(p, surrogate, train, val, config, progress=False).model
    out = tmp_path_factory.mktemp("run") / "encoder"
    save_model(out, encoder, problem=p, role="encoder", train_config=config.to_dict())
    save_model(out / "surrogate", surrogate, problem=p, role="surrogate", train_config={})
    return out


def write_points(path, points, header="x,y"):
    lines = ([header] if header else []) + [f"{x},{y}" for x, y in points]
    path.write_text("\n".join(lines) + "\n")
    return path


def check_outputs(out, summary, n_points=64):
    for name in OUTPUTS:
        assert (out / name).stat().st_size > 0, name
    stored = json.loads((out / "plan.json").read_text())
    assert stored == summary
    for key in ("chamfer_planned", "chamfer_unplanned", "seconds"):
        assert isinstance(stored[key], float) and np.isfinite(stored[key]) and stored[key] >= 0
    assert stored["n_points"] == n_points
    path = np.loadtxt(out / "extruder_path.csv", delimiter=",", skiprows=1)
    assert path.shape == (n_points, 2)
    for name in ("fiber_planned.csv", "fiber_unplanned.csv"):
        fiber = np.loadtxt(out / name, delimiter=",", skiprows=1)
        assert fiber.ndim == 2 and fiber.shape[1] == 2 and len(fiber) > n_points
    gcode = (out / "extruder_path.gcode").read_text().splitlines()
    assert sum(line.startswith("G1 ") for line in gcode) == n_points - 1
    return path


def test_plan_a_csv_square_in_millimetres(tmp_path, run_dir):
    square = shape("square") * 100 + [20.0, 30.0]  # 435 mm of fiber, starting at (20, 30) mm
    target = write_points(tmp_path / "square.csv", square)
    summary = plan(target, tmp_path / "out", model_dir=run_dir)
    path = check_outputs(tmp_path / "out", summary)
    assert np.abs(path[0] - [20.0, 30.0]).max() < 15  # same frame and units as the target
    unplanned = np.loadtxt(tmp_path / "out" / "fiber_unplanned.csv", delimiter=",", skiprows=1)
    np.testing.assert_allclose(unplanned[0], [20.0, 30.0], atol=1e-6)
    assert 0.1 < summary["chamfer_unplanned"] < 5.0  # mm: the corners are cut by several mm
    gcode = (tmp_path / "out" / "extruder_path.gcode").read_text()
    assert "G21" in gcode and "F360" in gcode


def test_plan_an_svg_with_refinement_steps(tmp_path, run_dir):
    svg = tmp_path / "wave.svg"
    svg.write_text(
        '<svg xmlns="http://www.w3.org/2000/svg" width="300mm" height="200mm" viewBox="0 0 300 200">'
        '<g transform="translate(10,0)"><path d="M 0 100 C 50 20, 100 180, 150 100 S 250 20, 280 100"/></g>'
        '<path d="M 0 0 L 5 5"/></svg>'
    )
    points = read_target(svg)
    np.testing.assert_allclose(points[0], [10.0, -100.0])  # transform applied, y flipped
    np.testing.assert_allclose(points[-1], [290.0, -100.0], atol=1e-9)
    summary = plan(
        svg,
        tmp_path / "out",
        model_dir=run_dir,
        refine_steps=2,
        corrections=1,
        material="kevlar",
        origin=(100.0, 50.0),
        feed_rate=600.0,
    )
    check_outputs(tmp_path / "out", summary)
    assert summary["refine_steps"] == 2 and summary["corrections"] == 1 and summary["material"] == "kevlar"
    first_move = next(
        line for line in (tmp_path / "out" / "extruder_path.gcode").read_text().splitlines() if line.startswith("G0")
    )
    assert first_move == "G0 X100.0000 Y50.0000"


def test_read_target_csv_with_header_comments_and_blank_lines(tmp_path):
    path = tmp_path / "t.csv"
    path.write_text("# my target\nx_mm,y_mm\n\n0,0\n1.5, 2\n3 ,4,ignored\n")
    np.testing.assert_array_equal(read_target(path), [[0, 0], [1.5, 2], [3, 4]])
    spaced = tmp_path / "t.txt"
    spaced.write_text("0 0\n1 1\n")
    np.testing.assert_array_equal(read_target(spaced), [[0, 0], [1, 1]])


@pytest.mark.parametrize(
    "content, message",
    [
        ("x,y\n0,0\n1,oops\n", "line 3"),
        ("0,0\n", "at least 2"),
        ("", "at least 2"),
    ],
)
def test_unreadable_csv_targets_get_one_line_errors(tmp_path, content, message):
    path = tmp_path / "bad.csv"
    path.write_text(content)
    with pytest.raises(ValueError, match=message) as info:
        read_target(path)
    assert "\n" not in str(info.value)


def test_unreadable_files_get_one_line_errors(tmp_path):
    with pytest.raises(ValueError, match="does not exist"):
        read_target(tmp_path / "missing.csv")
    binary = tmp_path / "blob.csv"
    binary.write_bytes(b"\xff\xfe\x00\x81" * 20)
    with pytest.raises(ValueError, match="cannot read"):
        read_target(binary)
    broken = tmp_path / "broken.svg"
    broken.write_text("<svg><path d=")
    with pytest.raises(ValueError, match="cannot read SVG"):
        read_target(broken)
    empty = tmp_path / "empty.svg"
    empty.write_text('<svg xmlns="http://www.w3.org/2000/svg"><text>hi</text></svg>')
    with pytest.raises(ValueError, match="no path"):
        read_target(empty)


@pytest.mark.parametrize(
    "points, message",
    [
        ([[0, 0], [100, 0], [100, 50], [50, -25]], "crosses or touches itself"),  # a figure 4
        ([[0, 0], [10, 0]], "shorter"),
        ([[0, 0], [500, 0]], "more than the 435 mm"),
        ([[0, 0], [np.nan, 1], [100, 0]], "NaN"),
        ([[1, 1], [1, 1]], "fewer than 2 distinct"),
    ],
)
def test_bad_targets_get_clear_messages(points, message):
    with pytest.raises(ValueError, match=message) as info:
        check_target(np.array(points, dtype=float), material("carbon-fiber"), "mm")
    assert "\n" not in str(info.value)


def test_closed_outlines_are_accepted_and_units_convert(tmp_path):
    square_in = shape("square") * 100 / 25.4  # the same square in inches
    points = check_target(square_in, material("carbon-fiber"), "in")
    assert np.hypot(*np.diff(points, axis=0).T).sum() == pytest.approx(4.35)
    with pytest.raises(ValueError, match="units"):
        check_target(square_in, material("carbon-fiber"), "furlong")


def test_bad_target_fails_before_any_model_is_needed(tmp_path):
    target = write_points(tmp_path / "line.csv", [[0, 0], [1, 0]])
    with pytest.raises(ValueError, match="shorter"):
        plan(target, tmp_path / "out", model_dir=tmp_path / "no-model")
    assert not (tmp_path / "out").exists()


def test_missing_model_is_a_clear_error(tmp_path):
    target = write_points(tmp_path / "square.csv", shape("square") * 100)
    with pytest.raises(ValueError, match="checkpoint|shipped"):
        plan(target, tmp_path / "out", model_dir=tmp_path / "nowhere")


def test_gcode_units_feed_and_origin(tmp_path):
    points = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 2.0]])
    write_gcode(tmp_path / "a.gcode", points, units="cm", origin=(5.0, 5.0))
    lines = (tmp_path / "a.gcode").read_text().splitlines()
    assert "G21 ; millimetres" in lines and "G0 X5.0000 Y5.0000" in lines
    assert "G1 X15.0000 Y5.0000 F360" in lines and lines[-1] == "G1 X15.0000 Y25.0000"
    write_gcode(tmp_path / "b.gcode", points, units="in")
    text = (tmp_path / "b.gcode").read_text()
    assert "G20" in text and "F14.1732" in text
    with pytest.raises(ValueError, match="feed_rate"):
        write_gcode(tmp_path / "c.gcode", points, feed_rate=-1)


def test_densify_keeps_vertices_and_spaces_points_at_most_a_step():
    dense = densify(np.array([[0.0, 0.0], [0.012, 0.0], [0.012, 0.0], [0.012, 0.004]]), 0.005)
    np.testing.assert_allclose(dense[:, 0], [0, 0.004, 0.008, 0.012, 0.012, 0.012], atol=1e-15)
    np.testing.assert_allclose(dense[:, 1], [0, 0, 0, 0, 0, 0.004], atol=1e-15)


def test_densify_gives_the_points_of_linspace_on_every_segment():
    path = np.cumsum(np.random.default_rng(3).normal(0, 0.02, (60, 2)), axis=0)
    expected = [path[:1]]
    for a, b in zip(path[:-1], path[1:], strict=True):
        k = max(1, int(np.ceil(np.hypot(*(b - a)) / DENSIFY_STEP)))
        expected.append(a + np.linspace(0.0, 1.0, k + 1)[1:, None] * (b - a))
    assert np.array_equal(densify(path), np.concatenate(expected))
    assert np.array_equal(densify(path[:1]), path[:1])


def test_laid_fibers_in_one_batch_are_laid_fiber_s_path_by_path():
    problem = ExtruderPath()
    s = np.linspace(0.0, 1.0, 80)[:, None]
    paths = [np.hstack([1.2 * s, 0.2 * np.sin(6 * s)]), np.hstack([0.5 * s, 0.1 * s**2])]
    paths.append(paths[0][::-1])
    fibers = laid_fibers(problem, paths, ["a", "b", "c"])
    assert len({len(densify(p)) for p in paths}) > 1  # the shorter ones padded in the batch
    for fiber, path in zip(fibers, paths, strict=True):
        assert np.array_equal(fiber, laid_fiber(problem, path))
