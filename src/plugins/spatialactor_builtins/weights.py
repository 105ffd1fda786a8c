"""Built-in weights resolver: a reference's own path, then the directories of ``SPATIALACTOR_WEIGHTS``.

Nothing is downloaded. ``SPATIALACTOR_WEIGHTS`` is a ``os.pathsep``-separated list of directories;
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


@hookimpl
def spatialactor_resolve_weights(ref: WeightsRef) -> Path | None:
    """Return the first existing candidate directory; an explicit but missing path is an error."""
    if ref.path is not None and not Path(ref.path).expanduser().is_dir():
        raise WeightsError(f"weights {ref.name!r}: directory {ref.path} does not exist")
    for path in candidate_dirs(ref):
        if path.is_dir():
            return path
    return None
