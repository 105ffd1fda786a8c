"""Experiment tracking with mlflow: the only module that imports it.

The default store is a local sqlite database in the runs directory; any mlflow tracking URI may be
given instead. Telemetry is switched off.
"""

from __future__ import annotations

import contextlib
import json
import os
import tempfile
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

__all__ = ["Tracker", "default_tracking_uri"]


def default_tracking_uri(runs_dir: Path) -> str:
    """``sqlite:///<runs_dir>/mlflow.db``."""
    return f"sqlite:///{(Path(runs_dir).resolve() / 'mlflow.db')}"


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
        mlflow.set_tracking_uri(tracking_uri)
        with _store_lock(tracking_uri):  # creating a sqlite store is not safe between processes
            exp = mlflow.get_experiment_by_name(experiment)
            exp_id = exp.experiment_id if exp else mlflow.create_experiment(experiment)
            client = mlflow.MlflowClient()
            if run_id is None:
                run = client.create_run(exp_id, run_name=run_name, tags=dict(tags))
                self.run_id = run.info.run_id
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
        if not self.enabled:
            return
        for key, value in metrics.items():
            self._client.log_metric(self.run_id, key, float(value), step=step)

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
