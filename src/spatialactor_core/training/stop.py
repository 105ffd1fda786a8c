"""Stopping a run when asked: SIGTERM (a scheduler preempting the job, ``kill``, ``docker stop``)
ends training after the step in progress, with a checkpoint of that step, so that the resumed run
loses nothing and continues exactly as the uninterrupted one would have (every draw of a step is
seeded by its number)."""

from __future__ import annotations

import signal
import threading
from types import FrameType
from typing import Any

import torch

__all__ = ["StopRequest"]


class StopRequest:
    """Between :meth:`install` and :meth:`restore`, SIGTERM sets :attr:`requested` instead of
    ending the process.

    The handler is installed only in the main thread (Python delivers signals there) and the one
    it replaced comes back on restore. Under DDP, :meth:`agreed` makes every process stop at the
    same step: one that got the signal stops them all."""

    def __init__(self) -> None:
        self.requested: signal.Signals | None = None
        self._previous: Any = None
        self._installed = False

    def _handle(self, signum: int, frame: FrameType | None) -> None:
        self.requested = signal.Signals(signum)

    def install(self) -> StopRequest:
        """Catch SIGTERM from now on (in the main thread; elsewhere nothing changes)."""
        if threading.current_thread() is threading.main_thread():
            self._previous = signal.signal(signal.SIGTERM, self._handle)
            self._installed = True
        return self

    def restore(self) -> None:
        """Give SIGTERM back to the handler it had before :meth:`install`."""
        if self._installed:
            signal.signal(signal.SIGTERM, self._previous)
            self._installed = False

    def agreed(self, world: int, device: torch.device) -> bool:
        """Whether to stop after this step: the signal seen by this process, or under DDP by any."""
        if world == 1:
            return self.requested is not None
        import torch.distributed as dist

        flag = torch.tensor([1.0 if self.requested is not None else 0.0], device=device)
        dist.all_reduce(flag, op=dist.ReduceOp.MAX)
        stop = flag.item() > 0
        if stop and self.requested is None:  # another process got it
            self.requested = signal.SIGTERM
        return stop
