"""``amorsyn plan DRAWING --printer``: a whole drawing planned into one program, read back by a G-code parser."""

import json
import re
from pathlib import Path

import numpy as np
import pytest
from gcodeparser import parse_gcode_lines

from amorsyn.applications.printing.gcode import job_gcode
from amorsyn.applications.printing.job import plan_job
from amorsyn.applications.printing.profiles import load_profile, shipped_profiles
from amorsyn.cli import main
from amorsyn.problems.extruder_path.problem import ExtruderPath

BRACKET = Path(__file__).parents[3] / "examples" / "bracket.svg"
FIBER_PATHS = ["outline", "hole-left", "hole-right", "rib-upper", "rib-lower", "web"]
SVG_HEAD = '<svg xmlns="http://www.w3.org/2000/svg" width="200mm" height="200mm" viewBox="0 0 200 200">'


def read_program(text, profile):
    """The program as the printer runs it: per printed path its G1 points, the feed, and where the cut is."""
    cut_command = next(parse_gcode_lines(profile.cut_gcode)).command
    axis = profile.feed_axis.upper()
    x = y = z = None
    feed_position = 0.0
    paths, current, travel = [], None, []
    for line in parse_gcode_lines(text):
        command, params = line.command, line.params
        if command == ("G", 92) and axis in params:
            feed_position = float(params[axis])
        elif command in (("G", 0), ("G", 1)):
            nx, ny = params.get("X", x), params.get("Y", y)
            z = params.get("Z", z)
            if command == ("G", 0):
                if current is not None:
                    paths.append(current)
                    current = None
                if (nx, ny) != (x, y):
                    travel.append((nx, ny, z))
            else:
                assert z == pytest.approx(profile.print_height), "fiber is laid at the print height"
                if current is None:
                    current = {"points": [(x, y)], "feed": 0.0, "cut_after": None}
                current["points"].append((nx, ny))
                value = float(params[axis])
                if profile.feed_mode == "absolute":
                    current["feed"] += value - feed_position
                    feed_position = value
                else:
                    current["feed"] += value
            x, y = nx, ny
        elif command == cut_command and current is not None and current["cut_after"] is None:
            current["cut_after"] = len(current["points"])
    if current is not None:
        paths.append(current)
    return paths, travel


def check_program(text, profile, planned):
    """The parser's checks: moves follow ``planned`` (mm), the cut at the cutter offset, on the bed, feed = length."""
    paths, travel = read_program(text, profile)
    assert len(paths) == len(planned)
    bed = np.asarray(profile.bed)
    for x, y, z in travel:
        assert z == pytest.approx(profile.travel_height), "travel at the travel height"
        assert 0 <= x <= bed[0] and 0 <= y <= bed[1]
    for path, expected in zip(paths, planned, strict=True):
        points = np.asarray(path["points"], dtype=float)
        assert ((points >= 0) & (points <= bed)).all(), "no move leaves the bed"
        steps = np.hypot(*np.diff(points, axis=0).T)
        length = steps.sum()
        expected = np.asarray(expected) / profile.mm_per_unit
        expected_length = np.hypot(*np.diff(expected, axis=0).T).sum()
        assert length == pytest.approx(expected_length, abs=1e-3)
        assert path["feed"] == pytest.approx(profile.feed_ratio * expected_length, rel=1e-4, abs=1e-3)
        assert path["cut_after"] is not None, "every path is cut"
        remaining = steps[path["cut_after"] - 1 :].sum()
        assert remaining == pytest.approx(profile.cutter_offset, abs=2e-3)
        # the moves visit the planned points in order; the one extra point (the cut) lies on the path
        extra = len(points) - len(expected)
        assert extra == (1 if 0 < profile.cutter_offset else 0) or extra == 0
        if extra:
            cut = path["cut_after"] - 1
            np.testing.assert_allclose(np.delete(points, cut, axis=0), expected, atol=1e-4)
            a, b, c = points[cut - 1], points[cut], points[cut + 1]
            assert np.hypot(*(b - a)) + np.hypot(*(c - b)) == pytest.approx(np.hypot(*(c - a)), abs=1e-3)
        else:
            np.testing.assert_allclose(points, expected, atol=1e-4)


@pytest.fixture(scope="module")
def bracket_job(tmp_path_factory):
    out = tmp_path_factory.mktemp("job") / "bracket"
    summary = plan_job(BRACKET, out, printer="cutter-mcode-axis", layers=["fiber"], origin=(60.0, 80.0))
    return out, summary


def planned_paths(out, summary):
    return [np.loadtxt(out / e["dir"] / "extruder_path.csv", delimiter=",", skiprows=1) for e in summary["paths"]]


def test_the_shipped_bracket_plans_into_one_program(bracket_job):
    out, summary = bracket_job
    assert json.loads((out / "plan.json").read_text()) == summary
    job = summary["job"]
    assert job["n_paths"] == 6 and sorted(job["order"]) == sorted(FIBER_PATHS)
    assert job["travel_length"] < job["travel_length_drawing_order"]
    for name in ("job.gcode", "preview.png", "paths.png"):
        assert (out / name).stat().st_size > 0
    for entry in summary["paths"]:
        for name in ("extruder_path.csv", "fiber_planned.csv", "fiber_unplanned.csv"):
            assert (out / entry["dir"] / name).stat().st_size > 0
        assert 0 <= entry["chamfer_planned"] < entry["chamfer_unplanned"] + 1.0
    by_name = {e["name"]: e for e in summary["paths"]}
    assert by_name["outline"]["closed"] and not by_name["web"]["closed"]
    assert by_name["outline"]["target_length"] == pytest.approx(2 * (110 + 70) - 8 * 8 + 2 * np.pi * 8, rel=1e-3)
    check_program((out / "job.gcode").read_text(), load_profile("cutter-mcode-axis"), planned_paths(out, summary))


@pytest.mark.parametrize("name", shipped_profiles())
def test_every_shipped_profile_writes_a_program_the_parser_accepts(bracket_job, name):
    out, summary = bracket_job
    profile = load_profile(name)
    planned = planned_paths(out, summary)
    text = job_gcode(list(zip(job_names(summary), planned, strict=True)), profile)
    check_program(text, profile, planned)


def job_names(summary):
    return [e["name"] for e in summary["paths"]]


def test_inch_profiles_write_inches(bracket_job, tmp_path):
    out, summary = bracket_job
    source = (load_profile.__globals__["PROFILE_DIR"] / "servo-cut-e.toml").read_text()
    path = tmp_path / "inch.toml"
    inches = {'units = "mm"': 'units = "in"', "bed = [235.0, 235.0]": "bed = [9.25, 9.25]", "= 12.0": "= 0.5"}
    for old, new in inches.items():
        source = source.replace(old, new)
    path.write_text(source)
    profile = load_profile(path)
    text = job_gcode(list(zip(job_names(summary), planned_paths(out, summary), strict=True)), profile)
    assert "G20" in text
    check_program(text, profile, planned_paths(out, summary))


def svg(tmp_path, body, name="d.svg"):
    path = tmp_path / name
    path.write_text(SVG_HEAD + body + "</svg>")
    return path


BAD_DRAWINGS = {
    "no path": ("<text>hi</text>", "contains no path"),
    "one point": ('<path id="dot" d="M 10 10 L 10 10"/>', "path 'dot' .*fewer than 2 distinct"),
    "a bare move": ('<path id="move" d="M 10 10"/>', "path 'move' .*fewer than 2 distinct"),
    "too long": ('<path id="long" d="M 10 10 H 190 V 190 H 10 V 20"/>', "path 'long' .*more than the 435 mm"),
    "outside the bed": ('<path id="far" d="M 150 100 H 250"/>', "path 'far' .*outside the 2.. x 2.. mm bed"),
    "too short": ('<path id="stub" d="M 10 10 H 25"/>', "path 'stub' .*shorter"),
    "shorter than the printer lays": ('<path id="s" d="M 10 10 H 45"/>', "path 's' .*shorter than the 40 mm printer"),
    "crossing": ('<path id="x" d="M 10 10 L 80 80 L 80 10 L 10 80"/>', "path 'x' .*crosses or touches itself"),
}


@pytest.mark.parametrize("case", list(BAD_DRAWINGS))
def test_bad_drawings_are_one_line_errors_and_write_nothing(tmp_path, capsys, case):
    body, message = BAD_DRAWINGS[case]
    # a good path first: the bad one must stop the whole job
    drawing = svg(tmp_path, ("" if case == "no path" else '<path id="ok" d="M 20 150 H 120"/>') + body)
    printer = "cutter-mcode-axis" if "printer" in case else "generic-marlin"
    code = main(["plan", str(drawing), "--printer", printer, "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err.strip()
    assert code == 2 and err.startswith("amorsyn plan: error: ") and "\n" not in err
    assert re.search(message, err), err
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize(
    "name, content, message",
    [
        ("broken.svg", "<svg><path d=", "cannot read SVG"),
        ("nan.csv", "x,y\n0,0\nnan,5\n100,0\n", "NaN"),
        (
            "bomb.svg",
            '<?xml version="1.0"?><!DOCTYPE svg [<!ENTITY a "aaaaaaaaaa">'
            + "".join(f'<!ENTITY {c} "{f"&{p};" * 10}">' for p, c in zip("abcdefgh", "bcdefghi", strict=True))
            + ']><svg xmlns="http://www.w3.org/2000/svg"><path id="&i;" d="M 0 0 H 100"/></svg>',
            "amplification",
        ),
    ],
)
def test_unreadable_drawings_are_one_line_errors(tmp_path, capsys, name, content, message):
    (tmp_path / name).write_text(content)
    code = main(["plan", str(tmp_path / name), "--printer", "generic-marlin", "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err.strip()
    assert code == 2 and message in err and "\n" not in err
    assert not (tmp_path / "out").exists()


def test_unknown_printer_profile_is_a_one_line_error(tmp_path, capsys):
    code = main(["plan", str(BRACKET), "--printer", "no-such-printer", "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err.strip()
    assert code == 2 and "unknown printer profile 'no-such-printer'" in err
    assert not (tmp_path / "out").exists()


def test_a_planned_path_off_the_bed_is_refused(tmp_path):
    # the target fits, but the planned extruder path swings wider than the 1 mm margin left
    drawing = svg(tmp_path, '<rect id="edge" x="1" y="1" width="100" height="60"/>')
    with pytest.raises(ValueError, match="planned extruder path of path 'edge'.*outside the"):
        plan_job(drawing, tmp_path / "out", printer="generic-marlin")
    assert not (tmp_path / "out").exists()


def test_a_simulator_failure_names_the_path_and_its_cause(tmp_path, monkeypatch):
    def fail(self, paths, strict=False):
        raise RuntimeError("the fiber's link 12 left the bed")

    monkeypatch.setattr(ExtruderPath, "lay", fail)
    drawing = svg(tmp_path, '<path id="ok" d="M 20 150 H 120"/><path id="rib" d="M 20 50 Q 70 90 120 50"/>')
    with pytest.raises(ValueError) as info:
        plan_job(drawing, tmp_path / "out", printer="generic-marlin", path_ids=["rib"])
    message = str(info.value)
    assert "path 'rib'" in message and "link 12 left the bed" in message and "planned" in message
    assert "scale" in message and "\n" not in message
    assert not (tmp_path / "out").exists()


def test_a_dxf_through_the_command_line_with_a_layer(tmp_path, capsys):
    import ezdxf

    doc = ezdxf.new()
    doc.header["$INSUNITS"] = 4  # millimetres
    msp = doc.modelspace()
    msp.add_lwpolyline([(40, 40), (100, 40), (100, 80), (40, 80)], close=True, dxfattribs={"layer": "fiber"})
    msp.add_line((40, 120), (80, 120), dxfattribs={"layer": "fiber"})  # a line and an arc: one chain
    msp.add_arc((80, 140), 20, 270, 90, dxfattribs={"layer": "fiber"})
    msp.add_line((0, 0), (200, 0), dxfattribs={"layer": "frame"})
    doc.saveas(tmp_path / "part.dxf")
    out = tmp_path / "out"
    code = main(["plan", str(tmp_path / "part.dxf"), "--layer", "fiber", "--printer", "servo-cut-e", "--out", str(out)])
    assert code == 0, capsys.readouterr().err
    job = json.loads(capsys.readouterr().out)
    assert job["n_paths"] == 2 and job["printer"] == "servo-cut-e"
    summary = json.loads((out / "plan.json").read_text())
    lengths = sorted(e["target_length"] for e in summary["paths"])
    assert lengths == pytest.approx(sorted([200.0, 40 + 20 * np.pi]), rel=1e-3)
    check_program((out / "job.gcode").read_text(), load_profile("servo-cut-e"), planned_paths(out, summary))


def test_feed_rate_belongs_to_the_profile(tmp_path, capsys):
    code = main(
        ["plan", str(BRACKET), "--printer", "generic-marlin", "--feed-rate", "500", "--out", str(tmp_path / "o")]
    )
    assert code == 2 and "print_speed" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()
