"""Run locks: at most one process trains and evaluates a run of a shared runs directory.

Table workers (``reproduce --worker``) take the next job no other process holds, so that a fast run
never leaves a core waiting for a slow one; static shards (``--shard``) and a repeated command
wait instead of training the same run twice. The lock is an advisory ``flock`` on
``<runs>/locks/<run>.lock``, released by the kernel when its process ends, killed or not: a crash
leaves nothing to clean up. It needs a file system whose locks work across the processes that share
it (local disks do; NFS does with its lock service).
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import socket
from collections.abc import Iterator
from pathlib import Path

__all__ = ["run_lock"]


@contextlib.contextmanager
def run_lock(runs_dir: Path, run: str, *, wait: bool) -> Iterator[bool]:
    """Hold the lock of ``run`` (a run's ``<entry>-<config hash>``) in ``runs_dir`` for the block.

    Yields True once held; with ``wait=False`` yields False at once when another process holds it
    (the block should then leave the run alone). The lock file names its holder (pid and host)."""
    path = Path(runs_dir) / "locks" / f"{run}.lock"
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "a+") as f:
        try:
            fcntl.flock(f, fcntl.LOCK_EX | (0 if wait else fcntl.LOCK_NB))
        except BlockingIOError:
            yield False
            return
        try:
            f.seek(0)
            f.truncate()
            f.write(f"{os.getpid()} {socket.gethostname()}\n")
            f.flush()
            yield True
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)
