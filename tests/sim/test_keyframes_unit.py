"""Keyframe rules on a synthetic log (no simulator)."""

from __future__ import annotations

import numpy as np

from spatialactor_core.sim.keyframes import extract_keyframes


def _log():
    # 0-4 at rest (start), 5-9 move to a pre-grasp pose (at rest at 10), 11-14 move down,
    # 15-20 close the gripper (at rest), 21-29 lift with the cube, 30 at rest
    n = 31
    tcp = np.zeros((n, 7))
    tcp[:, 3] = 1.0
    z = np.r_[np.full(5, 0.2), np.linspace(0.2, 0.07, 6), np.linspace(0.07, 0.02, 5)[1:], np.full(6, 0.02), np.linspace(0.02, 0.12, 10)]
    tcp[:, 2] = z
    qvel = np.zeros((n, 7))
    qvel[5:10, 0] = 0.3
    qvel[11:15, 0] = 0.3
    qvel[21:30, 0] = 0.3
    grip = np.r_[np.ones(15), -np.ones(16)]
    cube = np.zeros((n, 1, 7))
    cube[:, 0, 3] = 1
    cube[:, 0, 2] = np.r_[np.full(21, 0.02), z[21:]]  # lifted with the TCP
    return {"tcp": tcp, "qvel": qvel, "gripper": grip, "actors": cube}


def test_rules():
    kfs = extract_keyframes(_log())
    assert [k.index for k in kfs] == [10, 20, 30]
    assert [k.gripper_open for k in kfs] == [True, False, False]
    # approach-to-grasp segment closes the gripper: collisions ignored; carrying the cube: not
    assert [k.ignore_collision for k in kfs] == [False, True, False]
    np.testing.assert_allclose(kfs[-1].xyz, [0, 0, 0.12], atol=1e-6)


def test_push_marks_contact():
    log = _log()
    log["gripper"][:] = -1
    log["actors"][14:, 0, 0] = 0.05  # pushed while the TCP does not carry it
    kfs = extract_keyframes(log)
    assert [k.index for k in kfs] == [10, 20, 30]
    assert not kfs[0].ignore_collision and kfs[1].ignore_collision
