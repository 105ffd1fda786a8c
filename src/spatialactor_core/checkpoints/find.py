"""Finding checkpoints: a run directory's newest complete checkpoint, or a checkpoint path itself."""

from __future__ import annotations

import warnings
from pathlib import Path

from ..errors import WeightsError
from .policy import CONFIG_FILE
from .training import LATEST_FILE, STEP_DIR, has_files, is_complete

__all__ = ["find_checkpoint", "latest_checkpoint"]


def latest_checkpoint(run_dir: Path) -> Path | None:
    """The newest complete checkpoint directory of ``run_dir``, or None.

    ``checkpoints/latest`` names it. It is trusted when its directory holds the four files (loading
    verifies their sha256); a complete checkpoint of a later step (killed before ``latest`` was
    replaced) wins over it. When ``latest`` is missing, is not a checkpoint name or names an
    incomplete directory, the newest complete ``step-*`` directory is taken, with a warning.
    """
    root = Path(run_dir) / "checkpoints"
    named = _read_pointer(root)
    steps = {int(m[1]): p for p in root.glob("step-*") if (m := STEP_DIR.fullmatch(p.name)) and p.is_dir()}
    for _, path in sorted(steps.items(), reverse=True):
        if path.name == named and has_files(path):
            return path
        if is_complete(path):
            said = f"names {named!r}" if named else "is missing or not a checkpoint name"
            warnings.warn(f"{root / LATEST_FILE} {said}; using {path.name}, the newest complete checkpoint", stacklevel=2)
            return path
    return None


def find_checkpoint(path: str | Path) -> Path:
    """A policy checkpoint directory: ``path`` itself, or the latest checkpoint of a run directory.

    Raises:
        WeightsError: neither (the path is named).
    """
    path = Path(path)
    if (path / CONFIG_FILE).is_file():
        return path
    latest = latest_checkpoint(path)
    if latest is not None:
        return latest
    raise WeightsError(f"{path}: not a policy checkpoint (no config.json) nor a run directory (no checkpoints/latest)")


def _read_pointer(root: Path) -> str | None:
    """The checkpoint name ``latest`` holds, or None when it is missing or not a checkpoint name."""
    try:
        name = (root / LATEST_FILE).read_text().strip()
    except (OSError, UnicodeDecodeError):
        return None
    return name if STEP_DIR.fullmatch(name) else None
