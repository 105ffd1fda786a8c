"""Experiment tracking with mlflow: the only module that imports it.

The default store is a local sqlite database in the runs directory; any mlflow tracking URI may be
given instead. An experiment created in a local sqlite store keeps its artifacts in ``mlartifacts/``
beside the database, never in ``./mlruns`` of the working directory. A tracking URI that mlflow
cannot use is a :class:`~spatialactor_core.errors.ConfigError` naming it. Telemetry is switched off.
"""

from __future__ import annotations

import contextlib
import json
import os
import tempfile
import warnings
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

from .errors import ConfigError

__all__ = ["Tracker", "artifact_location", "check_tracking_uri", "default_tracking_uri"]


def default_tracking_uri(runs_dir: Path) -> str:
    """``sqlite:///<runs_dir>/mlflow.db``."""
    return f"sqlite:///{(Path(runs_dir).resolve() / 'mlflow.db')}"


def artifact_location(tracking_uri: str) -> str | None:
    """Where a new experiment of a local sqlite store keeps its artifacts: ``mlartifacts/`` beside
    the database (a ``file://`` URI); None for other stores, whose own default is under their root
    (file stores) or chosen by the server."""
    if not tracking_uri.startswith("sqlite:///"):
        return None
    db = Path(tracking_uri[len("sqlite:///") :]).resolve()
    return (db.parent / "mlartifacts").as_uri()


def _unusable(tracking_uri: str, exc: BaseException) -> ConfigError:
    detail = " ".join(str(exc).split())
    detail = detail if len(detail) <= 300 else detail[:297] + "..."
    return ConfigError(f"mlflow tracking URI {tracking_uri!r} is unusable ({type(exc).__name__}: {detail}); "
                       "use e.g. sqlite:///runs/mlflow.db or http://HOST:PORT")  # fmt: skip


def check_tracking_uri(tracking_uri: str) -> None:
    """Open the store of ``tracking_uri`` once, so that a bad ``--tracking-uri`` fails before any work
    (a local sqlite store is created, as the run would create it).

    Raises:
        ConfigError: mlflow cannot use it; the URI and mlflow's reason are named.
    """
    os.environ.setdefault("MLFLOW_DISABLE_TELEMETRY", "true")
    import mlflow

    try:
        with _store_lock(tracking_uri):
            mlflow.MlflowClient(tracking_uri=tracking_uri).search_experiments(max_results=1)
    except Exception as exc:  # noqa: BLE001 - mlflow raises MlflowException, OSError, SQLAlchemy errors, ...
        raise _unusable(tracking_uri, exc) from None


@contextlib.contextmanager
def _store_lock(tracking_uri: str) -> Iterator[None]:
    """An exclusive file lock beside a local sqlite store while it is created or migrated, so that
    processes sharing a runs directory (table shards, DDP launches) do not race on its schema."""
    if not tracking_uri.startswith("sqlite:///"):
        yield
        return
    import fcntl

    db = Path(tracking_uri[len("sqlite:///") :])
    db.parent.mkdir(parents=True, exist_ok=True)
    with open(f"{db}.lock", "a") as handle:
        fcntl.flock(handle, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(handle, fcntl.LOCK_UN)


def _run_exists(client: Any, run_id: str) -> bool:
    """Whether the store behind ``client`` holds run ``run_id``."""
    from mlflow.exceptions import MlflowException

    try:
        client.get_run(run_id)
    except MlflowException as exc:
        if exc.error_code == "RESOURCE_DOES_NOT_EXIST":
            return False
        raise
    return True


class Tracker:
    """One mlflow run: params, metrics, artifacts; a no-op when ``enabled`` is False (non-zero DDP ranks)."""

    def __init__(
        self,
        *,
        experiment: str,
        run_name: str,
        tracking_uri: str,
        tags: Mapping[str, str],
        run_id: str | None = None,
        enabled: bool = True,
    ) -> None:
        self.enabled = enabled
        self.run_id = run_id
        self.tracking_uri = tracking_uri
        if not enabled:
            return
        os.environ.setdefault("MLFLOW_DISABLE_TELEMETRY", "true")
        import mlflow

        self._mlflow = mlflow
        try:
            with _store_lock(tracking_uri):  # creating a sqlite store is not safe between processes
                client = mlflow.MlflowClient(tracking_uri=tracking_uri)
                exp = client.get_experiment_by_name(experiment)
                exp_id = exp.experiment_id if exp else client.create_experiment(
                    experiment, artifact_location=artifact_location(tracking_uri)
                )
                if run_id is not None and not _run_exists(client, run_id):
                    # a run directory moved here from another store: its checkpoint names a run this one lacks
                    warnings.warn(f"mlflow run {run_id} (run {run_name!r}) is not in {tracking_uri}; "
                                  "logging to a new run there", stacklevel=2)  # fmt: skip
                    run_id = None
                if run_id is None:
                    run = client.create_run(exp_id, run_name=run_name, tags=dict(tags))
                    self.run_id = run.info.run_id
        except ConfigError:
            raise
        except Exception as exc:  # noqa: BLE001 - see check_tracking_uri
            raise _unusable(tracking_uri, exc) from None
        self._client = client

    def log_params(self, params: Mapping[str, Any]) -> None:
        if not self.enabled:
            return
        existing = self._client.get_run(self.run_id).data.params
        for key, value in params.items():
            text = str(value)[:6000]
            if key not in existing:
                self._client.log_param(self.run_id, key, text)

    def log_metrics(self, metrics: Mapping[str, float], step: int) -> None:
        """Log ``metrics`` at ``step`` in one batch, so that a kill never leaves a step half logged."""
        if not self.enabled or not metrics:
            return
        import time

        from mlflow.entities import Metric

        now = int(time.time() * 1000)
        batch = [Metric(key, float(value), now, step) for key, value in metrics.items()]
        self._client.log_batch(self.run_id, metrics=batch, synchronous=True)

    def last_logged_step(self, key: str) -> int:
        """The largest step logged for metric ``key`` in this run (0 if none, or tracking is off): a
        resumed run logs only the steps after it, so that re-run steps are not logged twice."""
        if not self.enabled or self.run_id is None:
            return 0
        return max((m.step for m in self._client.get_metric_history(self.run_id, key)), default=0)

    def log_dict(self, data: Any, name: str) -> None:
        """Write ``data`` as JSON artifact ``name``."""
        if not self.enabled:
            return
        with tempfile.TemporaryDirectory() as tmp:
            path = Path(tmp) / name
            path.write_text(json.dumps(data, indent=2, sort_keys=True))
            self._client.log_artifact(self.run_id, str(path))

    def log_artifact(self, path: Path, subdir: str | None = None) -> None:
        if self.enabled:
            self._client.log_artifact(self.run_id, str(path), subdir)

    def set_tags(self, tags: Mapping[str, str]) -> None:
        if self.enabled:
            for key, value in tags.items():
                self._client.set_tag(self.run_id, key, str(value))

    def finish(self, status: str = "FINISHED") -> None:
        if self.enabled:
            self._client.set_terminated(self.run_id, status=status)
