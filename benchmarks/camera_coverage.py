"""How many pixels the target 4 cm cube of SA-PickColorCube-v1 covers in each camera of the rig.

Pixels whose unprojected depth lies inside the cube's box (+2 mm) over 10 seeds; median and minimum.

    PYTHONPATH=src .venv/bin/python benchmarks/camera_coverage.py
"""
import numpy as np
from spatialactor_core.sim.demos import make_env
from spatialactor_core.sim.observation import capture, pose_to_base
from spatialactor_core.geometry import unproject_depth
e = make_env("SA-PickColorCube-v1")
counts = {v: [] for v in e.unwrapped.camera_rig.views}
for s in range(10):
    e.reset(seed=s); b = e.unwrapped; o = capture(e)
    c, q = pose_to_base(b, b.target_cube.pose); h = b.cube_half_sizes[0]
    xyz = unproject_depth(o.depth[0], o.intrinsics[0], o.cam_to_world[0]).numpy()  # V,3,H,W
    from transforms3d.quaternions import quat2mat
    R = quat2mat(q)
    for i, v in enumerate(b.camera_rig.views):
        p = xyz[i].reshape(3, -1).T - c
        loc = p @ R
        inside = (np.abs(loc) <= h + 0.002).all(1) & (o.depth[0, i, 0].numpy().reshape(-1) > 0)
        counts[v].append(inside.sum())
print({v: (float(np.median(c)), int(np.min(c))) for v, c in counts.items()})
