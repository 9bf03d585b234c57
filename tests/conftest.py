import os
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from threadpoolctl import threadpool_limits

TESTS = Path(__file__).parent
sys.path.insert(0, str(TESTS))
# Subprocesses (spawned workers, CLI runs) must import the test-only problems too.
os.environ["PYTHONPATH"] = os.pathsep.join([str(TESTS), os.environ.get("PYTHONPATH", "")]).rstrip(os.pathsep)
torch.set_num_threads(1)
# NumPy's BLAS too, as the CLI pins it: BFGS figures depend on the thread count in their last digits,
# and they must not depend on which test ran first in a process
threadpool_limits(1)


@pytest.fixture
def rng():
    return np.random.default_rng(0)


@pytest.fixture(autouse=True)
def _seed_torch():
    torch.manual_seed(0)


@pytest.fixture(scope="session")
def finished_reproductions(tmp_path_factory):
    """``(problem, preset) -> directory`` of a finished ``reproduce`` run, each run once per session
    (the quick-preset guard and the problems' end-to-end tests read the same runs)."""
    from amorsyn.pipeline import Reproduction

    runs = {}

    def finished(problem: str, preset: str) -> Path:
        if (problem, preset) not in runs:
            out = tmp_path_factory.mktemp(f"{problem}-{preset}") / "run"
            Reproduction(problem, preset, out, progress=False, log=lambda m: None).run()
            runs[problem, preset] = out
        return runs[problem, preset]

    return finished


@pytest.fixture
def reproduced(finished_reproductions, tmp_path):
    """A test's own copy of a finished run (so that it may change it): ``reproduced(problem, preset)``."""
    import shutil

    def copy(problem: str, preset: str) -> Path:
        out = tmp_path / f"{problem}-{preset}"
        shutil.copytree(finished_reproductions(problem, preset), out)
        return out

    return copy
