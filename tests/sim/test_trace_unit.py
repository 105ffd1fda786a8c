"""The keyframe comparison of ``spatialactor trace`` on synthetic keyframes, and the demo manifest's
rig comparison (no simulator)."""

from __future__ import annotations

import numpy as np
import pytest

from spatialactor_core.sim.keyframes import Keyframe
from spatialactor_core.sim.trace import _gripper_angle_deg, compare_keyframes

DOWN = np.array([0.0, 1.0, 0.0, 0.0])  # TCP z axis pointing at the floor (wxyz)


def _yawed(q: np.ndarray, deg: float) -> np.ndarray:
    """``q`` followed by a turn of ``deg`` about its own z axis."""
    from transforms3d.quaternions import qmult

    a = np.radians(deg) / 2
    return qmult(q, [np.cos(a), 0.0, 0.0, np.sin(a)])


def _kf(i: int, xyz, quat=DOWN, open_: bool = True) -> Keyframe:
    return Keyframe(index=i, xyz=np.asarray(xyz, float), quat=np.asarray(quat, float), gripper_open=open_,
                    ignore_collision=False)  # fmt: skip


def _act(xyz, quat=DOWN, open_: bool = True) -> dict:
    return {"xyz": list(xyz), "quat": list(quat), "gripper_open": open_, "status": "ok"}


@pytest.mark.parametrize("deg, expected", [(0, 0), (30, 30), (90, 90), (150, 30), (180, 0), (-170, 10)])
def test_the_rotation_error_forgives_the_parallel_grippers_half_turn(deg, expected):
    assert _gripper_angle_deg(_yawed(DOWN, deg), DOWN) == pytest.approx(expected, abs=1e-4)


def test_an_episode_that_follows_its_demo_never_leaves_it():
    demo = [_kf(5, [0.5, 0.0, 0.07]), _kf(9, [0.5, 0.0, 0.02], open_=False)]
    acts = [_act([0.51, 0.0, 0.07], _yawed(DOWN, 180)), _act([0.5, 0.01, 0.02], open_=False), _act([0.9, 0, 0.3])]
    out = compare_keyframes(acts, demo)
    assert out["left_at"] is None and out["reason"] is None
    assert [r["translation_cm"] for r in out["keyframes"]] == [1.0, 1.0]  # only the demo's keyframes are compared


@pytest.mark.parametrize(
    "second, where",
    [
        (_act([0.5, 0.2, 0.02], open_=False), (1, "translation")),
        (_act([0.5, 0.0, 0.02], _yawed(DOWN, 60), open_=False), (1, "rotation")),
        (_act([0.5, 0.0, 0.02], open_=True), (1, "gripper")),
    ],
)
def test_the_first_keyframe_outside_a_tolerance_is_where_the_episode_left(second, where):
    demo = [_kf(5, [0.5, 0.0, 0.07]), _kf(9, [0.5, 0.0, 0.02], open_=False)]
    out = compare_keyframes([_act([0.5, 0.0, 0.07]), second], demo)
    assert (out["left_at"], out["reason"]) == where
    # a wrong first keyframe is where it left, whatever follows
    out = compare_keyframes([_act([0.7, 0.0, 0.07]), second], demo)
    assert (out["left_at"], out["reason"]) == (0, "translation")


def test_a_demo_manifests_rig_is_compared_as_cameras_not_as_json():
    """A re-run with the default rig spelled out (views as a list, as json writes them) resumes a demo
    set made with the default (``camera_rig: null``); another size or view list does not."""
    from spatialactor_core.sensors import CAMERA_NAMES
    from spatialactor_core.sim.demos import _same_rig

    spelled = {"views": list(CAMERA_NAMES), "width": 128, "height": 128}
    assert _same_rig(None, spelled) and _same_rig(spelled, {**spelled, "views": tuple(CAMERA_NAMES)})
    assert not _same_rig(None, {**spelled, "width": 96, "height": 96})
    assert not _same_rig(spelled, {**spelled, "views": list(CAMERA_NAMES[:3])})
