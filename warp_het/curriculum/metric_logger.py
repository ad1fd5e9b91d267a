"""A buffering MLflow metric logger: training never waits for the store, and an outage loses nothing it can keep.

Metrics go through `MetricLogger`: a background thread that sends them in `log_batch` calls
(at most 1000 metrics each), so a training iteration never waits for the database or the network.
If the store goes away mid-run, training goes on: `log()` never raises because of the store, the
thread keeps the unsent points (at most `max_points`, 200,000 by default; beyond that the oldest
are dropped and counted) and retries with a backoff of 2 s doubling to 30 s. When the store is
back, everything kept is sent with its original step and timestamp. `unsent`, `dropped`,
`rejected` and `last_error` describe an outage; `close(timeout_s)` flushes and returns whether
everything was sent, without raising and without waiting much longer than `timeout_s`.

Why a thread of our own rather than MLflow's asynchronous logging (`log_batch(synchronous=False)`):
MLflow's queue also keeps `log()` off the network, but a batch that fails (server away longer
than its HTTP retries) is logged as an error and dropped, and its flush has no timeout.
"""

from __future__ import annotations

import itertools
import logging
import math
import os
import queue
import threading
import time
from collections import deque

_log = logging.getLogger("warp_het.curriculum.tracking")  # the name its messages had before the split

_STOP = object()
#: MLflow error codes meaning the store refused this batch for good (a bad run id, a finished or
#: deleted run, an invalid key): retrying cannot help, so the batch is counted in `rejected`.
_REJECTING_CODES = ("INVALID_PARAMETER_VALUE", "RESOURCE_DOES_NOT_EXIST", "BAD_REQUEST")


def describe_error(error: BaseException) -> str:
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
            self._last_error = f"metric thread stopped: {describe_error(error)}"
            _log.error("MLflow metric thread stopped: %s", describe_error(error))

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
                self._last_error = describe_error(error)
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
