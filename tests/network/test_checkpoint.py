"""Checkpoints: safetensors weights + resolved config; other architectures are refused."""

from __future__ import annotations

import json

import pytest
import torch
from torch.testing import assert_close

from spatialactor_builtins.config import RawOnlyFusionConfig, SGMGateConfig
from spatialactor_core.checkpoints import CONFIG_FILE, WEIGHTS_FILE, load_policy, load_policy_weights, save_policy
from spatialactor_core.config.base import VirtualViewsConfig, config_hash, json_hash
from spatialactor_core.errors import WeightsError
from spatialactor_core.pipeline import build_policy
from spatialactor_core.testing import tiny_batch, tiny_pipeline_config, tiny_registry

REGISTRY = tiny_registry()


def _trained_policy():
    torch.manual_seed(0)
    policy = build_policy(tiny_pipeline_config(), REGISTRY)
    obs, target = tiny_batch()
    opt = torch.optim.AdamW(policy.trainable_parameters(), lr=1e-2)
    for _ in range(2):  # move weights and BatchNorm statistics away from their initial values
        opt.zero_grad()
        policy.loss(obs, target)["total"].backward()
        opt.step()
    return policy.eval(), obs


def test_save_and_load_give_identical_outputs(tmp_path) -> None:
    policy, obs = _trained_policy()
    save_policy(policy, tmp_path / "ckpt")
    assert sorted(p.name for p in (tmp_path / "ckpt").iterdir()) == [CONFIG_FILE, WEIGHTS_FILE]
    meta = json.loads((tmp_path / "ckpt" / CONFIG_FILE).read_text())
    assert meta["config_hash"] == config_hash(policy.config)
    assert meta["pipeline"]["fusion"]["kind"] == "sgm_gate"

    loaded = load_policy(tmp_path / "ckpt", REGISTRY).eval()
    assert loaded.config == policy.config
    with torch.no_grad():
        a, b = policy(obs), loaded(obs)
    assert_close(b.heatmap_logits, a.heatmap_logits, rtol=0, atol=0)
    assert_close(b.rot_logits, a.rot_logits, rtol=0, atol=0)
    assert_close(b.xyz, a.xyz, rtol=0, atol=0)

    torch.manual_seed(1)
    fresh = build_policy(tiny_pipeline_config(), REGISTRY).eval()
    load_policy_weights(fresh, tmp_path / "ckpt")
    with torch.no_grad():
        assert_close(fresh(obs).gripper_logits, a.gripper_logits, rtol=0, atol=0)


def test_checkpoint_of_another_architecture_is_refused(tmp_path) -> None:
    policy, _ = _trained_policy()
    save_policy(policy, tmp_path)
    other = build_policy(tiny_pipeline_config(fusion=RawOnlyFusionConfig(), depth_expert=None), REGISTRY)
    with pytest.raises(WeightsError, match=r"another architecture .*fusion.kind: 'sgm_gate' \(checkpoint\)"):
        load_policy_weights(other, tmp_path)
    wider = build_policy(tiny_pipeline_config(fusion=SGMGateConfig(mid_channels=8)), REGISTRY)
    with pytest.raises(WeightsError, match=str(tmp_path)):
        load_policy_weights(wider, tmp_path)
    shapes = r"fusion\.mlp\.s4\.0\.weight: checkpoint \(16, 32, 1, 1\) != policy \(8, 32, 1, 1\)"
    with pytest.raises(WeightsError, match=shapes):
        load_policy_weights(wider, tmp_path, check_config=False)


def test_missing_or_corrupt_files_raise_weights_errors(tmp_path) -> None:
    policy, _ = _trained_policy()
    with pytest.raises(WeightsError, match="cannot read checkpoint config"):
        load_policy_weights(policy, tmp_path)
    save_policy(policy, tmp_path)
    (tmp_path / WEIGHTS_FILE).write_bytes(b"not a safetensors file")
    with pytest.raises(WeightsError, match=f"{WEIGHTS_FILE}: corrupt or incomplete checkpoint: sha256"):
        load_policy_weights(policy, tmp_path)
    meta = json.loads((tmp_path / CONFIG_FILE).read_text())
    (tmp_path / CONFIG_FILE).write_text(json.dumps({k: v for k, v in meta.items() if k != "sha256"}))
    with pytest.raises(WeightsError, match="cannot read weights"):  # an older checkpoint: no digest to check
        load_policy_weights(policy, tmp_path)
    assert not list(tmp_path.glob("*.tmp"))


def test_the_evaluation_policy_and_its_camera_rig_load_through_the_checkpoint_format(tmp_path) -> None:
    from spatialactor_core import Catalog
    from spatialactor_core.checkpoints import load_config, read_model_config
    from spatialactor_core.policy_io import LearnedPolicy, camera_rig_of
    from spatialactor_core.testing import TESTING_PLUGIN

    policy, obs = _trained_policy()
    save_policy(policy, tmp_path / "ckpt")
    assert load_config(tmp_path / "ckpt", REGISTRY) == policy.config  # validated, hash checked
    assert read_model_config(tmp_path / "ckpt") == policy.config.model
    assert camera_rig_of(tmp_path / "ckpt") == {"views": ("front", "left", "right"), "width": 32, "height": 32}
    learned = LearnedPolicy.load(tmp_path / "ckpt", Catalog.discover(autoload=False, plugins=[("testing", TESTING_PLUGIN)]),
                                 device="cpu")  # fmt: skip
    assert_close(learned.act(obs).xyz, policy.predict(obs).xyz)


def _as_older_checkpoint(directory, drop: tuple[str, str]) -> None:
    """Rewrite ``directory``'s config as a version without the field ``drop`` (section, name) saved it."""
    meta = json.loads((directory / CONFIG_FILE).read_text())
    del meta["pipeline"][drop[0]][drop[1]]
    meta["config_hash"] = json_hash(meta["pipeline"])  # what that version recorded
    (directory / CONFIG_FILE).write_text(json.dumps(meta))


def test_a_checkpoint_older_than_a_config_field_loads_with_its_default(tmp_path) -> None:
    from spatialactor_core.checkpoints import load_config

    policy, obs = _trained_policy()
    save_policy(policy, tmp_path)
    assert policy.config.model.virtual_views is None
    _as_older_checkpoint(tmp_path, ("model", "virtual_views"))
    loaded = load_policy(tmp_path, REGISTRY).eval()
    assert loaded.config == policy.config
    with torch.no_grad():
        assert_close(loaded(obs).xyz, policy(obs).xyz, rtol=0, atol=0)
    load_policy_weights(build_policy(tiny_pipeline_config(), REGISTRY), tmp_path)  # e.g. a fine-tuning init

    # a policy that sets the field the checkpoint predates to another value is another architecture
    cfg = tiny_pipeline_config()
    views = VirtualViewsConfig(stages=1)
    virtual = cfg.model_copy(update={"model": cfg.model.model_copy(update={"virtual_views": views})})
    with pytest.raises(WeightsError, match=r"model\.virtual_views: absent \(checkpoint, older than the field\)"):
        load_policy_weights(build_policy(virtual, REGISTRY), tmp_path)

    # a value edited by hand is still caught: the recorded hash covers the stored config
    meta = json.loads((tmp_path / CONFIG_FILE).read_text())
    meta["pipeline"]["model"]["dropout"] = 0.5
    (tmp_path / CONFIG_FILE).write_text(json.dumps(meta))
    with pytest.raises(WeightsError, match=f"{CONFIG_FILE}: config hash .* does not match the recorded"):
        load_config(tmp_path, REGISTRY)
