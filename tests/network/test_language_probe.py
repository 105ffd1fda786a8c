"""The language probe: a policy that ignores its instruction is told apart from one that reads it."""

from __future__ import annotations

from types import ModuleType, SimpleNamespace

import pytest
import torch

@pytest.fixture
def bench(load_benchmark) -> ModuleType:
    return load_benchmark("language_probe")


class _Scenes:
    """Two demos of one task (red, then blue), two keyframes each; the target of keyframe 0 is the
    named cube: red at x = 0.1, blue at x = 0.3."""

    told = ["pick up the red cube", "pick up the blue cube"]

    def keyframe_index(self) -> list[tuple[str, str, int]]:
        return [("SA-Pick", t, k) for t in self.told for k in (0, 1)]

    def __getitem__(self, i: int) -> dict:
        return {"instruction": self.told[i // 2], "xyz": torch.tensor([0.1 if i < 2 else 0.3, 0.0, 0.0])}


def _collate(items: list[dict]):
    obs = SimpleNamespace(instruction=[it["instruction"] for it in items])
    return obs, {"xyz": torch.stack([it["xyz"] for it in items])}


class _Policy:
    def __init__(self, reads: bool) -> None:
        self.reads = reads

    def predict(self, obs):
        x = [0.1 if ("red" in t or not self.reads) else 0.3 for t in obs.instruction]
        return SimpleNamespace(xyz=torch.tensor([[v, 0.0, 0.0] for v in x]))


@pytest.mark.parametrize(("reads", "moved", "unmoved", "own"), [(True, 20.0, 0.0, 0.0), (False, 0.0, 1.0, 10.0)])
def test_the_probe_moves_the_point_only_for_a_policy_that_reads_its_instruction(bench, monkeypatch, reads, moved,
                                                                                 unmoved, own):  # fmt: skip
    monkeypatch.setattr("spatialactor_core.data.dataset.collate", _collate)
    monkeypatch.setattr(bench, "replace", lambda obs, instruction: SimpleNamespace(instruction=instruction))
    (row,) = bench.probe(_Policy(reads), _Scenes()).values()
    assert row["keyframes"] == 2 and row["instructions"] == 2
    assert row["moved_cm"] == pytest.approx(moved) and row["unmoved"] == unmoved
    assert row["own_error_cm"] == pytest.approx(own)  # median of 0 and 20 cm when the blue cube is ignored
