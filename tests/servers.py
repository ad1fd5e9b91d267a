"""Local servers the end-to-end tests talk to: a free port and an MLflow tracking server on 127.0.0.1."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

START_S = 120.0
"""How long a server may take to answer /health: generous, for a busy 2-core machine."""


def free_port() -> int:
    """A TCP port nothing listens on at the moment of the call."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def start_mlflow_server(tmp: Path, port: int) -> subprocess.Popen:
    """`mlflow server` on 127.0.0.1:`port` with its store in `tmp`, in its own process group, once
    its /health answers; raises RuntimeError (after stopping it) when it does not start."""
    server = subprocess.Popen(
        [sys.executable, "-m", "mlflow", "server", "--host", "127.0.0.1", "--port", str(port),
         "--backend-store-uri", f"sqlite:///{tmp}/server.db", "--default-artifact-root", str(tmp / "server-artifacts"),
         "--workers", "1"],
        cwd=tmp, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True,
        env={**os.environ, "MLFLOW_SERVER_ENABLE_JOB_EXECUTION": "false"})
    deadline = time.monotonic() + START_S
    while True:
        try:
            urllib.request.urlopen(f"http://127.0.0.1:{port}/health", timeout=2)
            return server
        except OSError:
            if time.monotonic() > deadline or server.poll() is not None:
                stop(server)
                raise RuntimeError(f"mlflow server on port {port} did not start in {START_S:.0f} s")
            time.sleep(0.3)


def stop(server: subprocess.Popen) -> None:
    """Kill the server's whole process group (its gunicorn/uvicorn workers too)."""
    try:
        os.killpg(server.pid, signal.SIGKILL)
    except ProcessLookupError:
        pass  # the group is gone already
    server.wait(timeout=30)
