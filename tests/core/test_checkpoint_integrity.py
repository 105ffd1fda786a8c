"""Checkpoint faults: flipped bytes are caught and the file named; a missing or garbage ``latest``
falls back to the newest complete checkpoint; a complete checkpoint is never overwritten."""

from __future__ import annotations

import json

import pytest
import torch

from spatialactor_core.checkpoints import CONFIG_FILE, WEIGHTS_FILE, load_policy, load_policy_weights, save_policy
from spatialactor_core.errors import WeightsError
from spatialactor_core.pipeline import build_policy
from spatialactor_core.testing import tiny_batch, tiny_pipeline_config, tiny_registry
from spatialactor_core.checkpoints import latest_checkpoint, load_training_state, save_training_state

REGISTRY = tiny_registry()


@pytest.fixture(scope="module")
def trained():
    torch.manual_seed(0)
    policy = build_policy(tiny_pipeline_config(), REGISTRY)
    opt = torch.optim.AdamW(policy.trainable_parameters(), lr=1e-2)
    obs, target = tiny_batch()
    policy.loss(obs, target)["total"].backward()
    opt.step()
    return policy.eval(), opt


def flip_tensor_byte(path, offset: int = 5) -> None:
    """Flip one bit in the tensor data of a safetensors file (past its 8-byte length and JSON header)."""
    raw = bytearray(path.read_bytes())
    start = 8 + int.from_bytes(raw[:8], "little")
    assert len(raw) > start + offset
    raw[start + offset] ^= 0x01
    path.write_bytes(bytes(raw))


def test_a_flipped_byte_in_the_weights_is_refused_naming_the_file(tmp_path, trained) -> None:
    policy, _ = trained
    save_policy(policy, tmp_path / "ckpt")
    meta = json.loads((tmp_path / "ckpt" / CONFIG_FILE).read_text())
    assert set(meta["sha256"]) == {WEIGHTS_FILE}
    load_policy(tmp_path / "ckpt", REGISTRY)  # intact: loads
    flip_tensor_byte(tmp_path / "ckpt" / WEIGHTS_FILE)
    path = str(tmp_path / "ckpt" / WEIGHTS_FILE)
    with pytest.raises(WeightsError, match=rf"^{path}: corrupt or incomplete checkpoint: sha256 .* recorded in"):
        load_policy(tmp_path / "ckpt", REGISTRY)
    with pytest.raises(WeightsError, match="corrupt"):
        load_policy_weights(policy, tmp_path / "ckpt", check_config=False)


def test_a_checkpoint_without_checksums_still_loads(tmp_path, trained) -> None:
    policy, _ = trained
    save_policy(policy, tmp_path)
    meta = json.loads((tmp_path / CONFIG_FILE).read_text())
    del meta["sha256"]
    (tmp_path / CONFIG_FILE).write_text(json.dumps(meta))
    flip_tensor_byte(tmp_path / WEIGHTS_FILE)  # undetectable without a record; loads as before
    load_policy(tmp_path, REGISTRY)


def test_a_flipped_byte_in_the_optimizer_state_is_refused_naming_the_file(tmp_path, trained) -> None:
    policy, opt = trained
    ckpt = save_training_state(tmp_path, 1, policy, opt, {"note": "x"})
    opt_state, state = load_training_state(ckpt)
    assert state["note"] == "x" and "sha256" not in state and opt_state["state"]
    flip_tensor_byte(ckpt / "optimizer.safetensors")
    with pytest.raises(WeightsError, match=rf"^{ckpt / 'optimizer.safetensors'}: corrupt or incomplete checkpoint"):
        load_training_state(ckpt)


def test_latest_falls_back_to_the_newest_complete_checkpoint(tmp_path, trained) -> None:
    policy, opt = trained
    for step in (1, 2):
        save_training_state(tmp_path, step, policy, opt, {})
    root = tmp_path / "checkpoints"
    assert latest_checkpoint(tmp_path) == root / "step-0000002"
    for pointer in (None, b"\xff\xfe garbage", b"../../../etc", b"step-0000009"):
        (root / "latest").unlink(missing_ok=True)
        if pointer is not None:
            (root / "latest").write_bytes(pointer)
        said = "is missing or not a checkpoint name" if pointer != b"step-0000009" else "names 'step-0000009'"
        with pytest.warns(UserWarning, match=f"latest {said}; using step-0000002, the newest complete checkpoint"):
            assert latest_checkpoint(tmp_path) == root / "step-0000002"
    (root / "latest").write_text("step-0000001")  # killed after the rename, before `latest` was replaced
    with pytest.warns(UserWarning, match="names 'step-0000001'; using step-0000002"):
        assert latest_checkpoint(tmp_path) == root / "step-0000002"
    (root / "latest").write_text("step-0000002")
    (root / "step-0000002" / "optimizer.safetensors").unlink()  # incomplete: the older one is the newest complete
    with pytest.warns(UserWarning, match="using step-0000001"):
        assert latest_checkpoint(tmp_path) == root / "step-0000001"
    flip_tensor_byte(root / "step-0000001" / WEIGHTS_FILE)  # fails its checksum: nothing complete is left
    assert latest_checkpoint(tmp_path) is None
    assert latest_checkpoint(tmp_path / "nowhere") is None


def test_a_complete_checkpoint_is_never_overwritten(tmp_path, trained) -> None:
    policy, opt = trained
    ckpt = save_training_state(tmp_path, 3, policy, opt, {"run": "first"})
    with pytest.raises(WeightsError, match=rf"^{ckpt}: a complete checkpoint of step 3 exists; refusing to overwrite"):
        save_training_state(tmp_path, 3, policy, opt, {"run": "second"})
    assert load_training_state(ckpt)[1]["run"] == "first"
    (ckpt / "state.json").unlink()  # an incomplete directory of the same step is replaced
    save_training_state(tmp_path, 3, policy, opt, {"run": "third"})
    assert load_training_state(ckpt)[1]["run"] == "third"
