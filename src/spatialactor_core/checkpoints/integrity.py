"""The sha256 digests a checkpoint records for its tensor files, and their check on load."""

from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping
from pathlib import Path

from ..errors import WeightsError

__all__ = ["file_sha256", "recorded_sha256", "verify_sha256"]


def file_sha256(path: Path) -> str:
    """Hex sha256 of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while chunk := f.read(1 << 20):
            h.update(chunk)
    return h.hexdigest()


def verify_sha256(directory: Path, recorded: Mapping[str, str], where: str) -> None:
    """Check the files of ``directory`` against the sha256 digests ``recorded`` (file name -> hex).

    Raises:
        WeightsError: a file is missing or its bytes differ from what was saved; names the file.
    """
    for name, digest in recorded.items():
        path = Path(directory) / name
        try:
            actual = file_sha256(path)
        except OSError as exc:
            raise WeightsError(f"{path}: corrupt or incomplete checkpoint: cannot read it: {exc.strerror}") from None
        if actual != digest:
            raise WeightsError(
                f"{path}: corrupt or incomplete checkpoint: sha256 {actual[:16]}... differs from the "
                f"{digest[:16]}... recorded in {where}"
            )


def recorded_sha256(meta_file: Path) -> dict[str, str]:
    """The digests a JSON metadata file records under ``sha256``; none for a checkpoint older than
    them, or without the file."""
    try:
        meta = json.loads(meta_file.read_text())
    except (OSError, json.JSONDecodeError):
        return {}
    digests = meta.get("sha256", {}) if isinstance(meta, dict) else {}
    return {str(k): str(v) for k, v in digests.items()} if isinstance(digests, dict) else {}
