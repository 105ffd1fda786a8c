"""Loading upstream (transformers) checkpoints from local directories, strictly."""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

from .errors import WeightsError

__all__ = ["from_pretrained_strict", "refused_pickle", "refused_pickle_error"]

_REFUSAL = "Weights only load failed"
"""How ``torch.load(weights_only=True)`` begins its error for a pickle that holds more than tensors."""


def refused_pickle(exc: BaseException | None) -> str | None:
    """What ``torch.load(weights_only=True)`` refused, when ``exc`` or an exception it was raised
    from (timm and transformers re-raise it) is that refusal: the global the pickle would have
    called (``os.system``, ...), or ``"a non-tensor object"``; None for any other error."""
    seen: set[int] = set()
    while exc is not None and id(exc) not in seen:
        seen.add(id(exc))
        text = str(exc)
        if _REFUSAL in text:
            found = re.search(r"GLOBAL ([\w.]+)", text)
            return found.group(1) if found else "a non-tensor object"
        exc = exc.__cause__ or exc.__context__
    return None


def refused_pickle_error(owner: str, file: Path | str, refused: str) -> WeightsError:
    """The error for a pickled weights file that torch refused to unpickle (:func:`refused_pickle`)."""
    return WeightsError(
        f"{owner}: refused to load {file}: the pickle calls {refused}, so unpickling it could run arbitrary "
        "code, and torch.load(weights_only=True) blocked it; nothing was executed. Use safetensors weights "
        "(model.safetensors) instead, converting the .bin only if you trust its source"
    )


def from_pretrained_strict(cls: type, path: Path, *, owner: str, expected: str) -> Any:
    """``cls.from_pretrained(path, local_files_only=True)`` in eval mode, refusing incomplete or
    mismatched checkpoints (transformers would otherwise fill missing weights with random values).

    Raises:
        WeightsError: the load fails, or weights are missing or of another shape; names ``owner``,
            ``path`` and ``expected`` (the architecture the caller wanted). A pickled ``.bin`` that
            ``torch.load(weights_only=True)`` refuses is named with what it would have called.
    """
    try:
        model, info = cls.from_pretrained(path, local_files_only=True, output_loading_info=True)
    except Exception as exc:  # noqa: BLE001 - transformers raises OSError, ValueError, RuntimeError, ...
        refused = refused_pickle(exc)
        if refused is not None:
            pickles = sorted(p.name for p in Path(path).glob("*.bin")) if Path(path).is_dir() else []
            raise refused_pickle_error(owner, Path(path) / pickles[0] if len(pickles) == 1 else path, refused) from None
        detail = f"{type(exc).__name__}: {str(exc)[:300]}"
        raise WeightsError(f"{owner}: cannot load {path} as {expected}: {detail}") from None
    bad = {k: sorted(map(str, info.get(k) or ()))[:5] for k in ("missing_keys", "mismatched_keys")}
    if any(bad.values()):
        raise WeightsError(f"{owner}: {path} does not match {expected}: {bad}")
    return model.eval()
