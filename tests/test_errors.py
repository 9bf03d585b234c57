"""One root for every error amorsyn raises on purpose, each still the built-in it always was."""

import pytest

from amorsyn.errors import AmorsynError


@pytest.mark.parametrize(
    ("where", "name", "builtin"),
    [
        ("amorsyn.problem.base", "ProblemError", ValueError),
        ("amorsyn.data.dataset", "DataError", ValueError),
        ("amorsyn.data.shards", "ShardError", ValueError),
        ("amorsyn.data.splits", "SplitError", ValueError),
        ("amorsyn.store.checkpoints", "CheckpointError", ValueError),
        ("amorsyn.cli.commands", "UsageError", ValueError),
        ("amorsyn.cli.commands", "CommandError", ValueError),
        ("amorsyn.testing", "ContractError", AssertionError),
        ("amorsyn.problems.extruder_path.bullet", "BulletSimulationError", RuntimeError),
        ("amorsyn.applications.studio.validation", "RequestError", ValueError),
    ],
)
def test_every_error_has_the_one_root_and_keeps_its_builtin(where, name, builtin):
    import importlib

    cls = getattr(importlib.import_module(where), name)
    assert issubclass(cls, AmorsynError) and issubclass(cls, builtin)


def test_a_bad_input_is_caught_as_an_amorsyn_error():
    import numpy as np

    from amorsyn.problems.ballistic import Ballistic

    with pytest.raises(AmorsynError, match="designs must have shape"):
        Ballistic().check_designs(np.zeros((2, 3)))
