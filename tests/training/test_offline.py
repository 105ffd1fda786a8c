"""Held-out keyframe errors (`spatialactor_core.offline`): exact on known offsets, cached per checkpoint."""

from __future__ import annotations

import json

import pytest
import torch

from spatialactor_core.data.dataset import KeyframeDataset
from spatialactor_core.interfaces import Action
from spatialactor_core.offline import keyframe_errors, quat_angle_deg
from spatialactor_core.rotation import euler_to_quat

from .synthetic import write_dataset


class ShiftedOracle:
    """Predicts the demonstrated keyframe, moved by ``shift`` metres along x and turned ``yaw`` degrees."""

    def __init__(self, dataset: KeyframeDataset, shift: float, yaw: float, flip_gripper: bool = False) -> None:
        self.targets = [dataset[i] for i in range(len(dataset))]
        self.shift, self.yaw, self.flip = shift, yaw, flip_gripper
        self.calls = 0

    def predict(self, obs) -> Action:
        items = self.targets[self.calls : self.calls + obs.rgb.shape[0]]
        self.calls += len(items)
        xyz = torch.stack([it["target_xyz"] for it in items]) + torch.tensor([self.shift, 0.0, 0.0])
        turn = euler_to_quat(torch.tensor([[0.0, 0.0, self.yaw]]))
        quat = torch.stack([_quat_mul(turn[0], it["target_quat"]) for it in items])
        grip = torch.tensor([it["gripper_open"] != self.flip for it in items])
        return Action(xyz=xyz, quat=quat, gripper_open=grip, ignore_collision=torch.zeros(len(items), dtype=torch.bool))


def _quat_mul(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    from spatialactor_core.rotation import matrix_to_quat, quat_to_matrix

    return matrix_to_quat(quat_to_matrix(a) @ quat_to_matrix(b))


def test_quat_angle_is_sign_invariant():
    q = euler_to_quat(torch.tensor([[10.0, -20.0, 30.0]]))
    assert quat_angle_deg(q, -q).item() == pytest.approx(0.0, abs=1e-3)
    r = euler_to_quat(torch.tensor([[0.0, 0.0, 90.0]]))
    one = euler_to_quat(torch.zeros(1, 3))
    assert quat_angle_deg(r, one).item() == pytest.approx(90.0, abs=1e-3)


@pytest.mark.parametrize(("shift", "yaw", "flip"), [(0.0, 0.0, False), (0.03, 20.0, False), (0.08, 0.0, True)])
def test_errors_match_known_offsets(tmp_path, shift, yaw, flip):
    dataset = KeyframeDataset(write_dataset(tmp_path / "demos", episodes=3, keyframes=2))
    result = keyframe_errors(ShiftedOracle(dataset, shift, yaw, flip), dataset, None, batch_size=4)
    assert result["keyframes"] == 6
    assert result["trans_cm"] == pytest.approx(100 * shift, abs=1e-3)
    assert result["within_5cm"] == (1.0 if shift <= 0.05 else 0.0)
    assert result["rot_deg"] == pytest.approx(yaw, abs=0.05)
    assert result["gripper_acc"] == (0.0 if flip else 1.0)


def test_the_first_keyframe_is_scored_apart(tmp_path):
    """A policy that misses only the first keyframe of every demo (the wrong object, the later
    keyframes right from where the demo put the gripper) is within 5 cm on half the keyframes here
    and on none of the first ones."""
    dataset = KeyframeDataset(write_dataset(tmp_path / "demos", episodes=3, keyframes=2))
    first = [k == 0 for _, _, k in dataset.keyframe_index()]
    assert sum(first) == 3

    class MissesTheFirst(ShiftedOracle):
        def predict(self, obs):
            start = self.calls
            action = super().predict(obs)
            miss = torch.tensor(first[start : self.calls]).unsqueeze(-1) * torch.tensor([0.1, 0.0, 0.0])
            return Action(xyz=action.xyz + miss, quat=action.quat, gripper_open=action.gripper_open,
                          ignore_collision=action.ignore_collision)  # fmt: skip

    result = keyframe_errors(MissesTheFirst(dataset, 0.0, 0.0), dataset, None, batch_size=4)
    assert result["within_5cm"] == pytest.approx(0.5) and result["first_within_5cm"] == 0.0
    assert keyframe_errors(ShiftedOracle(dataset, 0.0, 0.0), dataset, None)["first_within_5cm"] == 1.0


def test_noise_reaches_the_policy_and_empty_sets_are_refused(tmp_path):
    dataset = KeyframeDataset(write_dataset(tmp_path / "demos", episodes=1, keyframes=2))
    seen = []

    class Recorder(ShiftedOracle):
        def predict(self, obs):
            seen.append(obs.depth.clone())
            return super().predict(obs)

    keyframe_errors(Recorder(dataset, 0.0, 0.0), dataset, None)
    keyframe_errors(Recorder(dataset, 0.0, 0.0), dataset, "heavy")
    assert not torch.equal(seen[0], seen[1])
    with pytest.raises(ValueError, match="no keyframes"):
        keyframe_errors(Recorder(dataset, 0.0, 0.0), [], None)


def test_offline_eval_run_caches_per_checkpoint(tmp_path):
    from spatialactor_core.offline import offline_eval_run
    from spatialactor_core.training.trainer import train

    from .synthetic import toy_catalog

    catalog = toy_catalog(tmp_path)
    data = write_dataset(tmp_path / "demos", episodes=2, keyframes=2)
    result = train(catalog, catalog.resolve("toy"), data_dir=data, runs_dir=tmp_path / "runs", progress=False)
    first = offline_eval_run(result.checkpoint, result.run_dir, data, "none", catalog)
    assert first["keyframes"] == 4 and first["trans_cm"] >= 0
    cache = result.run_dir / "offline-none.json"
    cached = json.loads(cache.read_text())
    cached["trans_cm"] = -1.0  # a cached result is re-used as long as checkpoint and data match
    cache.write_text(json.dumps(cached))
    assert offline_eval_run(result.checkpoint, result.run_dir, data, "none", catalog)["trans_cm"] == -1.0
    older = {k: v for k, v in cached.items() if k != "first_within_5cm"}  # a cache made before that metric
    cache.write_text(json.dumps(older))
    assert offline_eval_run(result.checkpoint, result.run_dir, data, "none", catalog)["trans_cm"] >= 0
    cache.write_text(json.dumps(cached))
    cached["key"]["checkpoint"] = "step-0000001"
    cache.write_text(json.dumps(cached))
    assert offline_eval_run(result.checkpoint, result.run_dir, data, "none", catalog)["trans_cm"] >= 0


def test_task_mean_reference(tmp_path):
    from spatialactor_core.offline import task_mean_errors

    train_set = KeyframeDataset(write_dataset(tmp_path / "train", episodes=3, keyframes=2))
    xyz = torch.stack([train_set[i]["target_xyz"] for i in range(len(train_set))]).double()
    expected = 100 * (xyz - xyz.mean(0)).norm(dim=-1).mean().item()
    result = task_mean_errors(train_set, train_set)
    assert result["trans_cm"] == pytest.approx(expected, rel=1e-6) and result["tasks"]["SA-Synthetic-v1"]["keyframes"] == 6
    first = torch.tensor([k == 0 for _, _, k in train_set.keyframe_index()])
    near = (xyz - xyz.mean(0)).norm(dim=-1) <= 0.05
    assert result["first_within_5cm"] == pytest.approx(near[first].double().mean().item())

    class Other:
        def target_positions(self):
            return [("SA-Other-v1", xyz) for _, xyz in train_set.target_positions()]

    with pytest.raises(ValueError, match="no training keyframes of SA-Other-v1"):
        task_mean_errors(train_set, Other())
