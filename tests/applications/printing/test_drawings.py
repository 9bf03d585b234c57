"""Drawings of ``amorsyn plan --printer``: SVG physical units, transforms, ids and layers; DXF entities and chains."""

import math

import ezdxf
import numpy as np
import pytest

from amorsyn.applications.printing.drawings import read_drawing, select_paths
from amorsyn.applications.printing.targets import read_target

SVG_HEAD = '<svg xmlns="http://www.w3.org/2000/svg" xmlns:inkscape="http://www.inkscape.org/namespaces/inkscape"'


def length(points):
    return float(np.hypot(*np.diff(points, axis=0).T).sum())


def write(tmp_path, name, text):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_svg_width_without_unit_and_viewbox_give_the_physical_size(tmp_path):
    # 200 px over 2 user units: 100 px per unit, 1 px = 1/96 in; a 4.13-unit path is 109.3 mm
    svg = write(
        tmp_path,
        "a.svg",
        f'{SVG_HEAD} width="200" height="200" viewBox="0 0 2 2"><path id="p" d="M 0 0 H 2 V 2 H 1.87"/></svg>',
    )
    (path,) = read_drawing(svg)
    expected = 4.13 * 100 * 25.4 / 96
    assert length(path.points) == pytest.approx(expected, rel=1e-5)
    assert 109 < expected < 109.5
    np.testing.assert_allclose(path.points[0], [0.0, 200 * 25.4 / 96], rtol=1e-5)  # y up from the page's foot
    # the legacy one-target reader sees the same size, in the unit asked for
    assert length(read_target(svg, "cm")) == pytest.approx(expected / 10, rel=1e-5)


def test_svg_nested_transforms_shapes_subpaths_and_layers(tmp_path):
    svg = write(
        tmp_path,
        "b.svg",
        f'{SVG_HEAD} width="100mm" height="50mm" viewBox="0 0 200 100">'
        '<g id="fiber" inkscape:groupmode="layer" inkscape:label="Fiber" transform="translate(20 0)">'
        '<g transform="scale(2)"><rect id="box" x="0" y="0" width="10" height="5"/></g>'
        '<circle id="ring" cx="100" cy="50" r="20"/>'
        '<path id="two" d="M 0 90 L 40 90 M 60 90 Q 80 70 100 90"/></g>'
        '<polyline id="note" points="0,0 10,0"/><text>not a path</text></svg>',
    )
    paths = read_drawing(svg)
    names = [p.name for p in paths]
    assert names == ["box", "ring", "two", "two.2", "note"]
    box, ring, two, curve, note = paths
    assert box.closed and ring.closed and not two.closed
    assert length(box.points) == pytest.approx(2 * (20 + 10) / 2)  # user unit = 0.5 mm, scale 2
    np.testing.assert_allclose(box.points.min(axis=0), [10.0, 50 - 5.0])
    assert length(ring.points) == pytest.approx(2 * math.pi * 10, rel=1e-3)  # r 20 units = 10 mm
    assert ring.layers == ("fiber", "Fiber") and note.layers == ()
    np.testing.assert_allclose(two.points, [[10, 5], [30, 5]])
    t = np.linspace(0, 1, 20001)[:, None]  # the quadratic Bezier in mm, densely
    bezier = (1 - t) ** 2 * [40, 5] + 2 * t * (1 - t) * [50, 15] + t**2 * [60, 5]
    assert length(curve.points) == pytest.approx(length(bezier), rel=1e-3)
    assert np.abs(curve.points[[0, -1]] - [[40, 5], [60, 5]]).max() < 1e-9
    assert [p.name for p in select_paths(paths, None, ["Fiber"])] == names[:4]
    assert [p.name for p in select_paths(paths, ["note", "ring"], None)] == ["ring", "note"]
    with pytest.raises(ValueError, match="no layer 'walls'"):
        select_paths(paths, None, ["walls"])
    with pytest.raises(ValueError, match="no path id 'nope'"):
        select_paths(paths, ["nope"], None)


def test_svg_without_a_size_reads_user_units_as_the_unit_given(tmp_path):
    svg = write(tmp_path, "c.svg", f'{SVG_HEAD}><path id="p" d="M 0 0 L 3 4"/></svg>')
    (path,) = read_drawing(svg, units="cm")
    assert length(path.points) == pytest.approx(50.0)
    np.testing.assert_allclose(path.points[-1], [30.0, -40.0])  # y negated: no page to measure from


def test_dxf_entities_chains_and_units(tmp_path):
    doc = ezdxf.new()
    doc.header["$INSUNITS"] = 5  # centimetres
    msp = doc.modelspace()
    msp.add_lwpolyline([(0, 0), (4, 0), (4, 3), (0, 3)], close=True, dxfattribs={"layer": "fiber"})
    # an open chain drawn as separate entities, one of them backwards: line, arc, line
    msp.add_line((10, 0), (12, 0), dxfattribs={"layer": "fiber"})
    msp.add_arc((12, 1), 1, 270, 90, dxfattribs={"layer": "fiber"})  # from (12, 0) round to (12, 2)
    msp.add_line((10, 2), (12, 2), dxfattribs={"layer": "fiber"})
    msp.add_spline(fit_points=[(0, 10), (2, 11), (4, 10), (6, 11)], dxfattribs={"layer": "ribs"})
    msp.add_line((20, 0), (22, 0), dxfattribs={"layer": "other"})  # meets nothing of its layer
    doc.saveas(tmp_path / "part.dxf")
    paths = read_drawing(tmp_path / "part.dxf")
    assert len(paths) == 4
    box, chain, spline, lone = paths
    assert box.closed and box.layers == ("fiber",)
    assert length(box.points) == pytest.approx(140.0)  # 14 cm of outline, in mm
    assert not chain.closed
    assert length(chain.points) == pytest.approx(20 + 10 * math.pi + 20, rel=1e-3)
    ends = sorted(map(tuple, np.round(chain.points[[0, -1]], 6)))
    assert ends == [(100.0, 0.0), (100.0, 20.0)]
    assert spline.layers == ("ribs",) and 60 < length(spline.points) < 90
    assert length(lone.points) == pytest.approx(20.0)
    assert [p.name for p in select_paths(paths, None, ["ribs"])] == [spline.name]


@pytest.mark.parametrize(
    "name, text, message",
    [
        ("broken.svg", "<svg><path d=", "cannot read SVG"),
        ("empty.svg", f"{SVG_HEAD}><text>hi</text></svg>", "contains no path"),
        ("bad.dxf", "0\nSECTION\n2\nNONSENSE\n", "cannot read DXF"),
    ],
)
def test_unreadable_drawings_get_one_line_errors(tmp_path, name, text, message):
    with pytest.raises(ValueError, match=message) as info:
        read_drawing(write(tmp_path, name, text))
    assert "\n" not in str(info.value)


def test_an_entity_expansion_bomb_is_refused(tmp_path):
    entities = ['<!ENTITY e0 "lollollollollollollollollollol">'] + [
        f'<!ENTITY e{k} "{f"&e{k - 1};" * 10}">' for k in range(1, 10)
    ]
    bomb = (
        f'<?xml version="1.0"?><!DOCTYPE svg [{"".join(entities)}]>{SVG_HEAD}><path id="&e9;" d="M 0 0 L 100 0"/></svg>'
    )
    with pytest.raises(ValueError, match="cannot read SVG .*amplification") as info:
        read_drawing(write(tmp_path, "bomb.svg", bomb))
    assert "\n" not in str(info.value)


def test_missing_drawing_and_bad_units(tmp_path):
    with pytest.raises(ValueError, match="does not exist"):
        read_drawing(tmp_path / "nope.svg")
    with pytest.raises(ValueError, match="units"):
        read_drawing(tmp_path / "nope.svg", units="furlong")
