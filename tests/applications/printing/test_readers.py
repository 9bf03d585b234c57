"""Reading what CAD tools write: SVG transform chains, clones and invisible elements; DXF blocks,
splines, bulges and bounds; chaining many segments; crossings between paths."""

import time
from pathlib import Path

import numpy as np
import pytest

from amorsyn.applications.printing.drawings import crossings, load_drawing
from amorsyn.applications.printing.dxf import chain

HEAD = (
    '<svg xmlns="http://www.w3.org/2000/svg" xmlns:xlink="http://www.w3.org/1999/xlink" '
    'width="200mm" height="200mm" viewBox="0 0 400 400">'
)


def svg(tmp_path, body):
    path = tmp_path / "d.svg"
    path.write_text(HEAD + body + "</svg>")
    return load_drawing(path)


def rotated_rectangle(cx, cy, w, h, degrees):
    a = np.radians(degrees)
    corners = np.array([[-w, -h], [w, -h], [w, h], [-w, h]]) / 2
    return corners @ np.array([[np.cos(a), np.sin(a)], [-np.sin(a), np.cos(a)]]) + [cx, cy]


def test_a_rotated_rect_keeps_its_whole_transform_chain(tmp_path):
    # a 100 x 60 mm plate rotated 30 degrees in a group, as Inkscape writes it; viewBox 2 units per mm
    body = (
        '<g transform="translate(200,200)"><rect id="plate" x="-100" y="-60" width="200" height="120" '
        'transform="rotate(30)"/></g>'
    )
    (plate,) = svg(tmp_path, body).paths
    expected = rotated_rectangle(100, 100, 100, 60, -30)  # y flipped: the rotation turns the other way
    assert plate.closed and plate.length == pytest.approx(320, rel=1e-6)
    for corner in expected:
        assert np.hypot(*(plate.points - corner).T).min() < 1e-6
    assert np.ptp(plate.points, axis=0) == pytest.approx(np.ptp(expected, axis=0), rel=1e-6)


def test_skewed_ellipses_nested_groups_and_use_clones(tmp_path):
    body = (
        '<defs><circle id="hole" cx="0" cy="0" r="20"/></defs>'
        '<ellipse id="e" cx="100" cy="100" rx="40" ry="20" transform="skewX(30)"/>'
        '<g transform="scale(2)"><g transform="translate(50,50)"><circle id="c" cx="0" cy="0" r="10"/></g></g>'
        '<use id="u1" xlink:href="#hole" x="300" y="300"/>'
        '<use id="u2" href="#hole" transform="translate(100,300) scale(1.5)"/>'
    )
    body += '<defs><g id="pair"><circle cx="0" cy="0" r="5"/><circle cx="20" cy="0" r="5"/></g></defs>'
    body += '<use id="twice" href="#pair" x="100" y="100"/>'
    paths = {p.name: p for p in svg(tmp_path, body).paths}
    assert sorted(paths) == ["c", "e", "twice", "twice-2", "u1", "u2"]  # a clone's shapes are told apart
    # the circle in nested groups: centre (100, 100) user units = (50, 150) mm with y up, radius 10 mm
    np.testing.assert_allclose(np.hypot(*(paths["c"].points - [50, 150]).T), 10, atol=1e-6)
    np.testing.assert_allclose(np.hypot(*(paths["u1"].points - [150, 50]).T), 10, atol=1e-6)
    np.testing.assert_allclose(np.hypot(*(paths["u2"].points - [50, 50]).T), 15, atol=1e-6)
    # skewX(30) shears x by y tan 30: the ellipse's points satisfy the sheared ellipse's equation
    x, y_svg = paths["e"].points[:, 0] * 2, (200 - paths["e"].points[:, 1]) * 2
    x0 = x - y_svg * np.tan(np.radians(30))
    np.testing.assert_allclose(((x0 - 100) / 40) ** 2 + ((y_svg - 100) / 20) ** 2, 1, atol=1e-4)


def test_invisible_elements_and_text_are_listed_as_skipped(tmp_path):
    body = (
        '<rect id="seen" x="10" y="10" width="100" height="60"/>'
        '<rect id="clear" x="10" y="10" width="100" height="60" opacity="0"/>'
        '<g opacity="0"><rect id="in-clear-group" x="10" y="10" width="100" height="60"/></g>'
        '<rect id="hidden" x="10" y="10" width="100" height="60" visibility="hidden"/>'
        '<rect id="unpainted" x="10" y="10" width="100" height="60" fill="none"/>'
        '<rect id="outlined" x="10" y="10" width="100" height="60" fill="none" stroke="black"/>'
        '<text id="label" x="10" y="10">part 7</text>'
        '<image id="photo" x="0" y="0" width="10" height="10" href="data:image/png;base64,iVBORw0KGgo="/>'
    )
    drawing = svg(tmp_path, body)
    assert [p.name for p in drawing.paths] == ["seen", "outlined"]
    reasons = {s.name: s.reason for s in drawing.skipped}
    assert set(reasons) == {"clear", "in-clear-group", "hidden", "unpainted", "label", "photo"}
    assert "Trace Bitmap" in reasons["photo"]
    assert "invisible" in reasons["hidden"] and "convert it to paths" in reasons["label"]


def test_dxf_blocks_are_expanded_with_scale_rotation_and_nesting(tmp_path):
    import ezdxf

    doc = ezdxf.new()
    doc.header["$INSUNITS"] = 4
    hole = doc.blocks.new("HOLE")
    hole.add_circle((0, 0), 5)
    boss = doc.blocks.new("BOSS")  # a block holding a block, and an open slot made of a line and a bulge
    boss.add_blockref("HOLE", (10, 0))
    boss.add_lwpolyline([(0, 0, 0, 0, 1), (20, 0)], format="xyseb")  # bulge 1: a half circle of radius 10
    msp = doc.modelspace()
    msp.add_blockref("HOLE", (50, 50), dxfattribs={"layer": "fiber"})
    msp.add_blockref("HOLE", (100, 50), dxfattribs={"layer": "fiber", "xscale": 2, "yscale": 2})
    msp.add_blockref("BOSS", (50, 120), dxfattribs={"layer": "fiber", "rotation": 90})
    msp.add_text("note", dxfattribs={"layer": "notes"})
    msp.add_point((5, 5))
    msp.add_ellipse((150, 150), major_axis=(0, 20), ratio=0.5, dxfattribs={"layer": "ellipse"})  # upright
    msp.add_spline([(0, 0), (30, 20), (60, 0), (90, 20)], dxfattribs={"layer": "spline"})
    doc.saveas(tmp_path / "blocks.dxf")
    drawing = load_drawing(tmp_path / "blocks.dxf")
    by_layer = {}
    for p in drawing.paths:
        by_layer.setdefault(p.layers[0], []).append(p)
    circles = sorted((p for p in by_layer["fiber"] if p.closed), key=lambda p: p.length)
    assert [p.length / (2 * np.pi) for p in circles] == pytest.approx([5.0, 5.0, 10.0], rel=1e-2)
    centres = sorted(tuple(np.round(p.points[:-1].mean(axis=0), 3)) for p in circles)
    assert centres == [(50.0, 50.0), (50.0, 130.0), (100.0, 50.0)]  # the nested hole rotated 90 degrees about (50, 120)
    (slot,) = [p for p in by_layer["fiber"] if not p.closed]
    assert slot.length == pytest.approx(10 * np.pi, rel=3e-3)  # the bulge's half circle
    assert np.abs(slot.points[:, 0] - 50).max() == pytest.approx(10, abs=1e-3)  # rotated: the arc swings in x
    (ellipse,) = by_layer["ellipse"]
    h = (20 - 10) ** 2 / (20 + 10) ** 2  # Ramanujan's perimeter of the 20 x 10 mm semi-axes
    assert ellipse.length == pytest.approx(np.pi * 30 * (1 + 3 * h / (10 + np.sqrt(4 - 3 * h))), rel=1e-3)
    assert np.ptp(ellipse.points, axis=0) == pytest.approx([20, 40], abs=1e-3)
    (spline,) = by_layer["spline"]
    assert spline.points[0] == pytest.approx([0, 0]) and spline.points[-1] == pytest.approx([90, 20])
    assert [(s.kind, s.reason) for s in drawing.skipped] == [
        ("text", "text: convert it to paths (Inkscape: Path > Object to Path)"),
        ("point", "a POINT entity is not a curve"),
    ]


def test_an_entity_larger_than_the_bed_is_refused_before_sampling(tmp_path):
    import ezdxf

    doc = ezdxf.new()
    doc.header["$INSUNITS"] = 4
    msp = doc.modelspace()
    msp.add_arc((0, 0), 1e14, 0, 90)
    msp.add_ellipse((50, 50), major_axis=(30, 0), ratio=0.0)
    doc.saveas(tmp_path / "huge.dxf")
    t0 = time.perf_counter()
    drawing = load_drawing(tmp_path / "huge.dxf", max_extent_mm=220)
    assert time.perf_counter() - t0 < 5  # flattening the arc to 0.05 mm would take minutes and gigabytes
    assert drawing.paths == []
    reasons = [s.reason for s in drawing.skipped]
    assert "larger than the bed" in reasons[0] and "degenerate ellipse" in reasons[1]


def test_chaining_joins_shuffled_reversed_segments_into_their_loops():
    rng = np.random.default_rng(0)
    pieces = []
    for loop in range(5):
        t = np.linspace(0, 2 * np.pi, 401)
        ring = np.stack([30 * np.cos(t) + 100 * loop, 30 * np.sin(t)], axis=1)
        for k in range(400):
            segment = ring[k : k + 2]
            pieces.append((f"{loop}-{k}", "0", segment[::-1] if rng.random() < 0.5 else segment))
    pieces.append(("open", "0", np.array([[0.0, 100.0], [50.0, 100.0]])))
    order = rng.permutation(len(pieces))
    paths = chain([pieces[i] for i in order])
    assert len(paths) == 6
    loops = [p for p in paths if p.closed]
    assert len(loops) == 5
    assert all(p.length == pytest.approx(2 * np.pi * 30, rel=1e-4) and len(p.points) == 401 for p in loops)


def test_crossings_between_paths_are_found():
    line = np.array([[0.0, 0.0], [10.0, 10.0]])
    across = np.array([[0.0, 10.0], [10.0, 0.0]])
    apart = np.array([[20.0, 0.0], [30.0, 0.0]])
    assert crossings([line, across, apart]) == [(0, 1)]


def test_an_svg_shape_larger_than_the_bed_is_skipped_before_sampling(tmp_path):
    t0 = time.perf_counter()
    drawing = load_drawing(_write(tmp_path, '<circle id="huge" cx="0" cy="0" r="1e13"/>'), max_extent_mm=220)
    assert time.perf_counter() - t0 < 5
    (skipped,) = drawing.skipped
    assert drawing.paths == [] and skipped.name == "huge" and "larger than the bed" in skipped.reason


def _write(tmp_path, body):
    path = tmp_path / "big.svg"
    path.write_text(HEAD + body + "</svg>")
    return path


def test_the_svg_icons_matplotlib_ships_are_read_and_one_is_planned(tmp_path):
    import matplotlib

    from amorsyn.applications.printing.job import plan_job

    icons = sorted((Path(matplotlib.get_data_path()) / "images").glob("*.svg"))
    assert len(icons) >= 10
    for icon in icons:  # real files written by drawing tools: each read, nothing fails
        drawing = load_drawing(icon)
        assert drawing.paths or drawing.skipped, icon.name
        assert all(s.reason for s in drawing.skipped)
        assert all(np.isfinite(p.points).all() and len(p.points) >= 2 for p in drawing.paths)
    hand = Path(matplotlib.get_data_path()) / "images" / "hand.svg"
    summary = plan_job(hand, tmp_path / "hand", figures=False)
    assert summary["job"]["n_paths"] + len(summary["skipped"]) == len(load_drawing(hand).paths)
    assert summary["job"]["n_paths"] >= 1


def test_a_closed_outline_enclosing_no_area_is_refused():
    from amorsyn.applications.printing.checks import path_problem
    from amorsyn.applications.printing.profiles import load_profile
    from amorsyn.problems.extruder_path.materials import load_material

    t = np.linspace(0, 2 * np.pi, 200)
    sliver = np.stack([100 + 40 * np.cos(t), 100 + 4e-6 * np.sin(t)], axis=1)  # ratio 1e-7: distinct points
    sliver[-1] = sliver[0]
    params, profile = load_material("carbon-fiber"), load_profile("generic-marlin")
    assert "encloses no area" in path_problem(sliver, True, params, profile)
    assert path_problem(sliver * [1, 1e5] - [0, 1e7], True, params, profile) is None  # the same ellipse, ratio 0.01


def test_strict_refuses_a_contour_larger_than_the_bed_but_not_text(tmp_path):
    from amorsyn.applications.printing.job import plan_job

    body = '<path id="ok" d="M 20 20 H 120"/><text id="t" x="5" y="5">note</text>'
    plan_job(_write(tmp_path, body), tmp_path / "text", strict=True, figures=False)  # text is not a contour
    with pytest.raises(ValueError, match=r"shape 'huge': spans .* larger than the bed .*--strict"):
        plan_job(_write(tmp_path, body + '<circle id="huge" r="1e6"/>'), tmp_path / "big", strict=True)
    assert not (tmp_path / "big").exists()
