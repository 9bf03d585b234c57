"""Inputs outside what a command can represent are refused in one line before any work: calibration
measurements, goals, closed target paths whatever their start point, and outputs that cannot be written."""

import numpy as np
import pytest

from amorsyn.cli.main import main
from amorsyn.problems.extruder_path.intersect import is_simple


def run(capsys, *argv):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def one_line_error(code, err, command):
    return code == 2 and err.startswith(f"amorsyn {command}: error: ") and len(err.strip().splitlines()) == 1


# ---- calibration measurements --------------------------------------------------------------------
@pytest.mark.parametrize(
    "amplitudes, wavelength, said",
    [
        ((1e6, 2e6), 1.0, "at most 100 units of path per sine"),
        ((30.0, 31.0), 1.0, "at most 100 units of path per sine"),
        ((0.3, 0.4), 1e308, "at most 100 units of path per sine"),
        ((0.3, 0.4), 1e-9, "a wavelength of at least 0.1 (10 fiber elements)"),
    ],
)
def test_calibration_measurements_outside_the_model_are_refused_before_simulating(
    tmp_path, capsys, amplitudes, wavelength, said
):
    csv = tmp_path / "m.csv"
    rows = [f"{a!r},{0.9 * a!r},{wavelength!r}" for a in amplitudes]
    csv.write_text("commanded_amplitude,printed_amplitude,wavelength\n" + "\n".join(rows) + "\n")
    code, _, err = run(capsys, "calibrate", "extruder-path", "--measurements", csv, "--out", tmp_path / "p.toml")
    assert one_line_error(code, err, "calibrate") and said in err and "measurement row 1" in err
    assert not (tmp_path / "p.toml").exists()


# ---- goals ---------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "goals, said",
    [
        (np.zeros((0, 4)), "goals hold no rows: expected shape (n, 4) with n >= 1"),
        (np.full((3, 4), 1e38), "goals exceed 1e+30 in magnitude in 3 rows (first: row 0)"),
        (np.array([[0.1, 0.1, 0.1, 0.1], [0.1, -1e31, 0.1, 0.1]]), "in 1 rows (first: row 1)"),
    ],
)
def test_goals_a_problem_cannot_represent_are_refused(tmp_path, capsys, goals, said):
    np.save(tmp_path / "g.npy", goals)
    code, _, err = run(capsys, "synthesize", "soft-robot", "--goals", tmp_path / "g.npy", "--out", tmp_path / "d.npy")
    assert one_line_error(code, err, "synthesize") and said in err
    assert not (tmp_path / "d.npy").exists()


def test_ballistic_goals_beyond_float32_are_refused_not_clipped(tmp_path):
    from amorsyn.errors import ProblemError
    from amorsyn.problems.ballistic import Ballistic

    with pytest.raises(ProblemError, match="exceed 1e"):
        Ballistic().check_goals(np.array([[1e38]]))
    assert Ballistic().check_goals(np.array([[1e6]])).shape == (1, 1)  # far but representable


# ---- closed paths: the start point does not matter ----------------------------------------------
FIGURE_EIGHT = np.array(
    [(0, 0), (1, 1), (2, 1), (3, 0), (2, -1), (1, -1), (-1, 1), (-2, 1), (-3, 0), (-2, -1), (-1, -1)], float
)  # segment (1,-1)-(-1,1) passes through (0, 0), the first vertex


@pytest.mark.parametrize("start", range(len(FIGURE_EIGHT)))
def test_a_figure_eight_is_refused_from_every_start_point(start):
    loop = np.roll(FIGURE_EIGHT, -start, axis=0)
    assert not is_simple(loop, closed=True)
    assert not is_simple(np.vstack([loop, loop[:1]]), closed=False)  # a target file closes it itself


@pytest.mark.parametrize("closing_point", [False, True])
def test_a_sampled_figure_eight_target_is_refused_from_every_start(closing_point):
    """A target file may leave out a loop's closing point; crossing at the start is still crossing."""
    from amorsyn.applications.printing.targets import check_target
    from amorsyn.problems.extruder_path.problem import ExtruderPath

    params = ExtruderPath().params
    t = (np.arange(80) + 0.5) * 2 * np.pi / 80  # no sample on the crossing: it falls between the ends
    eight = 15 * np.c_[np.sin(t), np.sin(t) * np.cos(t)]
    for start in range(0, 80, 5):
        loop = np.roll(eight, -start, axis=0)
        loop = np.vstack([loop, loop[:1]]) if closing_point else loop
        with pytest.raises(ValueError, match="crosses or touches itself"):
            check_target(loop, params, "mm")


def test_a_target_is_a_loop_when_its_ends_are_within_a_step():
    from amorsyn.applications.printing.targets import looks_closed

    t = np.linspace(0, 2 * np.pi, 60, endpoint=False)
    assert looks_closed(np.c_[np.cos(t), np.sin(t)])  # a sampled circle without its closing point
    assert not looks_closed(np.array([[0, 0], [10, 0], [10, 10], [0, 10.0]]))  # a square's three sides
    assert not looks_closed(np.array([[0, 0], [10, 0], [10, 10], [20, 10], [20, 0], [30, 0.0]]))  # a meander
    assert not looks_closed(np.array([[0, 0], [10, 0.0]]))


def test_closed_paths_get_one_verdict_whatever_their_start(rng):
    shapely = pytest.importorskip("shapely")
    for _ in range(3000):  # small integer grids: touching, collinear overlaps and crossings at vertices
        loop = rng.integers(0, 4, (rng.integers(3, 9), 2)).astype(float)
        loop = loop[np.concatenate([[True], np.any(np.diff(loop, axis=0) != 0, axis=1)])]
        if len(loop) > 1 and (loop[0] == loop[-1]).all():
            loop = loop[:-1]
        if len(loop) < 3:
            continue
        verdicts = {is_simple(np.roll(loop, -k, axis=0)) for k in range(len(loop))}
        assert verdicts == {shapely.LinearRing(loop).is_simple}, loop.tolist()


# ---- outputs checked first -----------------------------------------------------------------------
@pytest.mark.parametrize("where", ["under-a-file", "proc"])
def test_evaluate_checks_its_output_before_evaluating(tmp_path, capsys, where):
    import amorsyn.data as data
    from amorsyn.problems.ballistic import Ballistic

    data.generate(Ballistic(), 60, tmp_path / "d", progress=False)
    (tmp_path / "file").write_text("")
    out = tmp_path / "file" / "results.json" if where == "under-a-file" else "/proc/amorsyn-results.json"
    argv = ["evaluate", "ballistic", "--method", "nearest-lookup", "--data", tmp_path / "d", "--out", out]
    code, stdout, err = run(capsys, *argv)
    assert one_line_error(code, err, "evaluate") and "cannot write results file" in err
    assert "evaluating" not in err and stdout == ""
