"""MLflow tracking: the store, runs that survive crashes, and metric logging off the hot path.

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

Metrics go through `MetricLogger`: a background thread that sends them in `log_batch` calls
(at most 1000 metrics each), so a training iteration never waits for the database or the network.
If the store goes away mid-run, training goes on: `log()` never raises because of the store, the
thread keeps the unsent points (at most `max_points`, 200,000 by default; beyond that the oldest
are dropped and counted) and retries with a backoff of 2 s doubling to 30 s. When the store is
back, everything kept is sent with its original step and timestamp. `unsent`, `dropped`,
`rejected` and `last_error` describe an outage; `close(timeout_s)` flushes and returns whether
everything was sent, without raising and without waiting much longer than `timeout_s`.
"""

from __future__ import annotations

import itertools
import logging
import math
import os
import queue
import socket
import ssl
import tempfile
import threading
import time
import urllib.error
import urllib.request
from collections import deque
from pathlib import Path

from warp_het.shm import pid_alive

DEFAULT_TRACKING_URI = "sqlite:///mlruns/mlflow.db"
DEFAULT_EXPERIMENT = "warp-het-curriculum"
_HOST_TAG, _PID_TAG = "warp_het.host", "warp_het.pid"
_log = logging.getLogger(__name__)

#: MLflow HTTP client settings applied by `configure_http_retries` unless already in the environment.
#: MLflow parses MAX_RETRIES, BACKOFF_FACTOR and TIMEOUT as int (a value such as "0.5" makes every
#: request fail), BACKOFF_JITTER as float.
HTTP_RETRY_DEFAULTS = {
    "MLFLOW_HTTP_REQUEST_MAX_RETRIES": "2",
    "MLFLOW_HTTP_REQUEST_BACKOFF_FACTOR": "1",
    "MLFLOW_HTTP_REQUEST_BACKOFF_JITTER": "0.5",
    "MLFLOW_HTTP_REQUEST_TIMEOUT": "10",
}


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
                                          f"({_os_reason(error)}); pass another --tracking-uri") from error
    elif "://" not in uri:
        raise ValueError(f"--tracking-uri must be a URI such as {DEFAULT_TRACKING_URI} or http://host:port, got {uri!r}")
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
                                  f"({existing} is not a folder); pass another --tracking-uri")
    if path.is_dir():
        raise TrackingUnreachable(f"MLflow store {uri}: {path} is a folder, not a database file; "
                                  f"pass another --tracking-uri")
    if path.exists() and not os.access(path, os.R_OK | os.W_OK):
        raise TrackingUnreachable(f"MLflow store {uri}: database {path} is not writable; "
                                  f"pass another --tracking-uri")
    try:  # sqlite also writes its journal next to the database, so the folder must be writable
        with tempfile.TemporaryFile(dir=existing, prefix=".warp_het_probe"):
            pass
    except OSError as error:
        what = f"folder {existing}" if existing == folder else f"cannot create folder {folder}: {existing}"
        raise TrackingUnreachable(f"MLflow store {uri}: {what} is not writable "
                                  f"({_os_reason(error)}); pass another --tracking-uri") from error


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
                f"{_seconds(timeout_s)}); start it or pass another --tracking-uri")
    if api == 200 or api in (401, 403):  # it answers; credentials are MLflow's client's business
        return None
    kind = "fails" if api >= 500 else "answers but does not look like an MLflow tracking server"
    return (f"MLflow tracking server {uri} {kind} (HTTP {health} for /health, HTTP {api} for "
            f"/api/2.0/mlflow/experiments/search); check it or pass another --tracking-uri")


def check_tracking_uri(uri: str, timeout_s: float = 5.0) -> None:
    """Raises `TrackingUnreachable` if the store at `uri` cannot be used; returns within ~timeout_s.

    `http(s)://`: GET `<uri>/health`, then `<uri>/api/2.0/mlflow/experiments/search?max_results=1`
    (urllib, no retries; an HTTP 401/403 counts as answering). `sqlite:///`: the database's folder
    must exist or be creatable, and be writable. Other schemes are not checked.
    """
    scheme = uri.split("://", 1)[0].lower() if "://" in uri else ""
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
            outcome.append(f"MLflow tracking server {uri} could not be checked ({_describe(error)})")

    # The probe runs in a thread so that a slow host name lookup (which urllib's timeout does not
    # cover) cannot hold the caller beyond timeout_s.
    thread = threading.Thread(target=probe, name="mlflow-uri-check", daemon=True)
    thread.start()
    thread.join(max(0.0, deadline - time.monotonic()) + 0.2)
    if not outcome:
        raise TrackingUnreachable(f"MLflow tracking server {uri} does not answer (no answer within "
                                  f"{_seconds(timeout_s)}); start it or pass another --tracking-uri")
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


def experiment_id(client, name: str, uri: str) -> str:
    """The id of experiment `name`, created (with artifacts beside a sqlite store) if missing."""
    experiment = client.get_experiment_by_name(name)
    if experiment is not None:
        return experiment.experiment_id
    return client.create_experiment(name, artifact_location=artifact_root(uri))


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


_STOP = object()
#: MLflow error codes meaning the store refused this batch for good (a bad run id, a finished or
#: deleted run, an invalid key): retrying cannot help, so the batch is counted in `rejected`.
_REJECTING_CODES = ("INVALID_PARAMETER_VALUE", "RESOURCE_DOES_NOT_EXIST", "BAD_REQUEST")


def _describe(error: BaseException) -> str:
    text = " ".join(str(error).split()) or type(error).__name__
    text = text if text.startswith(type(error).__name__) else f"{type(error).__name__}: {text}"
    return text if len(text) <= 600 else text[:597] + "..."


def _rejected_by_store(error: BaseException) -> bool:
    """True if sending the same batch again cannot succeed; False for outages (retry later)."""
    from mlflow.exceptions import MlflowException

    if isinstance(error, MlflowException):
        return error.error_code in _REJECTING_CODES
    return isinstance(error, (TypeError, AttributeError, KeyError))  # programming errors


def _http_attempt_seconds() -> float:
    """Rough upper bound of one MLflow HTTP call under the current retry settings (at most 120 s)."""
    try:
        retries = int(os.environ.get("MLFLOW_HTTP_REQUEST_MAX_RETRIES", "7"))
        factor = float(os.environ.get("MLFLOW_HTTP_REQUEST_BACKOFF_FACTOR", "2"))
        jitter = float(os.environ.get("MLFLOW_HTTP_REQUEST_BACKOFF_JITTER", "1"))
        timeout = float(os.environ.get("MLFLOW_HTTP_REQUEST_TIMEOUT", "120"))
    except ValueError:
        return 120.0
    backoff = sum(min(factor * 2 ** i, 120.0) + jitter for i in range(1, retries))
    return min(120.0, (retries + 1) * timeout + backoff + 2.0)


class MetricLogger:
    """Sends metrics to MLflow from a background thread, in batches, through store outages.

    `log(run_id, step, metrics)` stamps the dict with the wall time and puts it on a queue (O(1));
    it never raises because of the store. The thread turns it into points (non-finite values are
    dropped: MLflow stores them poorly) and sends them with `client.log_batch`, up to 1000 a call,
    oldest first, every `flush_seconds`.

    A failed send (server down, network, database busy) keeps the points and retries after
    `retry_initial_s`, doubling up to `retry_max_s`; meanwhile `log()` goes on queueing. At most
    `max_points` points wait: beyond that the oldest are dropped and counted in `dropped`. A batch
    the store refuses for good (run deleted or finished, invalid key: MLflow's
    INVALID_PARAMETER_VALUE / RESOURCE_DOES_NOT_EXIST / BAD_REQUEST, or a programming error such as
    a TypeError) is discarded and counted in `rejected`, so it cannot block the points behind it.
    `last_error` keeps the latest failure's message (it stays set after a recovery).

    `close(timeout_s)` flushes: it tries at once, then with the same backoff until `timeout_s`,
    and returns True if nothing is left unsent. It never raises and returns within about timeout_s
    plus one HTTP call (MLflow's own retries included). Points logged after `close()` are dropped.
    """

    batch_size = 1000

    def __init__(self, client, flush_seconds: float = 2.0, max_points: int = 200_000,
                 retry_initial_s: float = 2.0, retry_max_s: float = 30.0):
        self.client = client
        self.flush_seconds = flush_seconds
        self.max_points = max(1, int(max_points))
        self.retry_initial_s = retry_initial_s
        self.retry_max_s = max(retry_max_s, retry_initial_s)
        self._queue: queue.SimpleQueue = queue.SimpleQueue()
        self._lock = threading.Lock()  # guards _queued, _dropped, _closed
        self._queued = 0               # points put by log() and not yet taken by the thread
        self._dropped = 0
        self._closed = False
        # Owned by the thread: run id -> deque of (seq, key, value, timestamp_ms, step).
        self._pending: dict[str, deque] = {}
        self._pending_count = 0
        self._seq = 0
        self._sent = 0
        self._rejected = 0
        self._last_error: str | None = None
        self._failing = False
        self._next_try = 0.0
        self._delay = retry_initial_s
        self._stop_deadline: float | None = None
        self._reported = False
        self._thread = threading.Thread(target=self._run, name="mlflow-metrics", daemon=True)
        self._thread.start()

    # Outage information ------------------------------------------------------------------------
    @property
    def unsent(self) -> int:
        """Metric points logged and not sent yet (queued or waiting for the store)."""
        with self._lock:
            return self._queued + self._pending_count

    @property
    def dropped(self) -> int:
        """Points thrown away because more than `max_points` were waiting (or logged after close)."""
        return self._dropped

    @property
    def rejected(self) -> int:
        """Points in batches the store refused for good (see the class docstring)."""
        return self._rejected

    @property
    def sent(self) -> int:
        return self._sent

    @property
    def last_error(self) -> str | None:
        """The latest send failure, one line (None if no send has failed)."""
        return self._last_error

    # Producer side -------------------------------------------------------------------------------
    def log(self, run_id: str, step: int, metrics: dict[str, float]) -> None:
        item = (run_id, int(step), int(time.time() * 1000), dict(metrics))
        with self._lock:
            if self._closed:
                self._dropped += len(item[3])
                return
            self._queued += len(item[3])
            self._queue.put(item)

    def close(self, timeout_s: float = 60.0) -> bool:
        """Flushes; True if every point was sent, False if some remain unsent after `timeout_s`."""
        timeout_s = max(0.0, float(timeout_s))
        with self._lock:
            if not self._closed:
                self._closed = True
                self._queue.put((_STOP, time.monotonic() + timeout_s))
        self._thread.join(timeout_s + _http_attempt_seconds())
        unsent = self.unsent
        if (unsent or self._dropped or self._rejected) and not self._reported:
            self._reported = True  # the caller sees False for unsent points; losses are worth a warning
            _log.log(logging.WARNING if self._dropped or self._rejected else logging.INFO,
                     "MLflow metrics at close: %d points sent, %d not sent, %d dropped, %d rejected by "
                     "the store; last error: %s", self._sent, unsent, self._dropped, self._rejected,
                     self._last_error)
        return unsent == 0

    # The thread ----------------------------------------------------------------------------------
    def _run(self) -> None:
        try:
            self._loop()
        except BaseException as error:  # noqa: BLE001 - not expected; keep the reason for close()
            with self._lock:
                self._closed = True  # later log() calls count as dropped instead of piling up
            self._last_error = f"metric thread stopped: {_describe(error)}"
            _log.error("MLflow metric thread stopped: %s", _describe(error))

    def _take(self, wait: float | None):
        try:
            if wait is None:
                return self._queue.get()
            if wait <= 0:
                return self._queue.get_nowait()
            return self._queue.get(timeout=wait)
        except queue.Empty:
            return None

    def _loop(self) -> None:
        flush_due = time.monotonic() + self.flush_seconds
        while True:
            now = time.monotonic()
            if self._stop_deadline is not None:
                if not self._pending_count or now >= self._stop_deadline:
                    return
                wait = min(self._next_try, self._stop_deadline) - now
            elif self._pending_count:
                wait = max(self._next_try, flush_due) - now
            else:
                wait = None
            item = self._take(wait)
            if item is not None:
                self._accept(item)
            now = time.monotonic()
            if self._pending_count and now >= self._next_try and (self._stop_deadline is not None or now >= flush_due):
                self._send_pending()
                flush_due = time.monotonic() + self.flush_seconds

    def _accept(self, item) -> None:
        if item[0] is _STOP:
            self._stop_deadline = item[1]
            self._next_try = 0.0  # try at once, then back off from the start
            self._delay = self.retry_initial_s
            return
        run_id, step, stamp, metrics = item
        points = self._pending.get(run_id)
        if points is None:
            points = self._pending[run_id] = deque()
        added = 0
        for key, value in metrics.items():
            try:
                value = float(value)
            except (TypeError, ValueError):
                continue
            if math.isfinite(value):
                self._seq += 1
                points.append((self._seq, str(key), value, stamp, step))
                added += 1
        if not points:
            del self._pending[run_id]
        self._pending_count += added  # counted before leaving _queued, so `unsent` never dips
        with self._lock:
            self._queued -= len(metrics)
        if self._pending_count > self.max_points:
            self._drop_oldest(self._pending_count - self.max_points)

    def _oldest_run(self) -> str:
        return min(self._pending, key=lambda run_id: self._pending[run_id][0][0])

    def _remove(self, run_id: str, n: int) -> None:
        points = self._pending[run_id]
        for _ in range(n):
            points.popleft()
        if not points:
            del self._pending[run_id]
        self._pending_count -= n

    def _drop_oldest(self, n: int) -> None:
        with self._lock:
            first = self._dropped == 0
            self._dropped += n
        for _ in range(n):
            self._remove(self._oldest_run(), 1)
        if first:
            _log.warning("MLflow metrics: more than %d points waiting for the store; dropping the oldest "
                         "(last error: %s)", self.max_points, self._last_error)

    def _drain_nowait(self, limit: int = 10_000) -> None:
        for _ in range(limit):
            try:
                item = self._queue.get_nowait()
            except queue.Empty:
                return
            self._accept(item)

    def _send_pending(self) -> None:
        from mlflow.entities import Metric

        while self._pending_count:
            if self._stop_deadline is not None and time.monotonic() >= self._stop_deadline:
                return
            run_id = self._oldest_run()
            points = self._pending[run_id]
            n = min(self.batch_size, len(points))
            batch = [Metric(key, value, stamp, step) for _, key, value, stamp, step in itertools.islice(points, n)]
            try:
                self.client.log_batch(run_id, metrics=batch, synchronous=True)
            except Exception as error:  # noqa: BLE001 - classified below, never raised
                self._last_error = _describe(error)
                if _rejected_by_store(error):
                    self._remove(run_id, n)
                    self._rejected += n
                    _log.warning("MLflow metrics: the store refused %d points for run %s: %s",
                                 n, run_id, self._last_error)
                    continue
                if not self._failing:
                    self._failing = True
                    _log.warning("MLflow metrics: cannot reach the tracking store (%s); keeping the "
                                 "metrics and retrying every %g to %g s", self._last_error,
                                 self.retry_initial_s, self.retry_max_s)
                self._next_try = time.monotonic() + self._delay
                self._delay = min(self._delay * 2, self.retry_max_s)
                return
            self._remove(run_id, n)
            self._sent += n
            if self._failing:
                self._failing = False
                _log.warning("MLflow metrics: the tracking store answers again; sending the kept metrics")
            self._next_try = 0.0
            self._delay = self.retry_initial_s
            self._drain_nowait()
