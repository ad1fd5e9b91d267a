"""A study grid on a Ray cluster: a local head (`ray start --head --port 0 --num-cpus 2`) started
here, an MLflow tracking server on 127.0.0.1, two tiny cells at once, the same report tables as
the local run of the same cells; a wrong --ray-address fails in seconds (exit 2).

The studies run as subprocesses (the CLI a user runs), so this process never joins the cluster
that is stopped at the end.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest
from servers import free_port, start_mlflow_server, stop

ROOT = Path(__file__).resolve().parent.parent
pytest.importorskip("ray")
FLAGS = ["--types", "2", "--seeds", "2", "--encodings", "ste", "--preset", "smoke", "--steps-scale", "0.002",
         "--arenas", "8", "--eval-arenas", "2", "--gif-frames", "0", "--backend", "inline", "--runners", "1",
         "--no-progress"]


def study(tmp: Path, *extra: str, timeout: float = 600) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.run([sys.executable, "-m", "pipelines.compare_encodings", *FLAGS, *extra], cwd=tmp, env=env,
                          capture_output=True, text=True, timeout=timeout)


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    """(ray head address, MLflow server URI); both stopped at the end."""
    tmp = tmp_path_factory.mktemp("ray")
    ray_bin = shutil.which("ray") or str(Path(sys.executable).with_name("ray"))
    temp_dir = Path("/tmp") / f"ray-test-{os.getpid()}"  # short: Ray's socket paths must fit 107 bytes
    head = subprocess.run([ray_bin, "start", "--head", "--port", "0", "--num-cpus", "2", "--node-ip-address",
                           "127.0.0.1", "--include-dashboard", "false", "--disable-usage-stats",
                           "--temp-dir", str(temp_dir)], capture_output=True, text=True, timeout=120,
                          env={**os.environ, "RAY_USAGE_STATS_ENABLED": "0"})
    assert head.returncode == 0, head.stdout[-2000:] + head.stderr[-2000:]
    address = re.search(r"--address='([^']+)'", head.stdout + head.stderr).group(1)
    port = free_port()
    try:
        server = start_mlflow_server(tmp, port)
    except RuntimeError:
        subprocess.run([ray_bin, "stop", "--force"], capture_output=True, timeout=120)
        raise
    try:
        yield address, f"http://127.0.0.1:{port}"
    finally:
        stop(server)
        subprocess.run([ray_bin, "stop", "--force"], capture_output=True, timeout=120)
        shutil.rmtree(temp_dir, ignore_errors=True)


def table_shape(markdown: str) -> list[tuple[str, tuple[str, ...]]]:
    """The report's headings and each table's first-column labels: its structure, not its numbers."""
    out, rows = [], []
    for line in markdown.split("## Runs")[0].splitlines():
        if line.startswith("#"):
            out.append((line, ()))
        elif line.startswith("| ") and not line.startswith("| ---"):
            rows.append(line.split("|")[1].strip())
        elif rows:
            out.append(("table", tuple(rows)))
            rows = []
    return out


@pytest.mark.slow
def test_a_study_on_a_ray_cluster_runs_two_cells_at_once(cluster, tmp_path):
    address, uri = cluster
    ray_run = study(tmp_path, "--ray-address", address, "--tracking-uri", uri, "--results-dir", str(tmp_path / "ray"),
                    "--checkpoint-dir", str(tmp_path / "ckpt"))
    assert ray_run.returncode == 0, ray_run.stdout[-3000:] + ray_run.stderr[-3000:]
    assert ray_run.stdout.count("submitted on Ray (1 CPU)") == 2 and "(2 trained now, 0 reused)" in ray_run.stdout
    from mlflow.tracking import MlflowClient

    client = MlflowClient(tracking_uri=uri)
    experiment = client.get_experiment_by_name("compare_encodings (default world)")
    cells = [r for r in client.search_runs([experiment.experiment_id]) if "mlflow.parentRunId" not in r.data.tags]
    assert sorted(r.info.run_name for r in cells) == ["het-2type-ste-seed0", "het-2type-ste-seed1"]
    a, b = (r.info for r in cells)
    assert a.status == b.status == "FINISHED"
    assert a.start_time < b.end_time and b.start_time < a.end_time  # the two cells ran at the same time
    assert all(client.get_metric_history(r.info.run_id, "cum_reward_per_1000") for r in cells)
    # The local run of the same cells gives a report of the same structure.
    local = study(tmp_path, "--results-dir", str(tmp_path / "local"), "--tracking-uri",
                  f"sqlite:///{tmp_path}/local.db", "--checkpoint-dir", str(tmp_path / "ckpt-local"))
    assert local.returncode == 0, local.stdout[-3000:] + local.stderr[-3000:]
    reports = [(tmp_path / where / "default" / "compare_encodings" / "report.md").read_text() for where in ("ray", "local")]
    assert table_shape(reports[0]) == table_shape(reports[1]) and len(table_shape(reports[0])) > 10
    runs = sorted((tmp_path / "ray" / "default" / "compare_encodings" / "runs").glob("*.json"))
    assert len(runs) == 2


def test_a_wrong_ray_address_fails_in_seconds(tmp_path):
    port = free_port()  # nothing listens there
    start = time.monotonic()
    result = study(tmp_path, "--ray-address", f"127.0.0.1:{port}", "--tracking-uri", "http://127.0.0.1:9",
                   "--results-dir", str(tmp_path / "r"), timeout=120)
    # promised latency ("fails in seconds"): 6.9 s measured for the whole command on 2026-12-18; bound 60 s (> 5x)
    assert result.returncode == 2 and time.monotonic() - start < 60
    assert f"--ray-address 127.0.0.1:{port}: no Ray head answers there" in result.stderr
    assert "Traceback" not in result.stderr and not (tmp_path / "r").exists()
    result = study(tmp_path, "--ray-address", f"127.0.0.1:{port}", "--results-dir", str(tmp_path / "r"), timeout=120)
    assert result.returncode == 2 and "--ray-address: Ray workers log to MLflow" in result.stderr
