"""The torch device a command runs on, checked before any work."""

from __future__ import annotations

from typing import Any

from .errors import ConfigError

__all__ = ["resolve_device"]

KNOWN = ("cpu", "cuda", "cuda:N", "mps")


def resolve_device(text: str | None, *, flag: str = "--device") -> Any:
    """``text`` as a ``torch.device`` that exists here; None: cuda if available, else cpu.

    Raises:
        ConfigError: ``text`` is no torch device, or names a GPU this machine lacks; ``flag`` and the
            value are named, with what is available.
    """
    import torch

    if text is None:
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    try:
        dev = torch.device(text)
    except (RuntimeError, ValueError, TypeError):
        raise ConfigError(f"{flag} {text!r} is not a torch device; use one of {', '.join(KNOWN)}") from None
    if dev.type == "cuda":
        if not torch.cuda.is_available():
            raise ConfigError(f"{flag} {text!r}: no CUDA GPU is available on this machine "
                              f"(torch {torch.__version__}); use {flag} cpu")  # fmt: skip
        count = torch.cuda.device_count()
        if dev.index is not None and dev.index >= count:
            raise ConfigError(f"{flag} {text!r}: this machine has {count} CUDA GPU(s), cuda:0 to cuda:{count - 1}")
    elif dev.type == "mps":
        if not torch.backends.mps.is_available():
            raise ConfigError(f"{flag} {text!r}: MPS is not available on this machine; use {flag} cpu")
    elif dev.type != "cpu":
        raise ConfigError(f"{flag} {text!r}: unsupported device type {dev.type!r}; use one of {', '.join(KNOWN)}")
    return dev
