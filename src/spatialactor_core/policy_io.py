"""A trained policy as an evaluation policy (``reset`` / ``act``), loaded through :mod:`.checkpoints`."""

from __future__ import annotations

import warnings
from dataclasses import replace
from pathlib import Path
from typing import Any

import torch

from .catalog import Catalog
from .checkpoints import find_checkpoint, load_policy, read_model_config
from .interfaces.types import Action, Observation
from .pipeline import SpatialActorPolicy
from .workspace import format_bounds, on_faces

__all__ = ["LearnedPolicy", "camera_rig_for", "camera_rig_of"]


def camera_rig_for(model: Any) -> dict[str, Any]:
    """The camera rig a model config (``pipeline.model``) sees: its views and square image size."""
    return {"views": model.views, "width": model.image_size, "height": model.image_size}


def camera_rig_of(checkpoint: Path) -> dict[str, Any]:
    """The camera rig a checkpoint was trained with: its views and square image size."""
    return camera_rig_for(read_model_config(checkpoint))


class LearnedPolicy:
    """Runs a :class:`~spatialactor_core.pipeline.SpatialActorPolicy` in evaluation."""

    def __init__(self, policy: SpatialActorPolicy, device: str | torch.device = "cpu") -> None:
        self.policy = policy.to(device).eval()
        self.device = torch.device(device)
        self.bounds = policy.config.model.workspace_bounds
        self.on_faces = 0
        """Predicted points so far that lie on a face of the workspace box (evaluation reports them)."""

    @classmethod
    def load(cls, path: str | Path, catalog: Catalog | None = None, device: str | None = None) -> LearnedPolicy:
        """A checkpoint (or a run directory's latest checkpoint) as an evaluation policy, its kinds
        from ``catalog`` (default: every installed plugin) and on ``device`` (default: cuda if any).

        Raises:
            WeightsError: not a checkpoint nor a run directory, or a corrupt one (see
                :func:`~spatialactor_core.checkpoints.load_policy`).
        """
        cat = catalog or Catalog.discover()
        module = load_policy(find_checkpoint(path), cat.components, cat.resolve_weights)
        return cls(module, device or ("cuda" if torch.cuda.is_available() else "cpu"))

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

