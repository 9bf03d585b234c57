"""The guide's example problem runs end to end through the same CLI, so the guide cannot rot."""

import json
import re
import sys
from pathlib import Path

import numpy as np

from amorsyn.cli.main import main
from amorsyn.testing import check_problem

ROOT = Path(__file__).parents[1]
sys.path.insert(0, str(ROOT / "examples"))

from two_link_arm import TwoLinkArm  # noqa: E402


def test_example_meets_the_contract():
    check_problem(TwoLinkArm())


def test_guide_shows_the_example_file_verbatim():
    guide = (ROOT / "docs" / "adding-a-problem.md").read_text()
    assert "examples/two_link_arm.py" in guide
    assert "```python\n" + (ROOT / "examples" / "two_link_arm.py").read_text() + "```\n" in guide


def test_example_through_the_cli(tmp_path, monkeypatch):
    monkeypatch.setenv("PYTHONPATH", str(ROOT / "examples"))
    ref = "two_link_arm:TwoLinkArm"
    d = tmp_path
    fast = ["--epochs", "30", "--batch-size", "32", "--lr", "3e-3", "--quiet"]
    assert main(["generate", ref, "--n", "1500", "--out", str(d / "data"), "--quiet"]) == 0
    # the same samples brought in as arrays (guide section 8), with a split of their own
    from amorsyn.data.dataset import load

    arm = load(d / "data")
    np.save(d / "D.npy", arm.theta)
    np.save(d / "U.npy", arm.u)
    assert (
        main(
            [
                "import",
                ref,
                "--designs",
                str(d / "D.npy"),
                "--realizations",
                str(d / "U.npy"),
                "--out",
                str(d / "imported"),
                "--split",
                "1300,100,100",
                "--shuffle-seed",
                "0",
            ]
        )
        == 0
    )
    assert (
        main(
            [
                "evaluate",
                ref,
                "--method",
                "nearest-lookup",
                "--data",
                str(d / "imported"),
                "--out",
                str(d / "lookup.json"),
            ]
        )
        == 0
    )
    lookup = json.loads((d / "lookup.json").read_text())
    assert lookup["n_goals"] == 100 and lookup["metrics"]["mean_distance"] < 0.3
    assert main(["train", ref, "--method", "surrogate", "--data", str(d / "data"), "--out", str(d / "sur"), *fast]) == 0
    assert (
        main(
            [
                "train",
                ref,
                "--method",
                "encoder",
                "--data",
                str(d / "data"),
                "--out",
                str(d / "enc"),
                "--surrogate",
                str(d / "sur"),
                *fast,
            ]
        )
        == 0
    )
    assert (
        main(
            [
                "evaluate",
                ref,
                "--method",
                "encoder",
                "--model",
                str(d / "enc"),
                "--data",
                str(d / "data"),
                "--out",
                str(d / "enc.json"),
            ]
        )
        == 0
    )
    assert json.loads((d / "enc.json").read_text())["metrics"]["mean_distance"] < 0.3
    assert main(["reproduce", ref, "--preset", "quick", "--out", str(d / "repro"), "--quiet"]) == 0
    results = json.loads((d / "repro" / "results.json").read_text())
    m = {k: v["metrics"]["mean_distance"] for k, v in results["methods"].items()}
    assert m["encoder"] < m["direct-learning"]
    np.testing.assert_array_less(0, [v["designs_per_second"] for v in results["methods"].values()])
    assert re.search(r"encoder", (d / "repro" / "results.md").read_text())
