"""Extra parts: a problem's report reads parts made once by the pipeline, on goal sets of its own."""

import json
import shutil

import numpy as np
import pytest

from amorsyn.pipeline import Reproduction
from amorsyn.store.rundir import RunDir

TOY = "toy_problems:ReportingBallistic"


def _repro(out, logs=None):
    return Reproduction(TOY, "tiny", out, progress=False, log=(logs.append if logs is not None else lambda m: None))


@pytest.fixture(scope="module")
def made(tmp_path_factory):
    out = tmp_path_factory.mktemp("extra") / "run"
    _repro(out).run()
    return out


def _copy(made, tmp_path):
    shutil.copytree(made, tmp_path / "run")
    return tmp_path / "run"


def test_extra_parts_are_made_on_their_goal_sets_once_per_seed_they_name(made):
    from toy_problems import ReportingBallistic

    runs, problem = RunDir(made), ReportingBallistic()
    first_only = {"test-do", "far-do-a", "far-do-b", "test-stored"}
    for seed in (0, 1):
        for extra in ReportingBallistic.EXTRA:
            assert runs.has_extra(seed, 0.0, extra.name) == (seed == 0 or extra.name not in first_only)
    far = runs.extra_array(1, 0.0, "far-encoder", "g")
    np.testing.assert_array_equal(far, problem.goal_set("far", None))
    theta, u = runs.extra_array(1, 0.0, "far-encoder", "theta"), runs.extra_array(1, 0.0, "far-encoder", "u")
    np.testing.assert_array_equal(u, problem.simulate(theta))  # the true realizations, kept for readers
    # the stored designs of the test split, judged as they are
    test = _repro(made).splits()[2]
    np.testing.assert_array_equal(runs.extra_array(0, 0.0, "test-stored", "theta"), test.theta[:4])
    np.testing.assert_array_equal(runs.extra_array(0, 0.0, "test-stored", "u"), test.u[:4])


def test_extra_parts_stay_out_of_the_method_tables(made):
    names = {e.name for e in __import__("toy_problems").ReportingBallistic.EXTRA}
    results = json.loads((made / "results.json").read_text())
    assert not names & set(results["methods"])
    assert not names & {p["method"] for p in RunDir(made).part_records()}
    assert not (made / "parts" / "seed-0" / "reg-0" / "far-encoder.json").exists()


def test_designs_another_run_made_are_taken_from_it(made):
    runs = RunDir(made)
    # the table's own direct-optimization part: same objective, options and goals
    record = runs.read_extra(0, 0.0, "test-do")
    assert record["designs_from"] == "parts/seed-0/reg-0/direct-optimization"
    np.testing.assert_array_equal(
        runs.extra_array(0, 0.0, "test-do", "theta"), runs.part_array(0, 0.0, "direct-optimization", "theta")[:2]
    )
    # best_of takes the better candidate's objective; on the first seed that candidate's designs
    best = runs.read_extra(0, 0.0, "far-do")
    assert best["objective"] == {"reg_weight": 0.0}
    assert best["designs_from"] == "extra/seed-0/reg-0/far-do-a"
    assert "designs_from" not in runs.read_extra(1, 0.0, "far-do")


def test_a_second_run_makes_nothing_again(made, tmp_path):
    out = _copy(made, tmp_path)
    stamps = {p: p.stat().st_mtime_ns for p in (out / "extra").rglob("*")}
    logs = []
    _repro(out, logs).run()
    assert not [m for m in logs if " extra " in m]
    assert stamps == {p: p.stat().st_mtime_ns for p in (out / "extra").rglob("*")}


def test_a_per_goal_extra_part_resumes_at_its_next_goal(made, tmp_path):
    from amorsyn.pipeline.extras import save_partial

    out = _copy(made, tmp_path)
    runs, repro = RunDir(out), _repro(out)
    extra = next(e for e in repro.extra_parts() if e.name == "far-do-a")
    for path in runs.extra(0, 0.0, "far-do-a").parent.glob("far-do-a.*"):
        path.unlink()
    save_partial(runs.extra(0, 0.0, "far-do-a", "partial.npz"), np.array([[0.3]]), np.array([7.0]))
    (row,) = [r for r in repro.status() if r.get("extra") and r["seed"] == 0 and r["method"] == "far-do-a"]
    assert row["state"] == "in progress" and row["goals_done"] == 1
    record = repro.evaluate_extra(0, extra)
    theta = runs.extra_array(0, 0.0, "far-do-a", "theta")
    assert theta.shape == (3, 1) and theta[0, 0] == 0.3  # the first goal's design was not made again
    np.testing.assert_array_equal(runs.extra_array(0, 0.0, "far-do-a", "seconds")[:1], [7.0])
    np.testing.assert_array_equal(theta[1:], np.load(made / "extra" / "seed-0" / "reg-0" / "far-do-a.theta.npy")[1:])
    assert record["n_goals"] == 3 and not runs.extra(0, 0.0, "far-do-a", "partial.npz").exists()


def test_a_part_that_takes_the_best_of_others_waits_for_them(made, tmp_path):
    out = _copy(made, tmp_path)
    runs, repro = RunDir(out), _repro(out)
    for path in runs.extra(0, 0.0, "far-do").parent.glob("far-do*"):
        path.unlink()
    waiting = next(e for e in repro.extra_parts() if e.name == "far-do")
    assert repro.evaluate_extra(0, waiting) is None and not runs.has_extra(0, 0.0, "far-do")


def test_status_lists_the_extra_parts(made, tmp_path):
    from amorsyn.pipeline.status import status_lines

    rows = _repro(made).status()
    extra = [r for r in rows if r.get("extra")]
    assert len(extra) == 6 + 2 and all(r["state"] == "done" for r in extra)
    assert "extra parts of the report: 8 of 8 done" in status_lines(_repro(made), rows)
    fresh = _repro(tmp_path / "fresh")
    assert {r["state"] for r in fresh.status() if r.get("extra")} == {"to do"}


def test_check_problem_catches_a_bad_goal_set():
    from amorsyn.config import ExtraPart
    from amorsyn.testing import ContractError, check_problem
    from toy_problems import ReportingBallistic

    check_problem(ReportingBallistic())

    class FlatGoals(ReportingBallistic):
        def goal_set(self, name, test):
            return np.array([8.0, 9.0])

    with pytest.raises(ContractError, match=r"goal_set\('far'\) gave shape \(2,\)"):
        check_problem(FlatGoals())

    class UnknownSet(ReportingBallistic):
        def extra_parts(self, preset_name):
            return [ExtraPart("near-encoder", "encoder", goals="near")]

    with pytest.raises(ContractError, match="uses goal set 'near', which goal_sets does not name"):
        check_problem(UnknownSet())


def test_an_extra_part_is_checked_when_it_is_declared():
    from amorsyn.config import ExtraPart

    with pytest.raises(ValueError, match="seeds must be one of all, first"):
        ExtraPart("x", "encoder", seeds="some")
    with pytest.raises(ValueError, match="stored designs exist for the test goals only"):
        ExtraPart("x", "stored-designs", goals="far")


def test_an_extra_part_built_like_no_row_of_the_preset_is_refused_in_one_line(made, tmp_path, monkeypatch):
    from amorsyn.config import ExtraPart
    from toy_problems import ReportingBallistic

    repro = _repro(_copy(made, tmp_path))
    with pytest.raises(ValueError, match="built like 'encoder-refined', which is not a row of preset 'tiny'"):
        repro.evaluate_extra(0, ExtraPart("far-refined", "encoder-refined", goals="far"))
    with pytest.raises(ValueError, match=r"variant \{'begin': 'x'\} changes no field"):
        repro.evaluate_extra(0, ExtraPart("far-odd", "encoder", goals="far", variant={"begin": "x"}))
    monkeypatch.setattr(ReportingBallistic, "EXTRA", (*ReportingBallistic.EXTRA, ReportingBallistic.EXTRA[0]))
    with pytest.raises(ValueError, match="lists extra parts of one name twice"):
        repro.extra_parts()


def test_seeds_in_parallel_processes_leave_no_extra_part_behind(tmp_path):
    # seed 1 may reach its best_of part before seed 0 has made the candidates: the run finishes it
    from toy_problems import ReportingBallistic

    out = tmp_path / "parallel"
    Reproduction(TOY, "tiny", out, workers=2, progress=False, log=lambda m: None).run(aggregate=False)
    runs = RunDir(out)
    assert all(
        runs.has_extra(seed, 0.0, e.name)
        for seed in (0, 1)
        for e in ReportingBallistic.EXTRA
        if e.seeds == "all" or seed == 0
    )
