"""A tiny policy must fit one real demonstration: the keyframe error, not the loss, is asserted.

A broken decoder, frame or target can hide behind a falling loss; the keyframe error cannot. Its
own module (one demo of one task) so that the test suite's processes share the work evenly.
"""

from __future__ import annotations

import pytest

pytestmark = pytest.mark.sim

pytest.importorskip("mani_skill")

TASK = "SA-PickColorCube-v1"


@pytest.fixture(scope="module")
def demos(tmp_path_factory):
    """One demo of variation 0 of the pick task (three keyframes): the demo the frame invariants'
    core set holds for this task (the seeds depend on task, variation and slot only)."""
    from spatialactor_core.sim.demos import generate_demos

    root = tmp_path_factory.mktemp("overfit") / "demos"
    summary = generate_demos(TASK, 1, root, workers=1, variations=[0], progress=False)
    assert summary["units_given_up"] == 0
    return root


@pytest.mark.parametrize(
    ("entry", "steps"),
    [("spatialactor", 100), ("spatialactor-virtual", 100),
     pytest.param("spatialactor-virtual-2stage", 200, marks=pytest.mark.slow)],
)  # fmt: skip
def test_a_tiny_policy_overfits_one_real_demo(catalog, demos, tmp_path, entry, steps):
    """Cameras, and virtual views (the two-stage variant, 3 minutes here, is marked slow: at 100
    steps it reached 2.4 cm and 2.4 deg but one of three gripper states)."""
    from spatialactor_core.checkpoints import load_policy
    from spatialactor_core.data.dataset import KeyframeDataset
    from spatialactor_core.offline import keyframe_errors
    from spatialactor_core.training.trainer import train

    sets = [
        f"data.suite={TASK}", "data.demos_per_task=1", f"train.steps={steps}",
        "train.batch_size=4", "train.lr_reference_batch=4", "train.lr=3e-3", "train.warmup_steps=10",
        "train.aug_translation=0", "train.aug_yaw_deg=0", f"train.checkpoint_every={steps}",
    ]  # fmt: skip
    resolved = catalog.resolve(entry, preset="tiny", sets=sets)
    result = train(catalog, resolved, data_dir=demos, runs_dir=tmp_path / "runs", progress=False,
                   tracking_uri=f"sqlite:///{tmp_path / 'mlflow.db'}")  # fmt: skip
    policy = load_policy(result.checkpoint, catalog.components, catalog.resolve_weights)
    errors = keyframe_errors(policy, KeyframeDataset.for_data(demos, resolved.config.data), None)
    assert errors["keyframes"] == 3
    assert errors["trans_cm"] < 3.0 and errors["within_5cm"] == 1.0, errors
    assert errors["rot_deg"] < 20.0 and errors["gripper_acc"] == 1.0, errors
