"""A trained policy as an evaluation policy (``reset`` / ``act``), loaded from a checkpoint path."""

from __future__ import annotations

import warnings
from dataclasses import replace
from pathlib import Path
from typing import Any

import torch

from .errors import WeightsError
from .interfaces.types import Action, Observation
from .workspace import format_bounds, on_faces

__all__ = ["LearnedPolicy", "camera_rig_of", "find_checkpoint", "load_policy"]


def find_checkpoint(path: str | Path) -> Path:
    """A policy checkpoint directory: ``path`` itself, or the latest checkpoint of a run directory.

    Raises:
        WeightsError: neither (the path is named).
    """
    from .training.checkpoints import latest_checkpoint

    path = Path(path)
    if (path / "config.json").is_file():
        return path
    latest = latest_checkpoint(path)
    if latest is not None:
        return latest
    raise WeightsError(f"{path}: not a policy checkpoint (no config.json) nor a run directory (no checkpoints/latest)")


def camera_rig_of(checkpoint: Path) -> dict[str, Any]:
    """The camera rig a checkpoint was trained with: its views and square image size."""
    from .checkpoint import read_checkpoint_config

    model = read_checkpoint_config(checkpoint)[0].get("model", {})
    size = int(model.get("image_size", 128))
    return {"views": tuple(model.get("views", ("front", "left_shoulder", "right_shoulder", "wrist"))), "width": size,
            "height": size}  # fmt: skip


class LearnedPolicy:
    """Runs a :class:`~spatialactor_core.pipeline.SpatialActorPolicy` in evaluation."""

    def __init__(self, policy: torch.nn.Module, device: str | torch.device = "cpu") -> None:
        self.policy = policy.to(device).eval()
        self.device = torch.device(device)
        self.bounds = policy.config.model.workspace_bounds
        self.on_faces = 0
        """Predicted points so far that lie on a face of the workspace box (evaluation reports them)."""

    def reset(self, task: str, instruction: str) -> None:
        """Nothing to reset: the policy is a function of the current observation."""

    def act(self, obs: Observation) -> Action:
        """The action for ``obs``, which the policy checks first (``check_observation``).

        Raises:
            ObservationError: ``obs`` is malformed or does not fit the checkpoint's model config.
        """
        action = self.policy.predict(obs.to(self.device))
        faces = on_faces(action.xyz.cpu().numpy(), self.bounds)
        if faces.any():
            if not self.on_faces:
                warnings.warn(
                    f"predicted point {action.xyz[faces][0].tolist()} lies on a face of model.workspace_bounds="
                    f"{format_bounds(self.bounds)}: the target may lie outside the box the policy searches",
                    stacklevel=2,
                )
            self.on_faces += int(faces.sum())
        return replace(
            action,
            xyz=action.xyz.cpu(),
            quat=action.quat.cpu(),
            gripper_open=action.gripper_open.cpu(),
            ignore_collision=action.ignore_collision.cpu(),
        )


def load_policy(path: str | Path, catalog: Any = None, device: str | None = None) -> LearnedPolicy:
    """Load a checkpoint (or a run directory's latest checkpoint) as an evaluation policy."""
    from .catalog import Catalog
    from .checkpoint import load_policy as load_module

    cat = catalog or Catalog.discover()
    module = load_module(find_checkpoint(path), cat.components, cat.resolve_weights)
    return LearnedPolicy(module, device or ("cuda" if torch.cuda.is_available() else "cpu"))
