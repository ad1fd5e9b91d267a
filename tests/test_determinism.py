"""Same command, same seed, same machine: the same run, whatever else the machine runs.

The learner's torch threads are fixed when the run is built (`AlgorithmConfig.learner_threads`,
logged as the stage run's `execution.learner_threads` param), never chosen by the load: here a
het stage of the main CLI (512 arenas on 2 process runners, so the update's minibatches of 3,072
rows run on every thread the learner has) is trained alone and then beside two processes that
keep both cores busy; every iteration's losses and arena metrics, the evaluation table and the
final weights must be equal bit for bit.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from warp_het.cpus import usable_cpus

ROOT = Path(__file__).resolve().parent.parent
RUN = ["--preset", "smoke", "--stages", "het", "--arenas", "512", "--steps", "het=190k", "--eval-arenas", "4",
       "--no-progress", "--checkpoint-every", "3600"]
"""Two iterations of 98,304 agent-steps (minibatches of 3,072 rows: threaded updates)."""
_TIMES = ("wall_time", "time_")


def _train(workdir: Path) -> None:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    env.pop("MLFLOW_TRACKING_URI", None)
    proc = subprocess.run([sys.executable, "-m", "pipelines.curriculum", *RUN], cwd=workdir, env=env,
                          capture_output=True, text=True, timeout=1800)
    assert proc.returncode == 0, proc.stderr[-3000:]


def _busy_cpus() -> list[subprocess.Popen]:
    """One process per CPU, each spinning until killed."""
    return [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(max(2, usable_cpus()))]


def _outcome(workdir: Path) -> tuple[list[dict], dict, dict]:
    """(every iteration without its clock readings, the evaluation table, the final weights)."""
    from warp_het.curriculum.checkpoints import load_policy_weights

    final = sorted(workdir.glob("mlruns/checkpoints/*/het/set-*/evaluation.json"))
    assert len(final) == 1, final
    history = [{k: v for k, v in entry.items() if not k.startswith(_TIMES) and not k.endswith("_per_s")}
               for entry in json.loads((final[0].parent / "history.json").read_text())]
    return history, json.loads(final[0].read_text()), load_policy_weights(str(final[0].parent / "checkpoint.pt"))


def _learner_threads(workdir: Path) -> str:
    from mlflow.tracking import MlflowClient

    client = MlflowClient(tracking_uri=f"sqlite:///{workdir}/mlruns/mlflow.db")
    exp = client.get_experiment_by_name("warp-het-curriculum")
    (stage,) = [r for r in client.search_runs([exp.experiment_id]) if r.data.tags.get("stage") == "het"]
    return stage.data.params["execution.learner_threads"]


@pytest.mark.slow  # two 512-arena runs, one beside two spinning processes: ~2-4 min
def test_same_seed_same_run_alone_and_beside_a_busy_machine(tmp_path):
    alone, busy = tmp_path / "alone", tmp_path / "busy"
    alone.mkdir(), busy.mkdir()
    _train(alone)
    hogs = _busy_cpus()
    try:
        _train(busy)
    finally:
        for hog in hogs:
            hog.kill()
            hog.wait()
    (history_a, table_a, weights_a), (history_b, table_b, weights_b) = _outcome(alone), _outcome(busy)
    assert len(history_a) == 2
    assert history_a == history_b
    assert table_a == table_b
    assert weights_a.keys() == weights_b.keys()
    assert all(torch.equal(weights_a[k], weights_b[k]) for k in weights_a)
    threads = str(max(1, min(torch.get_num_threads(), usable_cpus())))
    assert _learner_threads(alone) == _learner_threads(busy) == threads


@pytest.mark.parametrize("preset, expected", [(None, "1000"), ("5", "5")])
def test_commands_bound_the_openmp_spin_unless_the_user_did(preset, expected):
    """Every command sets GOMP_SPINCOUNT before torch loads: `run_main` calls `setup_process`
    (warp_het.cpus.process_environment) before `main` imports torch, and importing the command module
    loads no torch; a value already in the environment is the user's and stays."""
    env = {k: v for k, v in os.environ.items() if k != "GOMP_SPINCOUNT"}
    if preset is not None:
        env["GOMP_SPINCOUNT"] = preset
    code = ("import sys, os, pipelines.curriculum; from warp_het.cli import setup_process; loaded = 'torch' in sys.modules; "
            "setup_process(); print(os.environ['GOMP_SPINCOUNT'], loaded)")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=env, capture_output=True, text=True, check=True)
    assert out.stdout.split() == [expected, "False"]
