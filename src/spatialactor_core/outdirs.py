"""Output directories, checked before a command does any work: not a file, and writable."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

from .errors import ConfigError

__all__ = ["check_output_dir"]


def _writable(directory: Path) -> OSError | None:
    """None if a file can be created in ``directory`` (tried, then removed), else the error."""
    try:
        fd, name = tempfile.mkstemp(prefix=".write-check-", dir=directory)
    except OSError as exc:
        return exc
    os.close(fd)
    os.unlink(name)
    return None


def check_output_dir(path: str | Path, what: str) -> Path:
    """Check that ``path`` is, or can be created as, a writable directory; creates nothing.

    Args:
        path: the directory a command was given.
        what: how the user named it, for the message (``--out``, ``--runs``, ...).

    Returns:
        ``path`` as a Path.

    Raises:
        ConfigError: ``path`` or a parent of it is a file, or the nearest existing directory is not
            writable; ``what`` and that directory are named.
    """
    path = Path(path)
    probe = path
    while not probe.exists() and probe != probe.parent:
        probe = probe.parent
    if not probe.is_dir():
        which = "" if probe == path else f" ({probe} is a file)"
        raise ConfigError(f"{what} {path} is a file, not a directory{which}; give a directory")
    error = _writable(probe) if os.access(probe, os.W_OK | os.X_OK) else PermissionError("read-only")
    if error is not None:
        reason = error.strerror or str(error)
        raise ConfigError(f"{what} {path}: directory {probe} is not writable ({reason})")
    return path
