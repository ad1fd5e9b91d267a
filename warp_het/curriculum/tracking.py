"""MLflow tracking: the store's URI checked in seconds, HTTP retry settings, runs that survive crashes.

Only the learner process talks to MLflow. The default store is `sqlite:///mlruns/mlflow.db`
with artifacts under `mlruns/artifacts` (MLflow 3.x rejects the old `./mlruns` file store);
`MLFLOW_TRACKING_URI` or an explicit URI (e.g. `http://127.0.0.1:5000`) points elsewhere.

Before a long run, `check_tracking_uri(uri)` tells in a few seconds whether the store is usable:
for `http(s)://` it asks the server's `/health` (then `/api/2.0/mlflow/experiments/search`) with
the standard library, within `timeout_s` in total and without MLflow's retries; for `sqlite:///`
it checks that the database's folder can be created and written. A failure raises
`TrackingUnreachable` (a `ValueError`) with a one-line message naming the URI or path and the cause.
Other schemes (`file:`, `databricks`, ...) are not checked.

`client_for(uri)` calls `configure_http_retries()`, which sets MLflow's HTTP client settings
(`MLFLOW_HTTP_REQUEST_MAX_RETRIES=2`, `MLFLOW_HTTP_REQUEST_BACKOFF_FACTOR=1`,
`MLFLOW_HTTP_REQUEST_BACKOFF_JITTER=0.5`, `MLFLOW_HTTP_REQUEST_TIMEOUT=10`) where the user has not
set them, so a call to a dead server fails in about 3 s (refused) or 30 s (no answer) instead of
MLflow's default of several minutes (7 retries, 120 s timeout). MLflow reads them at each request.

Metrics go through `warp_het.curriculum.metric_logger.MetricLogger`.
"""

from __future__ import annotations

import json
import os
import socket
import ssl
import tempfile
import threading
import time
import urllib.error
import urllib.request
from pathlib import Path

from warp_het.curriculum.metric_logger import describe_error
from warp_het.shm import pid_alive
from warp_het.sim.config import MODES

__all__ = ["DEFAULT_EXPERIMENT", "DEFAULT_TRACKING_URI", "HTTP_RETRY_DEFAULTS", "TrackingUnreachable",
           "artifact_root", "check_tracking_uri", "client_for", "close_stale_runs", "configure_http_retries",
           "experiment_id", "flatten", "log_params", "owner_tags", "resolve_tracking_uri"]

DEFAULT_TRACKING_URI = "sqlite:///mlruns/mlflow.db"
DEFAULT_EXPERIMENT = "warp-het-curriculum"
_HOST_TAG, _PID_TAG = "warp_het.host", "warp_het.pid"

#: MLflow HTTP client settings applied by `configure_http_retries` unless already in the environment.
#: MLflow parses MAX_RETRIES, BACKOFF_FACTOR and TIMEOUT as int (a value such as "0.5" makes every
#: request fail), BACKOFF_JITTER as float.
HTTP_RETRY_DEFAULTS = {
    "MLFLOW_HTTP_REQUEST_MAX_RETRIES": "2",
    "MLFLOW_HTTP_REQUEST_BACKOFF_FACTOR": "1",
    "MLFLOW_HTTP_REQUEST_BACKOFF_JITTER": "0.5",
    "MLFLOW_HTTP_REQUEST_TIMEOUT": "10",
}


TRACKING_SCHEMES = ("sqlite", "http", "https", "postgresql", "mysql", "mssql", "databricks")
"""URI schemes of the stores MLflow 3 tracks to (its file store is gone)."""


class TrackingUnreachable(ValueError):
    """The tracking store a URI names cannot be used: the server does not answer, or the folder of
    a sqlite database cannot be created or written. The message is one line naming URI and cause."""


def resolve_tracking_uri(uri: str | None = None) -> str:
    """`uri`, else $MLFLOW_TRACKING_URI, else the project's sqlite store (its folder is created)."""
    uri = uri or os.environ.get("MLFLOW_TRACKING_URI") or DEFAULT_TRACKING_URI
    if uri.startswith("sqlite:///"):
        path = _sqlite_path(uri)
        if path is not None:
            try:
                path.parent.mkdir(parents=True, exist_ok=True)
            except OSError as error:
                raise TrackingUnreachable(f"MLflow store {uri}: cannot create folder {path.parent} "
                                          f"({_os_reason(error)}); pass another tracking_uri") from error
    elif "://" not in uri:
        raise ValueError(f"tracking_uri must be a URI such as {DEFAULT_TRACKING_URI} or http://host:port, got {uri!r}")
    return uri


def artifact_root(uri: str) -> str | None:
    """Artifact location for new experiments: next to a sqlite store, else the server's default."""
    if uri.startswith("sqlite:///"):
        db = Path(uri[len("sqlite:///"):]).resolve()
        return (db.parent / "artifacts").as_uri()
    return None


def _sqlite_path(uri: str) -> Path | None:
    """The database file of a `sqlite:///` URI (None for an in-memory database)."""
    path = uri[len("sqlite:///"):].split("?", 1)[0]
    return None if path in ("", ":memory:") else Path(path)


def _os_reason(error: OSError) -> str:
    return error.strerror or str(error) or type(error).__name__


def _seconds(value: float) -> str:
    return f"{value:g} s"


def _check_sqlite(uri: str) -> None:
    path = _sqlite_path(uri)
    if path is None:
        return
    folder = path.parent
    existing = folder
    while not existing.exists() and existing != existing.parent:
        existing = existing.parent
    if not existing.is_dir():
        raise TrackingUnreachable(f"MLflow store {uri}: cannot create folder {folder} "
                                  f"({existing} is not a folder); pass another tracking_uri")
    if path.is_dir():
        raise TrackingUnreachable(f"MLflow store {uri}: {path} is a folder, not a database file; "
                                  f"pass another tracking_uri")
    if path.exists() and not os.access(path, os.R_OK | os.W_OK):
        raise TrackingUnreachable(f"MLflow store {uri}: database {path} is not writable; "
                                  f"pass another tracking_uri")
    try:  # sqlite also writes its journal next to the database, so the folder must be writable
        with tempfile.TemporaryFile(dir=existing, prefix=".warp_het_probe"):
            pass
    except OSError as error:
        what = f"folder {existing}" if existing == folder else f"cannot create folder {folder}: {existing}"
        raise TrackingUnreachable(f"MLflow store {uri}: {what} is not writable "
                                  f"({_os_reason(error)}); pass another tracking_uri") from error


_API_PROBE = "/api/2.0/mlflow/experiments/search?max_results=1"


def _http_status(url: str, deadline: float) -> int:
    """HTTP status of GET `url`; network failures raise (OSError / TimeoutError)."""
    remaining = deadline - time.monotonic()
    if remaining <= 0:
        raise TimeoutError("no time left")
    request = urllib.request.Request(url, headers={"User-Agent": "warp-het-tracking-check"})
    try:
        with urllib.request.urlopen(request, timeout=remaining) as response:
            return response.status
    except urllib.error.HTTPError as error:
        return error.code


def _network_reason(error: BaseException) -> str:
    if isinstance(error, urllib.error.URLError) and isinstance(error.reason, BaseException):
        error = error.reason
    if isinstance(error, ConnectionRefusedError):
        return "connection refused"
    if isinstance(error, (TimeoutError, socket.timeout)):
        return "no answer"
    if isinstance(error, socket.gaierror):
        return f"host name not found: {error.strerror or error}"
    if isinstance(error, ssl.SSLError):
        return f"TLS error: {getattr(error, 'reason', None) or error}"
    if isinstance(error, OSError) and error.strerror:
        return error.strerror
    return f"{type(error).__name__}: {error}" if str(error) else type(error).__name__


def _probe_http(uri: str, deadline: float, timeout_s: float) -> str | None:
    """None if an MLflow server answers at `uri`, else the one-line reason it does not."""
    base = uri.rstrip("/")
    try:
        health = _http_status(base + "/health", deadline)
        if health == 200:
            return None
        api = _http_status(base + _API_PROBE, deadline)
    except Exception as error:  # noqa: BLE001 - every network failure becomes the message
        return (f"MLflow tracking server {uri} does not answer ({_network_reason(error)} within "
                f"{_seconds(timeout_s)}); start it or pass another tracking_uri")
    if api == 200 or api in (401, 403):  # it answers; credentials are MLflow's client's business
        return None
    kind = "fails" if api >= 500 else "answers but does not look like an MLflow tracking server"
    return (f"MLflow tracking server {uri} {kind} (HTTP {health} for /health, HTTP {api} for "
            f"/api/2.0/mlflow/experiments/search); check it or pass another tracking_uri")


def check_tracking_uri(uri: str, timeout_s: float = 5.0) -> None:
    """Raises `TrackingUnreachable` if the store at `uri` cannot be used; returns within ~timeout_s.

    `http(s)://`: GET `<uri>/health`, then `<uri>/api/2.0/mlflow/experiments/search?max_results=1`
    (urllib, no retries; an HTTP 401/403 counts as answering). `sqlite:///`: the database's folder
    must exist or be creatable, and be writable. A scheme MLflow's tracking store does not take
    (not in `TRACKING_SCHEMES`) is refused at once; the other database schemes are not checked.
    """
    scheme = uri.split("://", 1)[0].lower() if "://" in uri else ""
    if scheme not in TRACKING_SCHEMES:
        why = ("MLflow 3 refuses its file store (maintenance mode)" if scheme == "file"
               else f"unknown scheme {scheme or '(none)'!r}")
        raise TrackingUnreachable(f"tracking_uri {uri!r}: {why}; allowed: "
                                  f"{', '.join(s + '://' for s in TRACKING_SCHEMES)} (e.g. {DEFAULT_TRACKING_URI} "
                                  "or http://127.0.0.1:5000)")
    if scheme == "sqlite" and uri.startswith("sqlite:///"):
        _check_sqlite(uri)
        return
    if scheme not in ("http", "https"):
        return
    deadline = time.monotonic() + timeout_s
    outcome: list[str | None] = []

    def probe() -> None:
        try:
            outcome.append(_probe_http(uri, deadline, timeout_s))
        except BaseException as error:  # noqa: BLE001 - reported below
            outcome.append(f"MLflow tracking server {uri} could not be checked ({describe_error(error)})")

    # The probe runs in a thread so that a slow host name lookup (which urllib's timeout does not
    # cover) cannot hold the caller beyond timeout_s.
    thread = threading.Thread(target=probe, name="mlflow-uri-check", daemon=True)
    thread.start()
    thread.join(max(0.0, deadline - time.monotonic()) + 0.2)
    if not outcome:
        raise TrackingUnreachable(f"MLflow tracking server {uri} does not answer (no answer within "
                                  f"{_seconds(timeout_s)}); start it or pass another tracking_uri")
    if outcome[0] is not None:
        raise TrackingUnreachable(outcome[0])


def configure_http_retries() -> dict[str, str]:
    """Sets `HTTP_RETRY_DEFAULTS` in os.environ where unset; returns the values now in effect.

    Idempotent. MLflow reads these variables at each request (`mlflow.utils.rest_utils.http_request`
    calls `.get()` every time), not at import, so calling this after `import mlflow` works.
    Child processes inherit them.
    """
    for name, value in HTTP_RETRY_DEFAULTS.items():
        if not os.environ.get(name):
            os.environ[name] = value
    return {name: os.environ[name] for name in HTTP_RETRY_DEFAULTS}


def client_for(uri: str):
    import mlflow
    from mlflow.tracking import MlflowClient

    configure_http_retries()
    mlflow.set_tracking_uri(uri)
    return MlflowClient(tracking_uri=uri)


EXPERIMENT_KIND_TAG, MODEL_TRAINING = "mlflow.experimentKind", "custom_model_development"
"""MLflow 3's experiment type, "Machine learning model training" (no "choose the type" prompt).
MLflow 3.18 still opens an experiment in the view of the sidebar's GenAI / Model training switch
(a fresh browser: GenAI); the route of docs/mlflow_ui.md picks Model training (`workflowType=machine_learning`)."""


def experiment_id(client, name: str, uri: str) -> str:
    """The id of experiment `name`, created (with artifacts beside a sqlite store) if missing, and
    marked a model-training experiment (`EXPERIMENT_KIND_TAG`)."""
    experiment = client.get_experiment_by_name(name)
    if experiment is None:
        exp_id = client.create_experiment(name, artifact_location=artifact_root(uri),
                                          tags={EXPERIMENT_KIND_TAG: MODEL_TRAINING})
    else:
        exp_id = experiment.experiment_id
        if EXPERIMENT_KIND_TAG not in experiment.tags:
            client.set_experiment_tag(exp_id, EXPERIMENT_KIND_TAG, MODEL_TRAINING)
    return exp_id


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
        if pid == os.getpid() or (pid > 0 and pid_alive(pid)):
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


def stage_checkpoint(run_id: str, stage: str | None, tracking_uri: str | None) -> tuple[str, str]:
    """(checkpoint path, description) of an MLflow stage or pipeline run; ValueError if none."""
    client = client_for(resolve_tracking_uri(tracking_uri))
    try:
        run = client.get_run(run_id)
    except Exception as error:  # MlflowException: unknown id
        raise ValueError(f"source: {run_id!r} is neither a checkpoint file nor a run in the MLflow store "
                         f"({type(error).__name__})") from None
    single = {k.split(".", 2)[2]: v for k, v in run.data.tags.items() if k.startswith("warp_het.result.")}
    if single:  # one run holds the pipeline (a study cell): a result tag per stage
        if stage is None:
            stage = max(single, key=MODES.index)
        if stage not in single:
            raise ValueError(f"stage: run {run_id} has stages {sorted(single, key=MODES.index)}, not {stage!r}")
        result = json.loads(single[stage])
        path = result.get("checkpoint")
        if path and os.path.isfile(path):
            return path, f"run {result.get('run_id', run_id)} ({stage})"
        try:
            local = client.download_artifacts(result.get("run_id", run_id),
                                              f"{result.get('artifacts', '')}checkpoint/checkpoint.pt")
        except Exception:
            raise ValueError(f"source: run {run_id} has no checkpoint of stage {stage} (not finished?)") from None
        return local, f"run {run_id} ({stage})"
    if "stage" not in run.data.tags:
        children = client.search_runs([run.info.experiment_id],
                                      filter_string=f"tags.`mlflow.parentRunId` = '{run_id}'", max_results=100)
        by_stage = {c.data.tags.get("stage"): c for c in children if c.data.tags.get("stage")}
        if not by_stage:
            raise ValueError(f"source: run {run_id} is not a stage run and has no stage runs under it")
        if stage is None:
            stage = max(by_stage, key=MODES.index)
        if stage not in by_stage:
            raise ValueError(f"stage: run {run_id} has stages {sorted(by_stage, key=MODES.index)}, not {stage!r}")
        run = by_stage[stage]
    elif stage is not None and run.data.tags["stage"] != stage:
        raise ValueError(f"stage: run {run_id} is the {run.data.tags['stage']} stage, not {stage!r}")
    result = json.loads(run.data.tags.get("warp_het.result", "{}"))
    path = result.get("checkpoint")
    if path and os.path.isfile(path):
        return path, f"run {result.get('run_id', run.info.run_id)} ({run.data.tags['stage']})"
    try:
        local = client.download_artifacts(result.get("run_id", run.info.run_id), "checkpoint/checkpoint.pt")
    except Exception:
        raise ValueError(f"source: run {run.info.run_id} has no checkpoint (not finished?)") from None
    return local, f"run {run.info.run_id} ({run.data.tags['stage']})"
