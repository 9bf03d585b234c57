"""benchmarks/engibench_beams2d.py with the surrogate route in a latent design space, and
benchmarks/engibench_latent_reach.py, engibench_surrogate_drift.py and
engibench_heldout_breakdown.py on it, at toy size: the encoders are built in the space, survive
their refinement round and checkpoints, the reach is judged, both surrogates' errors on the
validation split are printed, and the optimizer's own designs break down at exactly 1."""

import json
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("engibench.problems.beams2d.v1")

BENCHMARKS = Path(__file__).resolve().parents[2] / "benchmarks"


def _bench(name):
    sys.path.insert(0, str(BENCHMARKS))
    try:
        return __import__(name)
    finally:
        sys.path.remove(str(BENCHMARKS))


def test_latent_surrogate_route_at_toy_size(tmp_path, capsys):
    from amorsyn.nn.latent import LatentDecoder
    from amorsyn.store.checkpoints import load_model

    args = ["--out", str(tmp_path), "--runs", "4", "--test", "2", "--epochs", "1", "--max-iter", "4"]
    args += ["--rounds", "1", "--round-samples", "4", "--budgeted", "--load-features", "--latent", "3"]
    args += ["--corrections", "0", "--true-steps", "0", "--optimizer-sims", "0", "--tune-epochs", "0"]
    bench = _bench("engibench_beams2d")
    bench.main(args)
    results = json.loads((tmp_path / "results.json").read_text())
    meta = results["meta"]
    assert meta["encoder_architecture"]["latent"] == 3
    for path in ("encoder", "refined/encoder"):
        encoder = load_model(tmp_path / path / "model.pt")[0]
        assert isinstance(encoder.decoder, LatentDecoder) and encoder.decoder.space.k == 3
    refined = np.load(tmp_path / "encoder-refined.npy")
    assert refined.shape == (2, 50, 100) and np.all((refined >= 0) & (refined <= 1))
    # a second round goes on from the first, kept on disk, and the designs are made again
    capsys.readouterr()
    made = (tmp_path / "encoder-refined.npy").stat().st_mtime_ns
    bench.main([*args[: args.index("--rounds")], "--rounds", "2", *args[args.index("--rounds") + 2 :]])
    assert "resuming after round 1" in capsys.readouterr().out
    assert len(json.loads((tmp_path / "refined" / "rounds.json").read_text())) == 2
    assert (tmp_path / "refined" / "rounds" / "round-002.pt").is_file()
    assert (tmp_path / "encoder-refined.npy").stat().st_mtime_ns != made
    capsys.readouterr()
    choice = ["--run", str(tmp_path), "--anytime", str(tmp_path / "anytime"), "--validation", "2"]
    _bench("engibench_round_choice").main(choice)
    printed = capsys.readouterr().out.splitlines()
    assert [line.split("|")[1].strip() for line in printed if line.startswith("| ") and "round" not in line] == ["2"]
    assert printed[-1] == "lowest validation median: round 2"

    heldout = tmp_path / "heldout.npz"
    assert results["methods"]["encoder-refined"]["violation_rate"] == 0.0  # the budget holds the volume
    from amorsyn.adapters.engibench.problem import Beams2D

    conditions = bench.held_out_conditions(Beams2D(), 2)  # those the run's optimizer designs are for
    np.savez_compressed(heldout, conditions=conditions, optimizer=np.load(tmp_path / "optimizer.npy"))
    capsys.readouterr()
    _bench("engibench_latent_reach").main(["--run", str(tmp_path), "--heldout", str(heldout), "--k", "2,3"])
    rows = [
        line for line in capsys.readouterr().out.splitlines() if line.startswith("| 2 |") or line.startswith("| 3 |")
    ]
    assert len(rows) == 2
    explained = [float(r.split("|")[2]) for r in rows]
    assert 0 < explained[0] <= explained[1] <= 1  # more directions explain more

    capsys.readouterr()
    _bench("engibench_surrogate_drift").main(["--run", str(tmp_path)])
    printed = capsys.readouterr().out.splitlines()
    (first,) = (line for line in printed if line.startswith("| surrogate | ") and "error" not in line)
    (refined,) = (line for line in printed if line.startswith("| refined/surrogate |"))
    assert all(float(line.split("|")[2]) >= 0 for line in (first, refined))

    capsys.readouterr()
    _bench("engibench_heldout_breakdown").main(
        ["heldout.npz:optimizer", str(tmp_path / "encoder-refined.npy"), "--heldout", str(heldout)]
    )
    own, refined_row = (line for line in capsys.readouterr().out.splitlines()[2:])
    assert own.split("|")[2].strip() == "1" and own.split("|")[5].strip() == "100.0%"
    assert float(refined_row.split("|")[2]) > 0
