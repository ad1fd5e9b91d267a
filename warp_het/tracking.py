"""MLflow tracking: the store, runs that survive crashes, and metric logging off the hot path.

Only the learner process talks to MLflow. The default store is `sqlite:///mlruns/mlflow.db`
with artifacts under `mlruns/artifacts` (MLflow 3.x rejects the old `./mlruns` file store);
`MLFLOW_TRACKING_URI` or an explicit URI (e.g. `http://127.0.0.1:5000`) points elsewhere.

Metrics go through `MetricLogger`: a background thread that sends them in `log_batch` calls,
so a training iteration never waits for the database or the network.
"""

from __future__ import annotations

import os
import queue
import socket
import threading
import time
from pathlib import Path

DEFAULT_TRACKING_URI = "sqlite:///mlruns/mlflow.db"
DEFAULT_EXPERIMENT = "warp-het-curriculum"
_HOST_TAG, _PID_TAG = "warp_het.host", "warp_het.pid"


def resolve_tracking_uri(uri: str | None = None) -> str:
    """`uri`, else $MLFLOW_TRACKING_URI, else the project's sqlite store (its folder is created)."""
    uri = uri or os.environ.get("MLFLOW_TRACKING_URI") or DEFAULT_TRACKING_URI
    if uri.startswith("sqlite:///"):
        path = Path(uri[len("sqlite:///"):])
        path.parent.mkdir(parents=True, exist_ok=True)
    elif "://" not in uri:
        raise ValueError(f"--tracking-uri must be a URI such as {DEFAULT_TRACKING_URI} or http://host:port, got {uri!r}")
    return uri


def artifact_root(uri: str) -> str | None:
    """Artifact location for new experiments: next to a sqlite store, else the server's default."""
    if uri.startswith("sqlite:///"):
        db = Path(uri[len("sqlite:///"):]).resolve()
        return (db.parent / "artifacts").as_uri()
    return None


def client_for(uri: str):
    import mlflow
    from mlflow.tracking import MlflowClient

    mlflow.set_tracking_uri(uri)
    return MlflowClient(tracking_uri=uri)


def experiment_id(client, name: str, uri: str) -> str:
    """The id of experiment `name`, created (with artifacts beside a sqlite store) if missing."""
    experiment = client.get_experiment_by_name(name)
    if experiment is not None:
        return experiment.experiment_id
    return client.create_experiment(name, artifact_location=artifact_root(uri))


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def close_stale_runs(client, exp_id: str) -> list[str]:
    """Marks KILLED the RUNNING runs whose process (same host, recorded pid) no longer exists."""
    closed = []
    host = socket.gethostname()
    for run in client.search_runs([exp_id], filter_string="attributes.status = 'RUNNING'", max_results=1000):
        tags = run.data.tags
        if tags.get(_HOST_TAG) != host:
            continue
        try:
            pid = int(tags.get(_PID_TAG, "-1"))
        except ValueError:
            pid = -1
        if pid == os.getpid() or (pid > 0 and _pid_alive(pid)):
            continue
        client.set_tag(run.info.run_id, "warp_het.closed_reason", "process gone at next start")
        client.set_terminated(run.info.run_id, status="KILLED")
        closed.append(run.info.run_id)
    return closed


def owner_tags() -> dict[str, str]:
    """Tags that let a later start tell whether this run's process is still alive."""
    return {_HOST_TAG: socket.gethostname(), _PID_TAG: str(os.getpid())}


def flatten(prefix: str, value, out: dict[str, str] | None = None) -> dict[str, str]:
    """Nested dicts/lists -> {"a.b": "value"} for MLflow params (values cut to 6000 chars)."""
    out = {} if out is None else out
    if isinstance(value, dict):
        for k, v in value.items():
            flatten(f"{prefix}.{k}" if prefix else str(k), v, out)
    else:
        out[prefix] = str(list(value) if isinstance(value, tuple) else value)[:6000]
    return out


def log_params(client, run_id: str, params: dict[str, str]) -> None:
    from mlflow.entities import Param

    items = [Param(k, v) for k, v in params.items()]
    for i in range(0, len(items), 100):
        client.log_batch(run_id, params=items[i:i + 100], synchronous=True)


class MetricLogger:
    """Sends metrics to MLflow from a background thread, in batches.

    `log(run_id, step, metrics)` only puts the dict on a queue; the thread drains it and calls
    `client.log_batch` with up to 1000 metrics at a time. Non-finite values are dropped (MLflow
    stores them poorly). `close()` flushes everything and raises the first error the thread met.
    """

    def __init__(self, client, flush_seconds: float = 2.0):
        self.client = client
        self.flush_seconds = flush_seconds
        self._queue: queue.Queue = queue.Queue()
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._loop, name="mlflow-metrics", daemon=True)
        self._thread.start()

    def log(self, run_id: str, step: int, metrics: dict[str, float]) -> None:
        if self._error is not None:
            raise RuntimeError("MLflow metric logging failed") from self._error
        self._queue.put((run_id, int(step), int(time.time() * 1000), dict(metrics)))

    def _send(self, pending: dict[str, list]) -> None:
        for run_id, items in pending.items():
            for i in range(0, len(items), 1000):
                self.client.log_batch(run_id, metrics=items[i:i + 1000], synchronous=True)
        pending.clear()

    def _loop(self) -> None:
        import math

        from mlflow.entities import Metric

        pending: dict[str, list] = {}
        last = time.monotonic()
        while True:
            try:
                item = self._queue.get(timeout=self.flush_seconds)
            except queue.Empty:
                item = None
            try:
                if item == "stop":
                    self._send(pending)
                    return
                if item is not None:
                    run_id, step, stamp, metrics = item
                    for key, value in metrics.items():
                        try:
                            value = float(value)
                        except (TypeError, ValueError):
                            continue
                        if math.isfinite(value):
                            pending.setdefault(run_id, []).append(Metric(key, value, stamp, step))
                if pending and (item is None or time.monotonic() - last >= self.flush_seconds):
                    self._send(pending)
                    last = time.monotonic()
            except BaseException as error:  # keep draining so close() never hangs
                self._error = self._error or error
                pending.clear()

    def close(self) -> None:
        if self._thread.is_alive():
            self._queue.put("stop")
            self._thread.join(timeout=120)
        if self._error is not None:
            raise RuntimeError("MLflow metric logging failed") from self._error
