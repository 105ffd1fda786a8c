"""Run records: what a table needs of a finished run, small enough to commit.

A cpu-scale table is tens of runs of tens of minutes: more than one machine's life. Checkpoints do
not belong in git, but a table needs only each run's evaluations (every episode's outcome) and its
held-out keyframe errors. :class:`RunRecords` keeps those, with where and from which commit they
came, in a directory of json files (``<root>/<entry>-<config hash>-r<demo recipe>/``), and
``reproduce --records DIR`` re-uses a recorded evaluation instead of training and evaluating the
run again. A record is re-used only for the same run (entry, config hash, and the training demos'
:attr:`~spatialactor_core.data.dataset.KeyframeDataset.recipe`: which demos, by seed, not the
floating-point results of the machine that simulated them), the same evaluation protocol (its
hash) and noise level, the same held-out demos (their recipe) and the same pretrained weights (the
sha256 of the weight files the config resolves); anything else is trained and evaluated afresh.
"""

from __future__ import annotations

import datetime
import hashlib
import json
import subprocess
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..atomic import atomic_write_text
from ..errors import ConfigError

__all__ = ["RunRecords", "code_commit", "weights_digests"]


def code_commit() -> str | None:
    """The git commit of the checkout this package runs from (``+dirty`` with uncommitted changes
    to tracked files); None outside a git checkout."""
    here = Path(__file__).resolve().parent
    try:
        head = subprocess.run(["git", "-C", str(here), "rev-parse", "HEAD"], capture_output=True, text=True, check=True)
        dirty = subprocess.run(["git", "-C", str(here), "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, check=True)  # fmt: skip
    except (OSError, subprocess.CalledProcessError):
        return None
    return head.stdout.strip() + ("+dirty" if dirty.stdout.strip() else "")


WEIGHT_FILES = (".safetensors", ".bin", ".pt", ".pth", ".ckpt")
"""What :func:`weights_digests` hashes: the weight files at the top of a weights directory, not its
cards, readmes or the caches and training state a pre-training run leaves beside them (which carry
timings and differ from machine to machine for the same weights)."""


def weights_digests(catalog: Any, pipeline: dict[str, Any]) -> dict[str, str]:
    """``{weights name: sha256 over its weight files}`` of every ``weights`` reference in a pipeline
    config dump (random-init components have none).

    Raises:
        WeightsError: a reference resolves to no local directory. A record matches only the weights
            it was made with, so a digest left out would match a record of a random-init run (or no
            record at all) without a word; building the policy would fail on the same reference.
    """
    from ..config.base import WeightsRef
    from ..errors import WeightsError

    refs: dict[str, WeightsRef] = {}

    def walk(node: Any) -> None:
        if isinstance(node, dict):
            for key, value in node.items():
                if key == "weights" and isinstance(value, dict) and "name" in value:
                    ref = WeightsRef.model_validate(value)
                    refs[ref.name] = ref
                else:
                    walk(value)
        elif isinstance(node, list):
            for value in node:
                walk(value)

    walk(pipeline)
    out = {}
    for name, ref in sorted(refs.items()):
        try:
            root = Path(catalog.resolve_weights(ref))
        except WeightsError as e:
            raise WeightsError(f"{e}: the run records are matched by the digests of the pretrained weights "
                               f"they were made with, so {ref.name!r} must be found here (its `path`, or a "
                               "directory named after it under SPATIALACTOR_WEIGHTS)") from None  # fmt: skip
        digest = hashlib.sha256()
        for f in sorted(p for p in root.iterdir() if p.is_file() and p.name.endswith(WEIGHT_FILES)):
            digest.update(f.name.encode())
            digest.update(f.read_bytes())
        out[name] = digest.hexdigest()
    return out


@dataclass(frozen=True)
class RunRecords:
    """A directory of run records: ``<root>/<run>/eval-<noise>-<eval hash>.json`` (the evaluation's
    ``results.json``: config, every episode, summary) and ``<root>/<run>/offline-<noise>-r<held-out
    recipe>.json`` (keyframe errors), each with a ``provenance`` block: the code commit, the
    machine, the date, the run directory it was measured in, the training steps, the final loss and
    the pretrained weights' digests."""

    root: Path

    def _path(self, run: str, name: str) -> Path:
        return Path(self.root) / run / f"{name}.json"

    def _load(self, path: Path, weights: dict[str, str]) -> dict[str, Any] | None:
        if not path.is_file():
            return None
        try:
            record = json.loads(path.read_text())
        except json.JSONDecodeError as e:
            raise ConfigError(f"{path}: not a readable run record ({e}); delete it to re-run that evaluation") from None
        if record.get("provenance", {}).get("weights", {}) != weights:
            return None  # trained on other pretrained weights: not this run
        return record

    def load_eval(self, run: str, noise: str, eval_hash: str, weights: dict[str, str]) -> dict[str, Any] | None:
        """The recorded evaluation (``results.json`` contents plus ``provenance``), or None."""
        return self._load(self._path(run, f"eval-{noise}-{eval_hash[:8]}"), weights)

    def load_offline(self, run: str, noise: str, heldout: str, weights: dict[str, str]) -> dict[str, Any] | None:
        """The recorded held-out keyframe errors (``heldout``: the held-out demos' recipe), or None."""
        return self._load(self._path(run, f"offline-{noise}-r{heldout[:8]}"), weights)

    def recipes(self, run_prefix: str) -> list[str]:
        """The training-demo recipes (their first 8 characters) under which the run ``<entry>-<config
        hash>`` is recorded."""
        return sorted(d.name.rsplit("-r", 1)[1] for d in Path(self.root).glob(f"{run_prefix}-r*") if d.is_dir())

    def load_on_any_demos(
        self, run_prefix: str, noise: str, eval_hash: str, weights: dict[str, str]
    ) -> tuple[dict[str, Any] | None, dict[str, Any] | None]:
        """The recorded evaluation of ``<entry>-<config hash>`` at ``noise`` under whichever training
        demos it was recorded on, and that record's held-out keyframe errors at ``noise`` (on any
        held-out demos), each None when missing: what a machine without the demos can tell."""
        for recipe in self.recipes(run_prefix):
            run = f"{run_prefix}-r{recipe}"
            if (found := self.load_eval(run, noise, eval_hash, weights)) is not None:
                heldout = sorted(p.stem.rsplit("-r", 1)[1] for p in (Path(self.root) / run).glob(f"offline-{noise}-r*.json"))
                return found, self.load_offline(run, noise, heldout[-1], weights) if heldout else None
        return None, None

    def save_eval(self, run: str, noise: str, eval_hash: str, results: Path, provenance: dict[str, Any]) -> Path:
        """Record an evaluation from its ``results.json`` (atomically)."""
        payload = {**json.loads(Path(results).read_text()), "provenance": _stamped(provenance)}
        return self._write(self._path(run, f"eval-{noise}-{eval_hash[:8]}"), payload)

    def save_offline(
        self, run: str, noise: str, heldout: str, errors: dict[str, Any], provenance: dict[str, Any]
    ) -> Path:
        """Record held-out keyframe errors (atomically); the machine-local cache key is dropped."""
        payload = {**{k: v for k, v in errors.items() if k != "key"}, "provenance": _stamped(provenance)}
        return self._write(self._path(run, f"offline-{noise}-r{heldout[:8]}"), payload)

    def amend_offline(self, path: Path, errors: dict[str, Any], *, tolerance: float = 1e-6) -> list[str]:
        """Add to the offline record at ``path`` the metrics it lacks (a metric added after it was
        recorded), taken from ``errors``: :func:`~spatialactor_core.offline.keyframe_errors` of the
        same checkpoint, held-out demos and noise, recomputed. Every metric the record has must come
        out the same within ``tolerance`` (the noise is seeded), suite-wide and per task; otherwise
        this is not the recorded measurement and nothing is written (:class:`ConfigError`). Returns
        the metrics added; ``provenance.amended`` says which, from which commit, when."""
        record = json.loads(Path(path).read_text())
        pairs = [(record, errors, "suite")] + [(t, errors["tasks"].get(name, {}), name) for name, t in record["tasks"].items()]
        for mine, theirs, where in pairs:
            for key, value in mine.items():
                if isinstance(value, (int, float)) and not isinstance(value, bool):
                    if key not in theirs or abs(float(theirs[key]) - float(value)) > tolerance * max(1.0, abs(value)):
                        raise ConfigError(f"{path}: {where} {key} recomputed as {theirs.get(key)}, recorded {value}: "
                                          "not the recorded measurement (other checkpoint, demos or noise)")  # fmt: skip
        added = sorted(k for k in errors if k not in record and k not in ("key", "tasks"))
        for name, task in record["tasks"].items():
            task.update({k: v for k, v in errors["tasks"][name].items() if k not in task})
        if not added:
            return []
        record.update({k: errors[k] for k in added})
        date = datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")
        record["provenance"].setdefault("amended", []).append({"metrics": added, "commit": code_commit(), "date": date})
        self._write(Path(path), record)
        return added

    def save_recipe(self, listing: dict[str, Any], recipe: str) -> Path:
        """``<root>/recipes/r<recipe[:8]>.json``: the demos a recipe names
        (:meth:`~spatialactor_core.data.dataset.KeyframeDataset.recipe_listing`), written once, so
        that a machine whose demos come out otherwise can say which differ."""
        path = Path(self.root) / "recipes" / f"r{recipe[:8]}.json"
        if not path.is_file():
            self._write(path, {"recipe": recipe, **listing})
        return path

    def demo_seeds(self, generation: dict[str, Any]) -> dict[tuple[str, int, int], int]:
        """``{(task, variation, slot): seed}`` of the demos the records were made on, for a demo set
        generated with ``generation`` (the manifest's ``format``, ``seed0``, ``camera_rig`` and
        ``exact``): from the saved recipe listings with those fields, the one most records name
        (runs trained on it, held-out errors measured on it; ties go to the smaller recipe id). Empty
        when no listing matches. :func:`~spatialactor_core.sim.demos.generate_demos` tries these
        seeds first (``seeds_like``), so that a machine on which a borderline plan fails or succeeds
        otherwise still makes the demos the records name."""
        from ..data.dataset import generation_of
        from ..sim.episode_store import parse_episode_name

        root = Path(self.root)
        wanted = generation_of(generation)
        best: tuple[int, str, list] | None = None
        for path in sorted((root / "recipes").glob("r*.json")):
            try:
                saved = json.loads(path.read_text())
                manifest, episodes = saved["manifest"], saved["episodes"]
            except (json.JSONDecodeError, KeyError, TypeError) as e:
                raise ConfigError(f"{path}: not a readable recipe listing ({e}); delete it or restore it from git") from None
            if generation_of(manifest) != wanted:
                continue
            rid = path.stem[1:]
            uses = sum(1 for d in root.glob(f"*-r{rid}") if d.is_dir()) + sum(1 for _ in root.glob(f"*/offline-*-r{rid}.json"))
            if best is None or uses > best[0]:
                best = (uses, rid, episodes)
        if best is None:
            return {}
        seeds = {}
        for task, name, *_ in best[2]:
            try:
                variation, slot, seed = parse_episode_name(name)
            except ValueError as e:
                raise ConfigError(f"recipe listing r{best[1]}: {e}") from None
            seeds[(task, variation, slot)] = seed
        return seeds

    def recipe_mismatch(self, run_prefix: str, listing: dict[str, Any], recipe: str) -> str | None:
        """When this run (``<entry>-<config hash>``) is recorded only under other demo recipes: a
        sentence naming them and, where their listing was saved, how this machine's demos differ
        (episodes only there or only here, keyframe counts, generation fields). None otherwise."""
        root = Path(self.root)
        others = self.recipes(run_prefix)
        if not others or recipe[:8] in others:
            return None
        here = {(t, n): k for t, n, k in listing["episodes"]}
        parts = []
        for other in others:
            path = root / "recipes" / f"r{other}.json"
            if not path.is_file():
                parts.append(f"r{other} (its demos were not listed)")
                continue
            saved = json.loads(path.read_text())
            there = {(t, n): k for t, n, k in saved["episodes"]}
            only_there, only_here = sorted(set(there) - set(here)), sorted(set(here) - set(there))
            counts = sorted(e for e in set(here) & set(there) if here[e] != there[e])
            fields = sorted(k for k in {**saved["manifest"], **listing["manifest"]}
                            if saved["manifest"].get(k) != listing["manifest"].get(k))  # fmt: skip
            said = [f"{len(only_there)} demos only there (first: {'/'.join(only_there[0])})" if only_there else "",
                    f"{len(only_here)} only here (first: {'/'.join(only_here[0])})" if only_here else "",
                    f"{len(counts)} with other keyframe counts (first: {'/'.join(counts[0])}, {there[counts[0]]} "
                    f"there, {here[counts[0]]} here)" if counts else "",
                    f"generation fields {fields}" if fields else ""]  # fmt: skip
            parts.append(f"r{other}: " + ("; ".join(x for x in said if x) or "the same demos listed"))
        return (f"{run_prefix} is recorded under {root} only for other training demos than these (recipe "
                f"r{recipe[:8]}): " + ", ".join(parts) + ". It is trained and evaluated again; generate the "
                "demos as the records' commit did to re-use them.")  # fmt: skip

    @staticmethod
    def _write(path: Path, payload: dict[str, Any]) -> Path:
        path.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_text(path, json.dumps(payload, indent=1, sort_keys=True, default=str) + "\n")
        return path


def _stamped(provenance: dict[str, Any]) -> dict[str, Any]:
    from .report import machine

    date = datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")
    return {"commit": code_commit(), "machine": machine(), "date": date, **provenance}
