"""``amorsyn plan DRAWING --out DIR``: one behaviour for every drawing, its flags, and its output directory."""

import json

import numpy as np
import pytest

from amorsyn.applications.printing.job import plan_job
from amorsyn.cli.main import main

HEAD = '<svg xmlns="http://www.w3.org/2000/svg" width="200mm" height="200mm" viewBox="0 0 200 200">'
THREE = (
    '<g id="fiber"><path id="a" d="M 20 20 H 120"/><circle id="b" cx="60" cy="120" r="25"/></g>'
    '<g id="more"><path id="c" d="M 120 60 Q 150 100 180 60"/></g>'
)


def drawing(tmp_path, body=THREE, name="three.svg"):
    path = tmp_path / name
    path.write_text(HEAD + body + "</svg>")
    return path


def run(capsys, *args):
    code = main(["plan", *map(str, args)])
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def test_a_drawing_without_flags_plans_every_path_with_the_default_profile(tmp_path, capsys):
    out = tmp_path / "out"
    code, stdout, err = run(capsys, drawing(tmp_path), "--out", out)
    assert code == 0 and err == "", err  # no warning, and the progress bar only on a terminal
    job = json.loads(stdout)
    assert job["n_paths"] == 3 and job["printer"] == "generic-marlin" and sorted(job["order"]) == ["a", "b", "c"]
    gcode = (out / "job.gcode").read_text()
    assert gcode.count("; path ") == 3 and "M109 S210" in gcode  # the profile heats the nozzle for its E moves
    for name in ("plan.json", "toolpath.svg", "preview.png", "paths.png"):
        assert (out / name).stat().st_size > 0
    # placement: the drawing's bounding box (x 20..180, y 55..180 mm, y up) centred on the 220 x 220 bed
    assert job["origin"] == pytest.approx([110 - 100, 110 - 117.5])


def test_path_and_layer_select(tmp_path, capsys):
    svg = drawing(tmp_path)
    code, stdout, _ = run(capsys, svg, "--layer", "fiber", "--out", tmp_path / "l")
    assert code == 0 and sorted(json.loads(stdout)["order"]) == ["a", "b"]
    code, stdout, _ = run(capsys, svg, "--path", "c", "--out", tmp_path / "p", "--quiet")
    assert code == 0 and stdout == ""
    assert json.loads((tmp_path / "p" / "plan.json").read_text())["job"]["order"] == ["c"]
    code, _, err = run(capsys, svg, "--layer", "nope", "--out", tmp_path / "n")
    assert code == 2 and "no layer 'nope'" in err and not (tmp_path / "n").exists()


def test_origin_with_a_negative_value_needs_no_equals_sign(tmp_path, capsys):
    svg = drawing(tmp_path, '<path id="a" d="M 20 100 H 120"/>')  # y up: 100 mm
    code, stdout, err = run(capsys, svg, "--origin", "-8,-8", "--out", tmp_path / "o")
    assert code == 0, err
    job = json.loads(stdout)
    assert job["origin"] == [-8.0, -8.0]
    summary = json.loads((tmp_path / "o" / "plan.json").read_text())
    assert np.abs(np.array(summary["paths"][0]["start"]) - [12, 92]).max() < 20  # near (20 - 8, 100 - 8)
    code, _, err = run(capsys, svg, "--origin", "1,2,3", "--out", tmp_path / "bad")
    assert code == 2 and "--origin expects X,Y" in err


def test_list_shows_the_paths_as_read_without_planning(tmp_path, capsys):
    body = THREE + '<path id="stub" d="M 10 190 H 20"/><text id="t" x="5" y="5">x</text>'
    code, stdout, _ = run(capsys, drawing(tmp_path, body), "--list")
    assert code == 0
    rows = {line.split("\t")[0]: line.split("\t") for line in stdout.strip().splitlines()}
    assert set(rows) == {"a", "b", "c", "stub", "t"}
    assert rows["a"][3] == "open" and rows["a"][4] == "100.0 mm" and rows["a"][5] == "planned"
    assert rows["b"][3] == "closed" and rows["b"][4] == f"{2 * np.pi * 25:.1f} mm"
    assert rows["stub"][5].startswith("skipped: ") and "shorter" in rows["stub"][5]
    assert rows["t"][1] == "text" and "convert it to paths" in rows["t"][5]
    assert not list(tmp_path.glob("out*"))


def test_crossings_between_paths_are_allowed_and_reported(tmp_path):
    svg = drawing(tmp_path, '<path id="h" d="M 20 100 H 120"/><path id="v" d="M 70 50 V 150"/>')
    summary = plan_job(svg, tmp_path / "out", figures=False)
    assert sorted(summary["job"]["order"]) == ["h", "v"]
    assert [sorted(pair) for pair in summary["job"]["crossings"]] == [["h", "v"]]


def test_the_output_directory_is_replaced_whole(tmp_path, capsys):
    out = tmp_path / "out"
    assert run(capsys, drawing(tmp_path), "--out", out, "--quiet")[0] == 0
    first = sorted(p.name for p in (out / "paths").iterdir())
    assert len(first) == 3
    (out / "stale.txt").write_text("from an earlier run")
    # a failed run leaves the earlier result as it was
    code, _, _ = run(capsys, drawing(tmp_path, '<path id="s" d="M 10 10 H 20"/>', "bad.svg"), "--out", out)
    assert code == 2 and sorted(p.name for p in (out / "paths").iterdir()) == first and (out / "stale.txt").exists()
    # a rerun with one path leaves no folder or file of the earlier one
    assert run(capsys, drawing(tmp_path), "--path", "a", "--out", out, "--quiet")[0] == 0
    assert len(list((out / "paths").iterdir())) == 1 and not (out / "stale.txt").exists()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temporary directory left


def test_a_directory_of_other_files_is_never_replaced(tmp_path, capsys):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "thesis.tex").write_text("precious")
    code, _, err = run(capsys, drawing(tmp_path), "--out", out)
    assert code == 2 and "not a plan's" in err and (out / "thesis.tex").read_text() == "precious"


def test_a_csv_target_is_one_path_with_today_s_file_names(tmp_path, capsys):
    t = np.linspace(0, 2 * np.pi, 60)
    points = np.stack([40 * t / (2 * np.pi), 10 * np.sin(t)], axis=1)  # 6.4 cm of wave, in cm below
    target = tmp_path / "wave.csv"
    target.write_text("x,y\n" + "".join(f"{x / 10},{y / 10}\n" for x, y in points))
    out = tmp_path / "out"
    code, stdout, err = run(capsys, target, "--units", "cm", "--out", out)
    assert code == 0, err
    assert json.loads(stdout)["n_paths"] == 1
    for name in ("job.gcode", "extruder_path.csv", "extruder_path.gcode", "fiber_planned.csv", "plan.png"):
        assert (out / name).stat().st_size > 0, name
    design = np.loadtxt(out / "extruder_path.csv", delimiter=",", skiprows=1)
    assert np.abs(design[0]).max() < 1.5  # in cm, in the target's own frame (it starts at 0, 0)
    summary = json.loads((out / "plan.json").read_text())  # a one-target plan's keys, in its units, beside the job's
    assert summary["units"] == "cm" and summary["chamfer_planned"] == pytest.approx(
        summary["paths"][0]["chamfer_planned"] / 10
    )
    assert summary["target_length"] == pytest.approx(np.hypot(*np.diff(points, axis=0).T).sum() / 10, rel=1e-6)


def test_toolpath_svg_is_the_job_at_true_size(tmp_path):
    from svgelements import SVG, Polyline

    svg = drawing(tmp_path)
    summary = plan_job(svg, tmp_path / "out", figures=False)
    parsed = SVG.parse(str(tmp_path / "out" / "toolpath.svg"), ppi=96.0)
    assert float(parsed.width) * 25.4 / 96 == pytest.approx(220, rel=1e-5)  # the generic-marlin bed, in mm
    fibers = {e.id: e for e in parsed.elements() if isinstance(e, Polyline) and (e.id or "").startswith("fiber-")}
    assert len(fibers) == 3
    for k, entry in enumerate(summary["paths"], 1):
        fiber = np.loadtxt(tmp_path / "out" / entry["dir"] / "fiber_planned.csv", delimiter=",", skiprows=1)
        (element,) = [e for name, e in fibers.items() if name.startswith(f"fiber-{k}-")]
        drawn = np.array([[p.x, p.y] for p in element.points]) * 25.4 / 96  # px -> mm, y down
        np.testing.assert_allclose(drawn[:, 0], fiber[:, 0], atol=2e-3)
        np.testing.assert_allclose(220 - drawn[:, 1], fiber[:, 1], atol=2e-3)


def test_the_preview_overlays_the_drawing_as_read(tmp_path, monkeypatch):
    from amorsyn.applications.printing import job

    seen = {}

    def capture(path, targets, fibers, extruder_paths, bed, names, *, drawing=None):
        seen["drawing"], seen["targets"] = drawing, targets
        path.write_bytes(b"png")
        return path

    monkeypatch.setattr(job, "plot_job", capture)
    svg = drawing(tmp_path, THREE + '<path id="stub" d="M 10 190 H 20"/>')
    summary = plan_job(svg, tmp_path / "out")
    assert len(seen["targets"]) == 3 and len(seen["drawing"]) == 4  # the skipped stub drawn too, on the bed
    shift = np.array(summary["job"]["origin"])
    np.testing.assert_allclose(seen["drawing"][3], [[10, 10], [20, 10]] + shift, atol=1e-9)
