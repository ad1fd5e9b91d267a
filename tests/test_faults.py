"""Faults an operator meets, end to end on tiny budgets: stop signals, dead runners, a killed
pipeline, damaged checkpoints, a tracking URI that does not answer, a tracking server that
goes away.

Every test stops the run at a point it controls (`warp_het.faults`: WARP_HET_HOLD makes the
pipeline wait after a given iteration until the test removes a marker file), never after a
race with the run's budget, so each passes on a fast machine and a slow one alike.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import holds
import psutil
import pytest
from servers import free_port, start_mlflow_server, stop

ROOT = Path(__file__).resolve().parent.parent
BASE = ["--preset", "smoke", "--stages", "het", "--steps", "het=40k", "--eval-arenas", "2", "--no-progress",
        "--checkpoint-every", "3600"]
INLINE = BASE + ["--backend", "inline", "--runners", "1"]
PROCESS = BASE + ["--backend", "process", "--runners", "2", "--arenas", "8"]
WAIT_S = holds.WAIT_S


def env_for(tmp_path: Path, hold: str | None = None) -> dict:
    env = {**os.environ, "PYTHONPATH": str(ROOT), "WARP_HET_HOLD_DIR": str(tmp_path / "holds")}
    env.pop("MLFLOW_TRACKING_URI", None)
    env.pop("WARP_HET_HOLD", None)
    if hold:
        env["WARP_HET_HOLD"] = hold
    return env


def start(args, tmp_path, hold=None) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "pipelines.curriculum", *args], cwd=tmp_path,
                            env=env_for(tmp_path, hold), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def run(args, tmp_path, hold=None, timeout=WAIT_S) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "pipelines.curriculum", *args], cwd=tmp_path,
                          env=env_for(tmp_path, hold), capture_output=True, text=True, timeout=timeout)


def wait_hold(proc, tmp_path, stage: str, iteration: int) -> tuple[Path, dict]:
    """Waits until the run holds at stage@iteration; returns the marker and what it says."""
    return holds.wait_hold(proc, tmp_path / "holds", stage, iteration)


def finish(proc, timeout=WAIT_S) -> tuple[str, str]:
    try:
        return proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        raise


def store(tmp_path):
    from mlflow.tracking import MlflowClient

    return MlflowClient(tracking_uri=f"sqlite:///{tmp_path}/mlruns/mlflow.db")


def statuses(tmp_path) -> dict[str, str]:
    """{'pipeline': status, <stage>: status} of the (single) pipeline in the store."""
    c = store(tmp_path)
    exp = c.get_experiment_by_name("warp-het-curriculum")
    out = {}
    for run in c.search_runs([exp.experiment_id], max_results=50):
        out[run.data.tags.get("stage", "pipeline")] = run.info.status
    return out


def segments_of(pid: int) -> list[str]:
    return sorted(p.name for p in Path("/dev/shm").glob(f"warp_het_{pid}_*"))


def wait_gone(pids, timeout=30.0) -> list[int]:
    """Pids still alive after `timeout` seconds."""
    deadline = time.monotonic() + timeout
    alive = list(pids)
    while alive and time.monotonic() < deadline:
        alive = [p for p in alive if psutil.pid_exists(p) and psutil.Process(p).status() != psutil.STATUS_ZOMBIE]
        time.sleep(0.05)
    return alive


def assert_quiet(err: str) -> None:
    assert "Traceback" not in err, err[-4000:]
    assert "leaked shared_memory" not in err, err[-4000:]
    assert "BrokenPipeError" not in err, err[-4000:]


def final_weights(tmp_path):
    import torch

    from warp_het.curriculum.checkpoints import load_policy_weights

    sets = sorted(tmp_path.glob("mlruns/checkpoints/*/het/set-*/checkpoint.pt"))
    return load_policy_weights(str(sets[-1])), torch


def evaluation(tmp_path) -> dict:
    tables = sorted(tmp_path.glob("mlruns/checkpoints/*/het/set-*/evaluation.json"))
    assert len(tables) == 1, tables
    return json.loads(tables[0].read_text())


# ------------------------------------------------------------------------------ stop signals
@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGHUP], ids=["INT", "HUP"])
def test_stop_signal_saves_and_marks_killed(tmp_path, signum):
    """SIGINT and SIGHUP (SIGTERM: the next test): checkpoint, runs KILLED, resume command,
    exit 128 + signal."""
    proc = start(INLINE, tmp_path, hold="het@2")
    wait_hold(proc, tmp_path, "het", 2)
    proc.send_signal(signum)
    out, err = finish(proc)
    assert proc.returncode == 128 + signum, (out[-2000:], err[-3000:])
    assert_quiet(err)
    assert f"interrupted ({signal.Signals(signum).name})" in out and "--resume" in out
    assert statuses(tmp_path) == {"pipeline": "KILLED", "het": "KILLED"}
    assert list(tmp_path.glob("mlruns/checkpoints/*/het/set-000000002/manifest.json"))


@pytest.mark.slow
def test_sigterm_then_resume_equals_uninterrupted_run(tmp_path):
    """SIGTERM at iteration 3: exit 143, runs KILLED, the resume command; resumed on the inline
    backend, the run ends exactly as one never stopped (weights and evaluation table)."""
    straight, stopped = tmp_path / "straight", tmp_path / "stopped"
    straight.mkdir(), stopped.mkdir()
    assert run(INLINE, straight).returncode == 0
    proc = start(INLINE, stopped, hold="het@3")
    wait_hold(proc, stopped, "het", 3)
    proc.send_signal(signal.SIGTERM)
    out, err = finish(proc)
    assert proc.returncode == 143, (out[-2000:], err[-3000:])
    assert_quiet(err)
    assert "interrupted (SIGTERM)" in out and "--resume" in out
    assert statuses(stopped) == {"pipeline": "KILLED", "het": "KILLED"}
    resumed = run(INLINE + ["--resume"], stopped)
    assert resumed.returncode == 0, resumed.stderr[-3000:]
    assert "resuming from" in resumed.stdout and "iteration 3" in resumed.stdout
    assert statuses(stopped) == {"pipeline": "FINISHED", "het": "FINISHED"}
    (a, torch), (b, _) = final_weights(straight), final_weights(stopped)
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
    assert evaluation(straight)["rows"] == evaluation(stopped)["rows"]


def test_sigterm_with_process_runners_leaves_nothing(tmp_path):
    """SIGTERM to the whole process group (as systemd and docker do): runners wait for the
    learner, the checkpoint holds their arenas, then every process and segment is gone."""
    proc = subprocess.Popen([sys.executable, "-m", "pipelines.curriculum", *PROCESS], cwd=tmp_path,
                            env={**env_for(tmp_path, "het@1")}, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, start_new_session=True)
    _, info = wait_hold(proc, tmp_path, "het", 1)
    assert len(info["runner_pids"]) == 2 and segments_of(proc.pid)
    os.killpg(proc.pid, signal.SIGTERM)
    out, err = finish(proc)
    assert proc.returncode == 143, (out[-2000:], err[-3000:])
    assert_quiet(err)
    assert wait_gone(info["runner_pids"]) == []
    assert segments_of(proc.pid) == []
    assert statuses(tmp_path) == {"pipeline": "KILLED", "het": "KILLED"}


@pytest.mark.slow
def test_sigkill_of_pipeline_then_resume_quietly(tmp_path):
    """The learner is SIGKILLed: runners exit quietly and remove the shared segments; --resume
    continues from the checkpoint set."""
    proc = start(PROCESS, tmp_path, hold="het@2")
    _, info = wait_hold(proc, tmp_path, "het", 2)
    proc.kill()
    out, err = finish(proc)
    assert wait_gone(info["runner_pids"]) == []
    assert_quiet(err)
    assert segments_of(proc.pid) == []
    resumed = run(PROCESS + ["--resume"], tmp_path)
    assert resumed.returncode == 0, resumed.stderr[-3000:]
    assert_quiet(resumed.stderr)
    assert "iteration 2" in resumed.stdout
    assert statuses(tmp_path) == {"pipeline": "FINISHED", "het": "FINISHED"}


@pytest.mark.slow
def test_sigterm_stops_a_study_like_ctrl_c(tmp_path):
    """A study: SIGTERM -> exit 143, its cell pipeline and the study run KILLED, the same command
    continues it."""
    flags = ["--types", "2", "--seed-list", "0,1", "--encodings", "ste", "--preset", "smoke", "--steps-scale", "0.004",
             "--arenas", "8", "--eval-arenas", "2", "--gif-frames", "0", "--backend", "inline", "--runners", "1",
             "--no-progress", "--results-dir", str(tmp_path / "results"),
             "--tracking-uri", f"sqlite:///{tmp_path}/mlruns/mlflow.db"]
    command = [sys.executable, "-m", "pipelines.compare_encodings", *flags]
    proc = subprocess.Popen(command, cwd=tmp_path, env=env_for(tmp_path, "het@1"), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    wait_hold(proc, tmp_path, "het", 1)
    proc.send_signal(signal.SIGTERM)
    out, err = finish(proc)
    assert proc.returncode == 143, (out[-2000:], err[-3000:])
    assert_quiet(err)
    assert "rerun the same command" in out
    c = store(tmp_path)
    experiment = c.get_experiment_by_name("compare_encodings (default world)")
    runs = c.search_runs([experiment.experiment_id], max_results=50)
    assert runs and {r.info.status for r in runs} == {"KILLED"}
    assert experiment.tags["warp_het.study_status"] == "KILLED"
    invocations = json.loads((tmp_path / "results" / "default" / "compare_encodings" / "invocations.json").read_text())
    assert [i["status"] for i in invocations] == ["interrupted"]
    again = subprocess.run(command, cwd=tmp_path, env=env_for(tmp_path), capture_output=True, text=True,
                           timeout=WAIT_S)
    assert again.returncode == 0, again.stderr[-3000:]
    assert "resuming its unfinished pipeline" in again.stdout


def test_sigterm_stops_a_benchmark_writing_nothing(tmp_path):
    output = tmp_path / "BENCH.md"
    proc = subprocess.Popen([sys.executable, "-m", "warp_het.bench", "sim", "--arenas", "4", "--no-two", "--profile", "0",
                             "--output", str(output)], cwd=tmp_path, env=env_for(tmp_path, "bench@0"),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    wait_hold(proc, tmp_path, "bench", 0)
    proc.send_signal(signal.SIGTERM)
    out, err = finish(proc)
    assert proc.returncode == 143, (out[-2000:], err[-3000:])
    assert "interrupted (SIGTERM)" in err and "Traceback" not in err
    assert not output.exists()


# ------------------------------------------------------------------------------ dead runners
def test_killed_runner_is_restarted_and_training_goes_on(tmp_path):
    proc = start(PROCESS, tmp_path, hold="het@1")
    marker, info = wait_hold(proc, tmp_path, "het", 1)
    victim = info["runner_pids"][1]
    os.kill(victim, signal.SIGKILL)
    assert wait_gone([victim]) == []
    marker.unlink()
    out, err = finish(proc)
    assert proc.returncode == 0, (out[-2000:], err[-3000:])
    assert "env runner 1 restarted (1 of 3 allowed)" in out and "SIGKILL" in out, out[-3000:]
    assert_quiet(err)
    c = store(tmp_path)
    het = next(r for r in c.search_runs([c.get_experiment_by_name("warp-het-curriculum").experiment_id])
               if r.data.tags.get("stage") == "het")
    assert max(m.value for m in c.get_metric_history(het.info.run_id, "runner_restarts")) == 1
    assert statuses(tmp_path) == {"pipeline": "FINISHED", "het": "FINISHED"}
    assert segments_of(proc.pid) == []


def test_runner_failure_past_the_limit_is_one_line(tmp_path):
    args = PROCESS + ["--max-runner-restarts", "0"]
    proc = start(args, tmp_path, hold="het@1")
    marker, info = wait_hold(proc, tmp_path, "het", 1)
    os.kill(info["runner_pids"][0], signal.SIGKILL)
    assert wait_gone([info["runner_pids"][0]]) == []
    marker.unlink()
    out, err = finish(proc)
    assert proc.returncode == 1, (out[-2000:], err[-3000:])
    assert_quiet(err)
    lines = [line for line in err.splitlines() if line.startswith("error:")]
    assert len(lines) == 1 and "env runner 0" in lines[0] and "SIGKILL" in lines[0], err[-3000:]
    assert "--resume" in err
    assert statuses(tmp_path) == {"pipeline": "FAILED", "het": "FAILED"}
    assert wait_gone(info["runner_pids"]) == [] and segments_of(proc.pid) == []


# ------------------------------------------------------------------------------ damaged checkpoints
def _stopped_with_two_sets(tmp_path) -> Path:
    """A run stopped at het@2 after holding at het@1: sets 1 and 2 on disk."""
    proc = start(INLINE, tmp_path, hold="het@1,het@2")
    marker, _ = wait_hold(proc, tmp_path, "het", 1)
    marker.unlink()
    wait_hold(proc, tmp_path, "het", 2)
    proc.send_signal(signal.SIGINT)
    finish(proc)
    assert proc.returncode == 130
    sets = sorted(tmp_path.glob("mlruns/checkpoints/*/het/set-*"))
    assert [s.name for s in sets] == ["set-000000001", "set-000000002"]
    return sets[0].parent.relative_to(tmp_path)


@pytest.mark.slow
def test_damaged_checkpoint_sets_are_named_and_skipped(tmp_path):
    """A file of the newest set cut short: named, the set before it used. Both sets damaged:
    the stage starts again with a warning. Never a traceback."""
    import shutil

    base = tmp_path / "base"
    base.mkdir()
    stage_dir = _stopped_with_two_sets(base)
    for name in ("history.json", "checkpoint.pt", "both"):
        work = tmp_path / name
        shutil.copytree(base, work)
        for set_name in (("set-000000001", "set-000000002") if name == "both" else ("set-000000002",)):
            damaged = work / stage_dir / set_name / ("checkpoint.pt" if name == "both" else name)
            damaged.write_bytes(damaged.read_bytes()[: damaged.stat().st_size // 2])
        resumed = run(INLINE + ["--resume"], work)
        assert resumed.returncode == 0, (name, resumed.stderr[-3000:])
        assert_quiet(resumed.stderr)
        if name == "both":
            assert "no intact checkpoint set" in resumed.stdout and "starts again" in resumed.stdout
        else:
            assert "set-000000002 is damaged" in resumed.stdout and name in resumed.stdout, resumed.stdout[-3000:]
            assert "resuming from" in resumed.stdout and "iteration 1" in resumed.stdout
        assert statuses(work) == {"pipeline": "FINISHED", "het": "FINISHED"}


@pytest.mark.slow
def test_damaged_checkpoint_of_a_finished_stage_runs_it_again(tmp_path):
    """het finished, seq stopped; het's final checkpoint then damaged: --resume names it and
    trains het again instead of starting seq from a broken file."""
    args = ["het,seq" if a == "het" else a for a in INLINE] + ["--steps", "seq=20k"]
    proc = start(args, tmp_path, hold="seq@1")
    wait_hold(proc, tmp_path, "seq", 1)
    proc.send_signal(signal.SIGINT)
    finish(proc)
    assert proc.returncode == 130
    [final] = tmp_path.glob("mlruns/checkpoints/*/het/set-*/evaluation.json")
    ckpt = final.parent / "checkpoint.pt"
    ckpt.write_bytes(ckpt.read_bytes()[:1000])
    resumed = run(args + ["--resume"], tmp_path)
    assert resumed.returncode == 0, resumed.stderr[-3000:]
    assert_quiet(resumed.stderr)
    assert "[het] finished earlier" in resumed.stdout and "the stage runs again" in resumed.stdout
    assert statuses(tmp_path) == {"pipeline": "FINISHED", "het": "FINISHED", "seq": "FINISHED"}


# ------------------------------------------------------------------------------ tracking
def test_unreachable_tracking_uri_fails_fast_naming_it(tmp_path):
    uri = f"http://127.0.0.1:{free_port()}"
    proc = run(INLINE + ["--tracking-uri", uri], tmp_path, timeout=120)
    assert proc.returncode == 2, proc.stderr[-3000:]
    assert uri in proc.stderr and "Traceback" not in proc.stderr
    assert not list(tmp_path.glob("mlruns/checkpoints/*"))  # nothing trained


def test_unreachable_tracking_uri_fails_a_study_fast_naming_it(tmp_path):
    uri = f"http://127.0.0.1:{free_port()}"
    proc = subprocess.run([sys.executable, "-m", "pipelines.compare_encodings", "--preset", "smoke", "--seeds", "2",
                           "--tracking-uri", uri, "--results-dir", str(tmp_path / "results"), "--no-progress"],
                          cwd=tmp_path, env=env_for(tmp_path), capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2, proc.stderr[-3000:]
    assert uri in proc.stderr and "Traceback" not in proc.stderr
    assert not (tmp_path / "results" / "default" / "compare_encodings").exists()  # nothing written


@pytest.mark.slow
def test_tracking_server_gone_mid_run(tmp_path):
    """The server dies mid-stage: training goes on; the stage's end cannot be recorded, so the
    run ends with its checkpoint set, one line naming the failure and the resume command; with
    the server back, --resume finishes the stage without training it again."""
    port = free_port()
    uri = f"http://127.0.0.1:{port}"
    args = INLINE + ["--tracking-uri", uri]
    server = start_mlflow_server(tmp_path, port)
    try:
        proc = start(args, tmp_path, hold="het@1")
        marker, _ = wait_hold(proc, tmp_path, "het", 1)
        stop(server)
        marker.unlink()
        out, err = finish(proc)
        assert proc.returncode == 1, (out[-2000:], err[-3000:])
        assert "Traceback" not in err
        lines = [line for line in err.splitlines() if line.startswith("error:")]
        assert len(lines) == 1 and "--resume" in err, err[-3000:]
        sets = sorted(tmp_path.glob("mlruns/checkpoints/*/het/set-*"))
        assert sets and (sets[-1] / "evaluation.json").exists()  # the stage trained to its end
        server = start_mlflow_server(tmp_path, port)
        resumed = run(args + ["--resume"], tmp_path)
        assert resumed.returncode == 0, resumed.stderr[-3000:]
        from mlflow.tracking import MlflowClient

        c = MlflowClient(tracking_uri=uri)
        runs = c.search_runs([c.get_experiment_by_name("warp-het-curriculum").experiment_id])
        assert sorted(r.info.status for r in runs) == ["FINISHED", "FINISHED"]
        het = next(r for r in runs if r.data.tags.get("stage") == "het")
        steps = [m.step for m in c.get_metric_history(het.info.run_id, "cum_reward_per_1000")]
        assert max(steps) >= 40_000  # the iterations trained while the server was down were sent
    finally:
        stop(server)
