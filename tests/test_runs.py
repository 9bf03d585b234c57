import json
import pickle

import pytest
import torch

from amorsyn.problems.ballistic import Ballistic
from amorsyn.store.checkpoints import CheckpointError, load_model, read_checkpoint, save_model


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


def _rewrite_meta(path, change):
    raw = torch.load(path, weights_only=True)
    meta = json.loads(raw["meta"])
    change(meta)
    torch.save({**raw, "meta": json.dumps(meta)}, path)


@pytest.mark.parametrize(
    "change",
    [
        lambda meta: meta["problem_config"].update(reg_weight=123.0),
        lambda meta: meta["train_config"].update(epochs=7),
        lambda meta: meta.update(environment={"added": "later"}),  # a key the writer did not put there
        lambda meta: meta.pop("meta_sha256"),
    ],
    ids=["reg_weight", "train_config", "added key", "digest removed"],
)
def test_the_checksum_covers_the_whole_description(tmp_path, change):
    p = Ballistic(reg_weight=0.5)
    path = save_model(tmp_path, p.make_encoder(None), problem=p, role="encoder", train_config={"epochs": 1})
    assert read_checkpoint(path)[0]["problem_config"]["reg_weight"] == 0.5
    _rewrite_meta(path, change)
    with pytest.raises(CheckpointError, match="its description does not match its checksum"):
        load_model(path)


def test_keys_a_writer_adds_to_the_description_are_covered_and_shipped_checkpoints_still_load(tmp_path):
    from amorsyn.store.checkpoints import meta_digest
    from amorsyn.store.shipped import shipped_model

    p = Ballistic()
    path = save_model(tmp_path, p.make_encoder(None), problem=p, role="encoder", train_config={})
    raw = torch.load(path, weights_only=True)
    meta = json.loads(raw["meta"])
    assert meta["meta_sha256"] == meta_digest(meta) == meta_digest({**meta, "meta_sha256": "x"})
    assert meta_digest({**meta, "environment": {"host": "a"}}) != meta_digest(meta)
    shipped_meta = load_model(shipped_model("soft-robot"))[2]  # re-saved in the current format
    assert shipped_meta["format"] == "amorsyn-checkpoint-2" and shipped_meta["meta_sha256"] == meta_digest(shipped_meta)


def test_a_checkpoint_relabelled_with_the_old_format_is_refused_until_resaved(tmp_path):
    from amorsyn.store.checkpoints import resave_checkpoint

    p = Ballistic(reg_weight=0.5)
    path = save_model(tmp_path, p.make_encoder(None), problem=p, role="encoder", train_config={"epochs": 1})

    def downgrade(meta):  # the old format name, and an edited weight the old format would not see
        meta.update(format="amorsyn-checkpoint-1", problem_config={**meta["problem_config"], "reg_weight": 9.0})
        meta.pop("meta_sha256")

    _rewrite_meta(path, downgrade)
    with pytest.raises(CheckpointError, match=r"old format amorsyn-checkpoint-1.*re-save it: python -c") as e:
        load_model(path)
    assert "\n" not in str(e.value)
    resave_checkpoint(path)  # the user's explicit trust
    meta = read_checkpoint(path)[0]
    assert meta["format"] == "amorsyn-checkpoint-2" and meta["problem_config"]["reg_weight"] == 9.0
    load_model(path)
