"""benchmarks/engibench_anytime.py at toy size, every step: its files, and the property its
anytime choice rests on (a blend with alpha 1 is the optimizer's own start, design for design),
and caches that serve only the inputs they were made from."""

import json
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("engibench.problems.beams2d.v1")

BENCHMARKS = Path(__file__).resolve().parents[2] / "benchmarks"


def test_every_step_at_toy_size(tmp_path):
    sys.path.insert(0, str(BENCHMARKS))
    try:
        import engibench_anytime as bench
    finally:
        sys.path.remove(str(BENCHMARKS))
    args = ["--out", str(tmp_path), "--test", "2", "--validation", "1", "--budgets", "2,3", "--max-iter", "4"]
    args += ["--epochs", "1", "--goals-per-epoch", "4", "--val-goals", "2", "--batch", "2"]
    bench.main([*args, "--steps", "reference,train,zero,anytime,engiopt,report"])

    results = json.loads((tmp_path / "results.json").read_text())
    (row,) = results["zero_simulations"]
    assert row["route"] == "exact-gradient" and row["violation_rate"] == 0.0
    assert row["training_simulations"] == 1 * (4 + 2)
    assert [e["simulations"] for e in results["anytime"]["held_out"]] == [2, 3]
    assert results["engiopt"] and results["engiopt"][0]["method"] == "exact-amortized"
    with np.load(tmp_path / "heldout.npz") as z:
        assert z["conditions"].shape == (2, 4) and z["amortized"].dtype == np.float32
        assert z["optimizer"].shape == z["amortized"].shape == (2, 50, 100)
    assert (tmp_path / "anytime.png").stat().st_size > 0

    # alpha 1 starts the update where EngiBench's optimizer starts: its K-step designs, exactly
    with np.load(tmp_path / "validation" / "anytime" / "chunk-0000.npz") as ours:
        with np.load(tmp_path / "validation" / "chunk-0000.npz") as reference:
            for k in (2, 3):
                np.testing.assert_allclose(ours[bench.key(1.0, k)], reference[f"k{k}"], atol=1e-6)

    # a cached verdict or chunk is reused only for the inputs it was made from
    from amorsyn.adapters.engibench.problem import Beams2D

    problem = Beams2D()
    cond = np.array([[0.3, 2.0, 0.5, 0.0]])
    full, half = np.full((1, 50, 100), 0.3), np.full((1, 50, 100), 0.3)
    half[:, :, 50:] = 0.1
    cache = tmp_path / "judged" / "probe.npz"
    first = bench.judged(problem, full, cond, cache)["compliance"]
    second = bench.judged(problem, half, cond, cache)["compliance"]
    assert second[0] > first[0]  # the weaker design judged anew, not served the first one's verdict
    calls = []
    make = lambda rows: calls.append(rows) or {"x": np.zeros(rows.stop - rows.start)}  # noqa: E731
    for inputs in (np.zeros(3), np.zeros(3), np.ones(3)):
        bench.in_chunks(tmp_path / "probe", 3, ["x"], make, "probe", (inputs,))
    assert len(calls) == 2  # made, reused, made again for other inputs
