"""Built-in weights resolver: a reference's own path, then the directories of ``SPATIALACTOR_WEIGHTS``.

It is asked last (``trylast``), after every plugin's resolver. Nothing is downloaded. ``SPATIALACTOR_WEIGHTS`` is a ``os.pathsep``-separated list of directories;
a reference named ``org/model`` is looked up there as ``org/model``, ``org--model`` and ``model``.
"""

from __future__ import annotations

import os
from pathlib import Path

from spatialactor_core.config.base import WeightsRef
from spatialactor_core.errors import WeightsError
from spatialactor_core.hookspecs import hookimpl

WEIGHTS_ENV = "SPATIALACTOR_WEIGHTS"


def candidate_dirs(ref: WeightsRef) -> list[Path]:
    """Where ``ref`` is looked for, in order."""
    out: list[Path] = []
    if ref.path is not None:
        out.append(Path(ref.path).expanduser())
    names = [ref.name, ref.name.replace("/", "--"), ref.name.rsplit("/", 1)[-1]]
    for root in filter(None, os.environ.get(WEIGHTS_ENV, "").split(os.pathsep)):
        out.extend(Path(root).expanduser() / n for n in dict.fromkeys(names))
    return out


@hookimpl(trylast=True)
def spatialactor_resolve_weights(ref: WeightsRef) -> Path:
    """Return the first existing candidate directory. Asked after every other resolver, so finding
    nothing is the final answer: an error that says where it looked.

    Raises:
        WeightsError: an explicit but missing path, or no candidate directory exists.
    """
    if ref.path is not None and not Path(ref.path).expanduser().is_dir():
        raise WeightsError(f"weights {ref.name!r}: directory {ref.path} does not exist")
    candidates = candidate_dirs(ref)
    for path in candidates:
        if path.is_dir():
            return path
    looked = ", ".join(str(p) for p in candidates) or f"nowhere (set {WEIGHTS_ENV} or weights.path)"
    raise WeightsError(f"weights {ref.name!r} not found locally; looked in: {looked}")
