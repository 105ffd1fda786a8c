"""Loading upstream (transformers) checkpoints from local directories, strictly."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from .errors import WeightsError

__all__ = ["from_pretrained_strict"]


def from_pretrained_strict(cls: type, path: Path, *, owner: str, expected: str) -> Any:
    """``cls.from_pretrained(path, local_files_only=True)`` in eval mode, refusing incomplete or
    mismatched checkpoints (transformers would otherwise fill missing weights with random values).

    Raises:
        WeightsError: the load fails, or weights are missing or of another shape; names ``owner``,
            ``path`` and ``expected`` (the architecture the caller wanted).
    """
    try:
        model, info = cls.from_pretrained(path, local_files_only=True, output_loading_info=True)
    except Exception as exc:  # noqa: BLE001 - transformers raises OSError, ValueError, RuntimeError, ...
        detail = f"{type(exc).__name__}: {str(exc)[:300]}"
        raise WeightsError(f"{owner}: cannot load {path} as {expected}: {detail}") from None
    bad = {k: sorted(map(str, info.get(k) or ()))[:5] for k in ("missing_keys", "mismatched_keys")}
    if any(bad.values()):
        raise WeightsError(f"{owner}: {path} does not match {expected}: {bad}")
    return model.eval()
