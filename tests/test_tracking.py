"""warp_het.curriculum.tracking against real MLflow: URI checks, HTTP retry settings, metric logging through outages.

The servers are real `mlflow server` processes on 127.0.0.1 (one worker, no job runner), each in
its own process group, killed in fixture teardown or `finally`.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
import urllib.request
from pathlib import Path

import pytest

from warp_het.curriculum import tracking
from warp_het.curriculum.metric_logger import MetricLogger

SERVER_START_S = 120.0  # generous: starting `mlflow server` takes ~6 s on an idle machine


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_for(condition, deadline_s: float, what: str, interval: float = 0.1):
    end = time.monotonic() + deadline_s
    while time.monotonic() < end:
        value = condition()
        if value:
            return value
        time.sleep(interval)
    raise AssertionError(f"timed out after {deadline_s} s waiting for {what}")


class Server:
    """`mlflow server` with a sqlite store under `root`, on `port`; start() waits for /health."""

    def __init__(self, root: Path, port: int | None = None):
        self.root = root
        self.port = port or free_port()
        self.uri = f"http://127.0.0.1:{self.port}"
        self.proc: subprocess.Popen | None = None
        self.starts = 0

    def _healthy(self) -> bool:
        try:
            with urllib.request.urlopen(self.uri + "/health", timeout=2) as r:
                return r.status == 200
        except OSError:
            return False

    def start(self) -> "Server":
        self.root.mkdir(parents=True, exist_ok=True)
        self.starts += 1
        log = open(self.root / f"server-{self.starts}.log", "wb")
        env = dict(os.environ, MLFLOW_SERVER_ENABLE_JOB_EXECUTION="false")
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "mlflow", "server", "--backend-store-uri", f"sqlite:///{self.root}/db.sqlite",
             "--artifacts-destination", str(self.root / "artifacts"), "--host", "127.0.0.1",
             "--port", str(self.port), "--workers", "1"],
            cwd=self.root, stdout=log, stderr=subprocess.STDOUT, env=env, start_new_session=True)
        log.close()
        end = time.monotonic() + SERVER_START_S
        while not self._healthy():
            if self.proc.poll() is not None or time.monotonic() > end:
                tail = (self.root / f"server-{self.starts}.log").read_text(errors="replace")[-3000:]
                self.stop()
                raise AssertionError(f"mlflow server on port {self.port} did not start:\n{tail}")
            time.sleep(0.2)
        return self

    def stop(self, sig: int = signal.SIGTERM) -> None:
        """Signals the whole process group (server and its workers) and waits until it is gone."""
        proc, self.proc = self.proc, None
        if proc is None:
            return
        _killpg(proc.pid, sig)
        try:
            wait_for(lambda: not _group_alive(proc.pid), 15, "the server to exit")
        except AssertionError:
            pass
        _killpg(proc.pid, signal.SIGKILL)
        proc.wait(timeout=15)
        wait_for(lambda: not _group_alive(proc.pid), 15, f"process group {proc.pid} to exit")


def _killpg(pgid: int, sig: int) -> None:
    try:
        os.killpg(pgid, sig)
    except ProcessLookupError:
        pass


def _group_alive(pgid: int) -> bool:
    try:
        os.killpg(pgid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    # Zombies still count for killpg; look for a live member.
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[2]) == pgid and fields[0] != "Z":
            return True
    return False


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    s = Server(tmp_path_factory.mktemp("mlflow-server"))
    try:
        s.start()
        yield s
    finally:
        s.stop()


@pytest.fixture(autouse=True)
def restore_mlflow_uri():
    """`client_for` sets MLflow's global tracking URI (and $MLFLOW_TRACKING_URI); undo it after each test."""
    import mlflow
    from mlflow.tracking._tracking_service import utils

    saved, saved_env = utils._tracking_uri, os.environ.get("MLFLOW_TRACKING_URI")
    yield
    mlflow.set_tracking_uri(saved)
    if saved_env is None:
        os.environ.pop("MLFLOW_TRACKING_URI", None)
    else:
        os.environ["MLFLOW_TRACKING_URI"] = saved_env


@pytest.fixture
def retry_env(monkeypatch):
    """Runs the test with none of the MLflow HTTP retry variables set (restored afterwards)."""
    for name in tracking.HTTP_RETRY_DEFAULTS:
        monkeypatch.delenv(name, raising=False)
    return monkeypatch


def history(client, run_id: str, key: str) -> list[tuple[int, float, int]]:
    return sorted((m.step, m.value, m.timestamp) for m in client.get_metric_history(run_id, key))


# check_tracking_uri ------------------------------------------------------------------------------

def test_check_http_nothing_listening_raises_fast():
    uri = f"http://127.0.0.1:{free_port()}"
    t0 = time.monotonic()
    with pytest.raises(tracking.TrackingUnreachable) as info:
        tracking.check_tracking_uri(uri, timeout_s=5.0)
    assert time.monotonic() - t0 < 5.0 + 2  # promised latency ("fails in seconds"): refused at once here, < 0.1 s
    message = str(info.value)
    assert uri in message and "connection refused" in message and "\n" not in message
    assert isinstance(info.value, ValueError)


def test_check_http_silent_server_raises_within_timeout():
    """A port that accepts connections but never answers (like a hung server) is bounded by timeout_s."""
    with socket.socket() as listener:
        listener.bind(("127.0.0.1", 0))
        listener.listen(8)
        uri = f"http://127.0.0.1:{listener.getsockname()[1]}"
        t0 = time.monotonic()
        with pytest.raises(tracking.TrackingUnreachable, match="no answer within 1.5 s") as info:
            tracking.check_tracking_uri(uri, timeout_s=1.5)
        assert time.monotonic() - t0 < 1.5 * 5  # promised latency: bounded by timeout_s; 1.50 s measured, bound 5x
        assert uri in str(info.value)


def test_check_http_real_server_passes(server):
    tracking.check_tracking_uri(server.uri)
    tracking.check_tracking_uri(server.uri + "/")


def test_check_sqlite(tmp_path):
    tracking.check_tracking_uri(f"sqlite:///{tmp_path}/not/yet/there/db.sqlite")
    assert not (tmp_path / "not").exists()  # a check, not a mkdir
    tracking.check_tracking_uri(f"sqlite:///{tmp_path}/db.sqlite")
    tracking.check_tracking_uri("sqlite:///:memory:")
    for uri, why in ((f"file://{tmp_path}/mlruns", "refuses its file store"), ("nonsense://x", "unknown scheme")):
        with pytest.raises(tracking.TrackingUnreachable, match=f"^tracking_uri '{uri}': .*{why}"):
            tracking.check_tracking_uri(uri)  # a scheme MLflow cannot track to fails at once, naming the field


def test_check_sqlite_below_a_file_raises(tmp_path):
    """A folder below a regular file cannot be created by anyone, root included: check and resolve both
    refuse with one line naming the URI and the file in the way, and make nothing."""
    blocker = tmp_path / "a-file"
    blocker.write_text("not a folder")
    for uri in (f"sqlite:///{blocker}/db.sqlite", f"sqlite:///{blocker}/sub/deeper/db.sqlite"):
        for call in (tracking.check_tracking_uri, tracking.resolve_tracking_uri):
            with pytest.raises(tracking.TrackingUnreachable) as info:
                call(uri)
            message = str(info.value)
            assert message.startswith(f"MLflow store {uri}: cannot create folder "), (call.__name__, message)
            assert str(blocker) in message and "\n" not in message, (call.__name__, message)
    assert sorted(tmp_path.iterdir()) == [blocker] and blocker.read_text() == "not a folder"  # nothing half-made


NOBODY = 65534
"""uid and gid of `nobody`, the user a root test process drops to where permission bits must hold."""


def unprivileged(fn):
    """fn() (-> str) run where permission bits hold: here if this process is not root, else in a forked child that
    drops to uid/gid NOBODY first (root ignores a folder's permission bits). The child never returns into pytest."""
    if os.geteuid() != 0:
        return fn()
    read, write = os.pipe()
    pid = os.fork()
    if pid == 0:
        status = 1
        try:
            os.close(read)
            os.setgroups([])
            os.setgid(NOBODY)
            os.setuid(NOBODY)
            os.write(write, fn().encode())
            status = 0
        except BaseException as error:  # noqa: BLE001 - reported to the parent, which fails the test
            os.write(write, f"the unprivileged child failed: {error!r}".encode())
        finally:
            os._exit(status)
    os.close(write)
    with os.fdopen(read, "rb") as pipe:
        out = pipe.read().decode()
    _, status = os.waitpid(pid, 0)
    assert os.waitstatus_to_exitcode(status) == 0, out
    return out


def test_check_sqlite_read_only_folder_raises():
    """A database in a folder its user cannot write, or below it: one line naming the URI and that folder, and
    nothing half-made (no probe file, no database, no folder). Runs as root too (unprivileged, as `nobody`)."""
    base = Path(tempfile.mkdtemp(prefix="warp_het_ro_"))  # not tmp_path: its parents are private to pytest's user,
    base.chmod(0o755)  # and `nobody` must reach the folder
    folder = base / "ro"
    folder.mkdir()
    folder.chmod(0o555)
    uris = {"in": f"sqlite:///{folder}/db.sqlite", "below": f"sqlite:///{folder}/new/db.sqlite"}

    def messages() -> str:
        out = {}
        for where, uri in uris.items():
            for call in (tracking.check_tracking_uri, tracking.resolve_tracking_uri):
                try:
                    call(uri)
                    out[f"{where} {call.__name__}"] = None
                except tracking.TrackingUnreachable as error:
                    out[f"{where} {call.__name__}"] = str(error)
        return json.dumps(out)

    try:
        got = json.loads(unprivileged(messages))
        assert got["in resolve_tracking_uri"] is None  # the folder exists: resolving creates nothing, checks nothing
        expected = {"in check_tracking_uri": f"MLflow store {uris['in']}: folder {folder} is not writable (",
                    "below check_tracking_uri": f"MLflow store {uris['below']}: cannot create folder {folder}/new: "
                                                f"{folder} is not writable (",
                    "below resolve_tracking_uri": f"MLflow store {uris['below']}: cannot create folder {folder}/new ("}
        for key, start in expected.items():
            assert got[key] and got[key].startswith(start) and "\n" not in got[key], (key, got[key])
        assert list(folder.iterdir()) == []  # nothing half-made
    finally:
        folder.chmod(0o700)
        shutil.rmtree(base)


# HTTP retry settings ---------------------------------------------------------------------------

def test_client_for_sets_retry_defaults_only_where_unset(retry_env, tmp_path):
    import mlflow.environment_variables as env

    retry_env.setenv("MLFLOW_HTTP_REQUEST_MAX_RETRIES", "5")
    tracking.client_for(f"sqlite:///{tmp_path}/db.sqlite")
    assert os.environ["MLFLOW_HTTP_REQUEST_MAX_RETRIES"] == "5"
    for name, value in tracking.HTTP_RETRY_DEFAULTS.items():
        if name != "MLFLOW_HTTP_REQUEST_MAX_RETRIES":
            assert os.environ[name] == value
    # MLflow parses them (BACKOFF_FACTOR and TIMEOUT are int in MLflow, so "0.5" would break requests)
    assert env.MLFLOW_HTTP_REQUEST_MAX_RETRIES.get() == 5
    assert env.MLFLOW_HTTP_REQUEST_BACKOFF_FACTOR.get() == 1
    assert env.MLFLOW_HTTP_REQUEST_BACKOFF_JITTER.get() == 0.5
    assert env.MLFLOW_HTTP_REQUEST_TIMEOUT.get() == 10
    assert tracking.configure_http_retries()["MLFLOW_HTTP_REQUEST_MAX_RETRIES"] == "5"  # idempotent


def test_dead_server_fails_in_seconds_with_defaults(retry_env):
    from mlflow.exceptions import MlflowException

    client = tracking.client_for(f"http://127.0.0.1:{free_port()}")
    t0 = time.monotonic()
    with pytest.raises(MlflowException):
        client.get_experiment_by_name("anything")
    # promised latency: a dead server fails in seconds (2.7 s measured on 2026-12-18, bound 7x); MLflow's own
    # defaults (7 retries, backoff 2) take minutes
    assert time.monotonic() - t0 < 20


# MetricLogger ------------------------------------------------------------------------------------

def test_metric_logger_batches_and_drops_non_finite(server, retry_env):
    client = tracking.client_for(server.uri)
    exp = tracking.experiment_id(client, "batches", server.uri)
    run_id = client.create_run(exp).info.run_id
    logger = MetricLogger(client, flush_seconds=0.2)
    logger.log(run_id, 0, {f"m{i}": float(i) for i in range(2500)})  # > 1000: the server would refuse one batch
    for step in range(5):
        logger.log(run_id, step, {"loss": 1.0 / (step + 1), "bad": math.nan, "inf": math.inf, "text": "x"})
    assert logger.close(timeout_s=30)
    assert (logger.unsent, logger.dropped, logger.rejected, logger.sent) == (0, 0, 0, 2505)
    assert [s for s, _, _ in history(client, run_id, "loss")] == list(range(5))
    assert history(client, run_id, "m2499")[0][:2] == (0, 2499.0)
    assert client.get_metric_history(run_id, "bad") == [] and client.get_metric_history(run_id, "inf") == []
    assert logger.close() is True  # a second close is harmless


def test_metric_logger_rejected_batch_does_not_block_others(server, retry_env):
    client = tracking.client_for(server.uri)
    exp = tracking.experiment_id(client, "rejected", server.uri)
    gone = client.create_run(exp).info.run_id
    client.delete_run(gone)
    good = client.create_run(exp).info.run_id
    logger = MetricLogger(client, flush_seconds=0.2)
    logger.log(gone, 0, {"loss": 1.0})
    logger.log(good, 0, {"loss": 2.0})
    assert logger.close(timeout_s=30)
    assert logger.rejected == 1 and logger.unsent == 0 and logger.last_error
    assert history(client, good, "loss")[0][:2] == (0, 2.0)


def test_metric_logger_bounded_backlog_drops_oldest(retry_env):
    client = tracking.client_for(f"http://127.0.0.1:{free_port()}")
    logger = MetricLogger(client, flush_seconds=0.1, max_points=50, retry_initial_s=0.2, retry_max_s=0.5)
    for step in range(80):
        logger.log("no-such-run", step, {"a": 1.0})
    wait_for(lambda: logger.dropped == 30, 30, "the oldest points to be dropped")
    assert logger.unsent == 50
    assert [p[4] for p in logger._pending["no-such-run"]] == list(range(30, 80))  # the newest are kept
    assert logger.close(timeout_s=0) is False


def test_metric_logger_survives_server_restart(tmp_path, retry_env):
    srv = Server(tmp_path / "server")
    logger = None
    try:
        srv.start()
        client = tracking.client_for(srv.uri)
        exp = tracking.experiment_id(client, "outage", srv.uri)
        run_id = client.create_run(exp).info.run_id
        logger = MetricLogger(client, flush_seconds=0.2, retry_initial_s=0.5, retry_max_s=2.0)
        for step in range(10):
            logger.log(run_id, step, {"loss": float(step)})
        wait_for(lambda: logger.sent == 10, 30, "the first steps to be sent")

        srv.stop(signal.SIGKILL)  # the server crashes mid-run
        for step in range(10, 20):
            logger.log(run_id, step, {"loss": float(step)})  # never raises
        wait_for(lambda: logger.last_error is not None, 60, "a failed send")
        assert logger.unsent > 0
        assert str(srv.port) in logger.last_error
        for step in range(20, 25):
            logger.log(run_id, step, {"loss": float(step)})
        outage_end_ms = time.time() * 1000

        srv.start()  # same port, same sqlite store
        for step in range(25, 30):
            logger.log(run_id, step, {"loss": float(step)})
        assert logger.close(timeout_s=60) is True
        assert (logger.unsent, logger.dropped, logger.rejected) == (0, 0, 0)

        got = history(tracking.client_for(srv.uri), run_id, "loss")
        assert [(s, v) for s, v, _ in got] == [(s, float(s)) for s in range(30)]
        stamps = [t for _, _, t in got]
        assert stamps == sorted(stamps)
        assert all(t <= outage_end_ms for t in stamps[:25])  # logged-time stamps, not sent-time
    finally:
        if logger is not None:
            logger.close(timeout_s=0)
        srv.stop()


def test_metric_logger_server_never_returns(retry_env):
    port = free_port()
    client = tracking.client_for(f"http://127.0.0.1:{port}")
    logger = MetricLogger(client, flush_seconds=0.2)
    for step in range(20):
        logger.log("0123456789abcdef", step, {"loss": float(step)})
    t0 = time.monotonic()
    assert logger.close(timeout_s=3) is False
    # promised latency: the timeout plus at most one MLflow HTTP call (3.0 s measured in all on 2026-12-18; bound 6x)
    assert time.monotonic() - t0 < 3 + 15
    assert logger.unsent == 20
    assert logger.last_error is not None and str(port) in logger.last_error
    assert "refused" in logger.last_error.lower()
    logger.log("0123456789abcdef", 99, {"loss": 1.0})  # after close: counted, not raised
    assert logger.dropped == 1
