"""Finding problems: the built-in index, entry points, module:Class references."""

import subprocess
import sys

import pytest

from amorsyn.errors import ProblemError
from amorsyn.problem.registry import builtin_cards, make_problem, problem_cards, problem_class, problem_reference


@pytest.mark.parametrize("name", sorted(builtin_cards()))
def test_the_index_says_what_each_builtin_class_says(name):
    card = builtin_cards()[name]
    cls = problem_class(name)
    assert f"{cls.__module__}:{cls.__qualname__}" == card.reference and cls.name == name
    assert (cls.__doc__ or "").strip().splitlines()[0] == card.summary
    assert tuple(cls.presets) == card.presets and tuple(cls.simulators) == card.simulators


def test_listing_the_problems_imports_none_of_them():
    code = (
        "import sys; from amorsyn.cli import main; assert main(['problems']) == 0; "
        "heavy = [m for m in ('torch', 'scipy', 'amorsyn.problems.ballistic') if m in sys.modules]; "
        "assert not heavy, heavy"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert "soft-robot" in out.stdout


def test_a_module_class_reference_is_a_problem_and_rebuilds_by_the_same_name():
    problem = make_problem("toy_problems:FixedObjectiveBallistic")
    assert problem_reference(problem) == "toy_problems:FixedObjectiveBallistic"
    assert problem_reference(make_problem("ballistic")) == "ballistic"
    assert [c.name for c in problem_cards()][:3] == sorted(builtin_cards())


@pytest.mark.parametrize(
    "name, message",
    [
        ("no-such", "unknown problem 'no-such'"),
        ("nomodule_xyz:Thing", "cannot import problem module"),
        ("amorsyn.config:Preset", "is not an amorsyn problem class"),
        ("amorsyn.config", "unknown problem"),
    ],
)
def test_bad_names_are_problem_errors(name, message):
    with pytest.raises(ProblemError, match=message):
        problem_class(name)
