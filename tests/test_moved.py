"""The flat import paths of the release before the subpackages still work, and warn."""

import importlib
import subprocess
import sys

import pytest

from amorsyn._moved import MOVED, SPREAD


@pytest.mark.parametrize("old", sorted(MOVED))
def test_an_old_path_is_the_new_module_and_warns(old):
    code = (
        "import warnings, importlib, sys\n"
        "warnings.simplefilter('error')\n"
        f"new = importlib.import_module({MOVED[old]!r})\n"
        "warnings.simplefilter('always')\n"
        "with warnings.catch_warnings(record=True) as caught:\n"
        f"    old = importlib.import_module({old!r})\n"
        "print(old is new or old.__name__, [str(w.message) for w in caught if w.category is DeprecationWarning])\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    same, messages = out.split(" ", 1)
    assert same == "True" or old in SPREAD
    assert MOVED[old] in messages and old in messages


def test_a_spread_module_finds_every_name_it_had():
    with pytest.warns(DeprecationWarning):
        runs = importlib.import_module("amorsyn.runs")
    from amorsyn.store.checkpoints import load_model
    from amorsyn.store.rundir import RunDir
    from amorsyn.store.shipped import shipped_names

    assert (runs.RunDir, runs.load_model, runs.shipped_names) == (RunDir, load_model, shipped_names)
    with pytest.raises(AttributeError, match="no attribute 'nothing'"):
        runs.nothing  # noqa: B018


def test_packages_export_their_names_lazily():
    code = (
        "import sys\n"
        "from amorsyn.problem import registry\n"
        "import amorsyn.data.files\n"
        "print('torch' in sys.modules)\n"
        "from amorsyn.problem import AbstractProblem, Conditioned\n"
        "from amorsyn.data import Dataset, generate, import_arrays\n"
        "from amorsyn.nn import BoxOutput\n"
        "print(AbstractProblem.__module__, Conditioned.__module__, generate.__module__, BoxOutput.__module__)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split("\n")
    assert out[0] == "False"
    assert out[1].split() == [
        "amorsyn.problem.base",
        "amorsyn.problem.protocols",
        "amorsyn.data.generation",
        "amorsyn.nn.nets",
    ]
    import amorsyn.data

    with pytest.raises(AttributeError, match="has no attribute 'nothing'"):
        amorsyn.data.nothing  # noqa: B018
    assert "generate" in dir(amorsyn.data)
