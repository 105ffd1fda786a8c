"""Multi-process training through torchrun: 2 CPU processes with the gloo backend."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap

import torch
from safetensors.torch import load_file

from ..core.fakeplugin import make_distribution
from .synthetic import REGISTRY, write_dataset

# The test kinds of spatialactor_core.testing, exposed as an installed plugin for the subprocesses.
KINDS_PLUGIN = """
from spatialactor_core.testing import TESTING_PLUGIN

spatialactor_register_components = TESTING_PLUGIN.spatialactor_register_components
"""


def test_torchrun_two_cpu_processes(tmp_path):
    data = write_dataset(tmp_path / "demos")
    registry = tmp_path / "registry.yaml"
    registry.write_text(textwrap.dedent(REGISTRY))
    plugin_root = make_distribution(tmp_path / "plugin", "sa-test-kinds", "sa_test_kinds", KINDS_PLUGIN)
    env = {
        **os.environ,
        "PYTHONPATH": os.pathsep.join([str(plugin_root), os.environ.get("PYTHONPATH", "")]),
        "OMP_NUM_THREADS": "1",
    }
    cmd = [
        sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node", "2",
        "-m", "spatialactor_core.cli", "--registry", str(registry), "train", "toy",
        "--set", "train.steps=3", "--data", str(data), "--runs", str(tmp_path / "runs"),
    ]  # fmt: skip
    out = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=600)
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-3000:]
    ckpt = next((tmp_path / "runs").glob("toy-*/checkpoints/step-0000003"))
    state = json.loads((ckpt / "state.json").read_text())
    assert state["world_size"] == 2 and len(state["losses"]) == 3
    weights = load_file(str(ckpt / "model.safetensors"))
    assert all(torch.isfinite(v).all() for v in weights.values())
