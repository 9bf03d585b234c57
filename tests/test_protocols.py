"""Helpers of the optional problem protocols: the note on goals outside a problem's draw."""

import numpy as np

from amorsyn.problem.protocols import DrawnConditions, conditions_outside_draw


class _Drawn:
    """A toy conditioned problem: a load in 0-2 and a 0/1 flag drawn at 0 only."""

    name = "toy"
    condition_names = ["load", "flag"]
    ranges = np.array([[0.0, 2.0], [0.0, 0.0]])
    flags = (False, True)


def test_rows_outside_the_draw_are_named_and_flags_pass():
    problem = _Drawn()
    assert isinstance(problem, DrawnConditions)
    assert conditions_outside_draw(problem, np.array([[0.0, 0.0], [2.0, 1.0]])) == ""  # ends and a flag
    note = conditions_outside_draw(problem, np.array([[1.0, 0.0], [2.5, 0.0], [-1.0, 1.0]]))
    assert note == "2 of 3 goals lie outside the conditions toy draws (first: row 1: load 2.5, drawn in 0-2)"


def test_problems_that_do_not_say_where_they_draw_get_no_note():
    assert conditions_outside_draw(object(), np.array([[1e9]])) == ""
