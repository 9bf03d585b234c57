import pickle

import pytest
import torch

from amorsyn.problems.ballistic import Ballistic
from amorsyn.runs import CheckpointError, load_model, read_checkpoint, save_model


def test_checkpoint_round_trip_describes_itself(tmp_path):
    p = Ballistic(reg_weight=0.0, speed=12.0)
    model = p.make_encoder(None)
    save_model(tmp_path, model, problem=p, role="encoder", train_config={"epochs": 1})
    loaded, problem, meta = load_model(tmp_path)
    assert meta["problem"] == "ballistic" and meta["role"] == "encoder"
    assert meta["problem_config"]["speed"] == 12.0 and problem.speed == 12.0
    assert meta["amorsyn_version"]
    x = torch.linspace(0, 14, 7)[:, None]
    assert torch.equal(loaded(x), model.eval()(x))


def test_tampered_or_foreign_checkpoints_give_clear_errors(tmp_path):
    p = Ballistic()
    path = save_model(tmp_path / "run", p.make_surrogate(None), problem=p, role="surrogate", train_config={})
    raw = bytearray(path.read_bytes())
    raw[len(raw) // 2 : len(raw) // 2 + 64] = b"\x00" * 64
    (tmp_path / "tampered.pt").write_bytes(bytes(raw))
    with pytest.raises(CheckpointError, match="modified or damaged|not a readable"):
        read_checkpoint(tmp_path / "tampered.pt")

    class Evil:
        def __reduce__(self):
            return (print, ("arbitrary code ran",))

    (tmp_path / "evil.pt").write_bytes(pickle.dumps(Evil()))
    with pytest.raises(CheckpointError, match="not a readable amorsyn checkpoint"):
        read_checkpoint(tmp_path / "evil.pt")
    torch.save({"weights": torch.zeros(3)}, tmp_path / "foreign.pt")
    with pytest.raises(CheckpointError, match="not an amorsyn checkpoint"):
        read_checkpoint(tmp_path / "foreign.pt")
    with pytest.raises(CheckpointError, match="holds a surrogate"):
        load_model(tmp_path / "run", role="encoder")
    with pytest.raises(CheckpointError, match="no model checkpoint"):
        load_model(tmp_path / "missing")
