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
from amorsyn.cli.main import main
from amorsyn.problems.extruder_path.problem import ExtruderPath

BRACKET = Path(__file__).parents[3] / "examples" / "bracket.svg"
FIBER_PATHS = ["outline", "hole-left", "hole-right", "rib-upper", "rib-lower", "web"]
SVG_HEAD = '<svg xmlns="http://www.w3.org/2000/svg" width="200mm" height="200mm" viewBox="0 0 200 200">'


def read_program(text, profile):
    """The program as the printer runs it: per printed path its G1 points, the feed while laying
    (before the cut and after it), the re-feed before it, and where the cut is."""
    parsed = list(parse_gcode_lines(profile.cut_gcode))
    if parsed:
        cut_command = parsed[0].command
    else:  # a Klipper macro (CUT), which a G-code parser does not know: seen as an unused M-code
        cut_command, macro = ("M", 9999), profile.cut_gcode.strip()
        text = "\n".join("M9999" if line.strip() == macro else line for line in text.splitlines())
    axis = profile.feed_axis.upper()
    x = y = z = None
    feed_position = 0.0
    paths, current, travel, refeed = [], None, [], 0.0
    for line in parse_gcode_lines(text):
        command, params = line.command, line.params
        if command == ("G", 92) and axis in params:
            feed_position = float(params[axis])
        elif command == ("G", 1) and "X" not in params and "Y" not in params and axis in params:
            value = float(params[axis])  # a feed-only move: the re-feed before a path
            refeed += value - feed_position if profile.feed_mode == "absolute" else value
            feed_position = value if profile.feed_mode == "absolute" else feed_position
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
                    current = {"points": [(x, y)], "feed": 0.0, "feed_after_cut": 0.0, "cut_after": None, "feeds": []}
                    current["refeed"], refeed = refeed, 0.0
                current["points"].append((nx, ny))
                value = float(params[axis])
                if profile.feed_mode == "absolute":
                    value, feed_position = value - feed_position, value
                current["feed_after_cut" if current["cut_after"] is not None else "feed"] += value
                current["feeds"].append(value)
            x, y = nx, ny
        elif command == cut_command and current is not None and current["cut_after"] is None:
            current["cut_after"] = len(current["points"])
    if current is not None:
        paths.append(current)
    return paths, travel


def fiber_out(design):
    """The fiber (mm) out of the nozzle at each point of a planned path (mm), the simulator laying it again."""
    from amorsyn.applications.printing.plan import lay_paths

    ((_, out),) = lay_paths(ExtruderPath(n_points=146), [(np.asarray(design) - design[0]) * 0.01], ["the path"])
    return out / 0.01


def check_program(text, profile, planned, fiber=None):
    """The parser's checks: moves follow ``planned`` (mm) and stay on the bed, each path is cut.

    Without ``fiber`` (per path, the fiber out of the nozzle at each planned point, mm): the feed
    is ``feed_ratio`` times the nozzle's travel, the cut when ``cutter_offset`` of path is left.
    With it: each move feeds ``feed_ratio`` times the fiber out of the nozzle during it, the cut
    comes when ``cutter_offset`` of fiber is left to go out, nothing is fed after it, and an
    upstream cutter's offset is re-fed before every later path."""
    paths, travel = read_program(text, profile)
    assert len(paths) == len(planned)
    bed = np.asarray(profile.bed)
    ratio, offset = profile.feed_ratio, profile.cutter_offset
    for x, y, z in travel:
        assert z == pytest.approx(profile.travel_height), "travel at the travel height"
        assert 0 <= x <= bed[0] and 0 <= y <= bed[1]
    for k, (path, expected) in enumerate(zip(paths, planned, strict=True)):
        points = np.asarray(path["points"], dtype=float)
        assert ((points >= 0) & (points <= bed)).all(), "no move leaves the bed"
        steps = np.hypot(*np.diff(points, axis=0).T)
        expected = np.asarray(expected) / profile.mm_per_unit
        assert steps.sum() == pytest.approx(np.hypot(*np.diff(expected, axis=0).T).sum(), abs=1e-3)
        assert path["cut_after"] is not None, "every path is cut"
        # the moves visit the planned points in order; the one extra point (the cut) lies on the path
        extra = len(points) - len(expected)
        assert extra == (1 if 0 < offset else 0) or extra == 0
        cut = path["cut_after"] - 1
        if extra:
            np.testing.assert_allclose(np.delete(points, cut, axis=0), expected, atol=1e-4)
            a, b, c = points[cut - 1], points[cut], points[cut + 1]
            assert np.hypot(*(b - a)) + np.hypot(*(c - b)) == pytest.approx(np.hypot(*(c - a)), abs=1e-3)
        else:
            np.testing.assert_allclose(points, expected, atol=1e-4)
        if fiber is None:
            assert path["refeed"] == 0.0
            assert path["feed"] + path["feed_after_cut"] == pytest.approx(ratio * steps.sum(), rel=1e-4, abs=1e-3)
            assert steps[cut:].sum() == pytest.approx(offset, abs=2e-3)
            continue
        out = np.asarray(fiber[k], dtype=float) / profile.mm_per_unit
        if extra:  # the fiber out at the cut point, by where it splits its move
            f = np.hypot(*(points[cut] - points[cut - 1])) / np.hypot(*(points[cut + 1] - points[cut - 1]))
            out = np.insert(out, cut, out[cut - 1] + f * (out[cut] - out[cut - 1]))
        feeds = np.asarray(path["feeds"])
        np.testing.assert_allclose(feeds[:cut], ratio * np.diff(out)[:cut], atol=1e-4)
        assert path["feed_after_cut"] == 0.0, "nothing is fed after the cut"
        assert out[-1] - out[cut if extra else -1] == pytest.approx(offset if extra else 0.0, abs=2e-3)
        assert path["refeed"] == pytest.approx(ratio * offset if offset and k else 0.0)
        assert path["feed"] + path["refeed"] + (0 if k else ratio * offset) == pytest.approx(ratio * out[-1], abs=1e-3)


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
    fiber = [fiber_out(design) for design in planned_paths(out, summary)]
    check_program(
        (out / "job.gcode").read_text(), load_profile("cutter-mcode-axis"), planned_paths(out, summary), fiber
    )


def motion_seconds(text, travel_height):
    """Seconds of the job's moves (first travel to the last lift) at their programmed speeds, replayed."""
    lines = text.splitlines()
    first = next(i for i, line in enumerate(lines) if line.startswith("; path 1:"))
    last = max(i for i, line in enumerate(lines) if line.startswith(f"G0 Z{travel_height:.4f}"))
    position, feed, seconds = {"X": 0.0, "Y": 0.0, "Z": None}, None, 0.0
    for line in parse_gcode_lines("\n".join(lines[first : last + 1])):
        if line.command not in (("G", 0), ("G", 1)):
            continue
        feed = line.params.get("F", feed)
        moved = [line.params[k] - position[k] for k in "XYZ" if k in line.params and position[k] is not None]
        if not moved and "X" not in line.params and "Y" not in line.params and "Z" not in line.params:
            moved = [v for k, v in line.params.items() if k not in "XYZF"]  # the re-feed: the feed axis alone
        seconds += float(np.sqrt(np.sum(np.square(moved)))) / feed * 60
        position.update({k: line.params[k] for k in "XYZ" if k in line.params})
    return seconds


@pytest.mark.parametrize("name", ["generic-marlin", "klipper-cut"])
def test_the_feed_follows_the_fiber_laid_and_the_header_tells_time_and_fiber(tmp_path, name):
    out = tmp_path / name
    summary = plan_job(BRACKET, out, printer=name, layers=["fiber"], figures=False)
    profile = load_profile(name)
    text = (out / "job.gcode").read_text()
    fiber = [fiber_out(design) for design in planned_paths(out, summary)]
    nozzle = [e["extruder_path_length"] for e in summary["paths"]]
    assert max(abs(f[-1] - n) for f, n in zip(fiber, nozzle, strict=True)) > 2  # the fiber is not the nozzle's travel
    check_program(text, profile, planned_paths(out, summary), fiber)
    job = summary["job"]
    assert [e["fiber_length_out"] for e in summary["paths"]] == pytest.approx([f[-1] for f in fiber], abs=1e-6)
    assert job["fiber_length_out"] == pytest.approx(sum(f[-1] for f in fiber), rel=1e-6)
    assert job["fiber_length_laid"] == pytest.approx(sum(e["fiber_length_planned"] for e in summary["paths"]))
    assert job["estimated_seconds"] == pytest.approx(motion_seconds(text, profile.travel_height), rel=1e-6)
    assert f"fiber out of the nozzle {job['fiber_length_out']:.1f} mm" in text
    assert f"estimated time {job['estimated_seconds'] / 60:.2f} min" in text
    assert all(f"; requires: {line}" in text for line in profile.requires)
    heating = [line.split(" ;")[0] for line in text.splitlines() if line.startswith(("M104", "M109", "M140", "M190"))]
    t_nozzle, t_bed = f"{profile.nozzle_temperature:g}", f"{profile.bed_temperature:g}"
    assert heating[:4] == [f"M140 S{t_bed}", f"M104 S{t_nozzle}", f"M190 S{t_bed}", f"M109 S{t_nozzle}"]
    first_e = next(i for i, line in enumerate(text.splitlines()) if line.startswith("G1 ") and " E" in line)
    assert text.splitlines().index(f"M109 S{t_nozzle} ; wait for the nozzle") < first_e
    if profile.macros:
        assert (out / "macros.txt").read_text().strip() == profile.macros.strip()
    else:
        assert not (out / "macros.txt").exists()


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
    inches |= {"print_speed = 240.0": "print_speed = 9.45", "travel_speed = 3600.0": "travel_speed = 141.7"}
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


BAD_CONTOURS = {
    "one point": ('<path id="dot" d="M 10 10 L 10 10"/>', "path 'dot' .*fewer than 2 distinct"),
    "a bare move": ('<path id="move" d="M 10 10"/>', "path 'move' .*fewer than 2 distinct"),
    "too long": ('<path id="long" d="M 10 10 H 190 V 190 H 10 V 20"/>', "path 'long' .*more than the 435 mm"),
    "too short": ('<path id="stub" d="M 10 10 H 25"/>', "path 'stub' .*shorter"),
    "shorter than the printer lays": ('<path id="s" d="M 10 10 H 45"/>', "path 's' .*shorter than the 40 mm printer"),
    "crossing itself": ('<path id="x" d="M 10 10 L 80 80 L 80 10 L 10 80"/>', "path 'x' .*crosses or touches itself"),
    "no area": ('<path id="flat" d="M 10 10 H 80 H 10 Z"/>', "path 'flat' .*"),
}


@pytest.mark.parametrize("case", list(BAD_CONTOURS))
def test_a_bad_contour_is_skipped_with_a_warning_and_strict_makes_it_an_error(tmp_path, capsys, case):
    body, message = BAD_CONTOURS[case]
    drawing = svg(tmp_path, '<path id="ok" d="M 20 150 H 120"/>' + body)
    printer = "cutter-mcode-axis" if "printer" in case else "generic-marlin"
    args = ["plan", str(drawing), "--printer", printer, "--out", str(tmp_path / "out"), "--quiet"]
    assert main(args) == 0
    captured = capsys.readouterr()
    assert captured.out == ""  # --quiet: no summary
    (warning,) = captured.err.strip().splitlines()
    assert warning.startswith("amorsyn plan: warning: ") and re.search(message, warning), warning
    summary = json.loads((tmp_path / "out" / "plan.json").read_text())
    assert summary["job"]["order"] == ["ok"] and summary["job"]["n_skipped"] == 1
    (skipped,) = summary["skipped"]
    assert skipped["name"] == body.split('"')[1] and skipped["reason"] in warning
    assert main(args[:-3] + ["--out", str(tmp_path / "strict"), "--strict"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("amorsyn plan: error: ") and "\n" not in err and re.search(message, err), err
    assert "--strict" in err and not (tmp_path / "strict").exists()


@pytest.mark.parametrize(
    "body, message",
    [
        ("<text>hi</text>", "contains no path to plan: '1' text: convert it to paths"),
        ('<path id="ok" d="M 20 150 H 120"/><path id="far" d="M 150 100 H 250"/>', "spans x .* outside the 220 x 220"),
        ('<path id="stub" d="M 10 10 H 25"/>', "no path of .* can be laid; 'stub': .*shorter"),
    ],
)
def test_drawings_with_nothing_to_lay_or_off_the_bed_are_one_line_errors(tmp_path, capsys, body, message):
    code = main(["plan", str(svg(tmp_path, body)), "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err.strip()
    assert code == 2 and err.startswith("amorsyn plan: error: ") and "\n" not in err
    assert re.search(message, err), err
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize(
    "name, content, message",
    [
        ("broken.svg", "<svg><path d=", "cannot read SVG"),
        ("nan.csv", "x,y\n0,0\nnan,5\n100,0\n", "no path of .* can be laid; '1': the target has NaN"),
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
    assert code == 2 and re.search(message, err) and "\n" not in err
    assert not (tmp_path / "out").exists()


def test_unknown_printer_profile_is_a_one_line_error(tmp_path, capsys):
    code = main(["plan", str(BRACKET), "--printer", "no-such-printer", "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err.strip()
    assert code == 2 and "unknown printer profile 'no-such-printer'" in err
    assert not (tmp_path / "out").exists()


def test_a_planned_path_off_the_bed_is_skipped_and_strict_refuses_it(tmp_path):
    # placed by --origin, the target fits, but the planned extruder path swings wider than the 1 mm margin left
    drawing = svg(tmp_path, '<rect id="edge" x="0" y="0" width="100" height="60"/><path id="ok" d="M 40 50 H 140"/>')
    summary = plan_job(drawing, tmp_path / "out", printer="generic-marlin", origin=(1.0, -139.0))
    assert summary["job"]["order"] == ["ok"]
    (skipped,) = summary["skipped"]
    assert skipped["name"] == "edge" and skipped["stage"] == "plan" and "planned extruder path" in skipped["reason"]
    with pytest.raises(ValueError, match="planned extruder path .*outside the"):
        plan_job(drawing, tmp_path / "strict", printer="generic-marlin", origin=(1.0, -139.0), strict=True)
    assert not (tmp_path / "strict").exists()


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
    fiber = [fiber_out(design) for design in planned_paths(out, summary)]
    check_program((out / "job.gcode").read_text(), load_profile("servo-cut-e"), planned_paths(out, summary), fiber)


def test_feed_rate_overrides_the_profile_and_is_range_checked(tmp_path, capsys):
    out = tmp_path / "o"
    code = main(["plan", str(BRACKET), "--layer", "fiber", "--feed-rate", "500", "--out", str(out), "--quiet"])
    assert code == 0, capsys.readouterr().err
    laying = [line for line in (out / "job.gcode").read_text().splitlines() if line.startswith("G1 X")]
    speeds = {m.group(1) for m in (re.search(r" F(\S+)", line) for line in laying) if m}
    assert speeds == {"500"} and json.loads((out / "plan.json").read_text())["job"]["print_speed"] == 500
    assert main(["plan", str(BRACKET), "--feed-rate", "1e300", "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err.strip()
    assert "--feed-rate" in err and "outside" in err and "\n" not in err and not (tmp_path / "x").exists()


def test_the_comparison_fiber_never_decides(tmp_path, monkeypatch):
    real = ExtruderPath.lay

    def fail_on_a_straight_target(self, paths, strict=False):
        if any(np.abs(np.asarray(p)[:, 1]).max() < 1e-12 for p in paths):  # the unplanned fiber of the line
            raise RuntimeError("the comparison failed")
        return real(self, paths, strict)

    monkeypatch.setattr(ExtruderPath, "lay", fail_on_a_straight_target)
    drawing = svg(tmp_path, '<path id="ok" d="M 20 150 H 120"/><path id="rib" d="M 20 50 Q 70 90 120 50"/>')
    summary = plan_job(drawing, tmp_path / "out", printer="generic-marlin")
    assert sorted(summary["job"]["order"]) == ["ok", "rib"] and not summary["skipped"]
    by_name = {e["name"]: e for e in summary["paths"]}
    assert by_name["ok"]["chamfer_unplanned"] is None and "comparison failed" in by_name["ok"]["unplanned_error"]
    assert by_name["rib"]["chamfer_unplanned"] > 0


def test_a_planned_fiber_the_simulator_cannot_lay_skips_only_its_path(tmp_path, monkeypatch):
    real = ExtruderPath.lay

    def fail_on_the_wave(self, paths, strict=False):
        if any(np.ptp(np.asarray(p)[:, 1]) > 0.25 for p in paths):  # the planned path of the tall wave
            raise RuntimeError("the fiber's link 12 left the bed")
        return real(self, paths, strict)

    monkeypatch.setattr(ExtruderPath, "lay", fail_on_the_wave)
    drawing = svg(tmp_path, '<path id="ok" d="M 20 150 H 120"/><path id="wave" d="M 20 20 Q 60 90 100 20"/>')
    summary = plan_job(drawing, tmp_path / "out", printer="generic-marlin")
    assert summary["job"]["order"] == ["ok"]
    (skipped,) = summary["skipped"]
    assert skipped["name"] == "wave" and skipped["stage"] == "simulate" and "link 12" in skipped["reason"]


def test_each_verdict_is_the_true_simulation_of_the_path_written_ends_trimmed(bracket_job):
    from amorsyn.applications.printing.plan import laid_fiber

    out, summary = bracket_job
    problem = ExtruderPath(n_points=146)
    by_name = {e["name"]: e for e in summary["paths"]}
    for entry in summary["paths"]:
        design = np.loadtxt(out / entry["dir"] / "extruder_path.csv", delimiter=",", skiprows=1)
        fiber = np.loadtxt(out / entry["dir"] / "fiber_planned.csv", delimiter=",", skiprows=1)
        again = laid_fiber(problem, (design - design[0]) * 0.01) / 0.01 + design[0]
        np.testing.assert_allclose(again, fiber, atol=1e-4)
        assert len(design) == 146 - entry["end_trimmed"]
    # the encoder's paths run on past the ribs' ends; trimmed, their fibers end within 1.5 mm of the drawing
    for name in ("rib-upper", "rib-lower"):
        assert by_name[name]["end_trimmed"] > 0 and by_name[name]["deviation_drawn"] < 1.5
        assert by_name[name]["printable_as_drawn"]


def test_a_path_laying_less_fiber_than_lies_between_cutter_and_nozzle_is_skipped(tmp_path, monkeypatch):
    from amorsyn.applications.printing import job

    real = job.lay_paths

    def short_fiber(problem, paths, whats):  # as if the fiber slid back: a tenth of it leaves the nozzle
        return [r if isinstance(r, str) else (r[0], r[1] * 0.1) for r in real(problem, paths, whats)]

    monkeypatch.setattr(job, "lay_paths", short_fiber)
    long = '<path id="long" d="M 10 150 H 190 V 190 H 100"/>'  # 310 mm: 31 mm of it out, more than the 25 mm
    drawing = svg(tmp_path, long + '<path id="rib" d="M 20 50 Q 70 90 120 50"/>')
    summary = plan_job(drawing, tmp_path / "out", printer="cutter-mcode-axis")
    assert summary["job"]["order"] == ["long"]
    (skipped,) = summary["skipped"]
    assert skipped["name"] == "rib" and "between cutter and nozzle" in skipped["reason"]
