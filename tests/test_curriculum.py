"""End-to-end tests of `python -m pipelines.curriculum` in temporary directories.

Each test runs the real CLI in a subprocess (cwd = a temp dir, so `mlruns/` lands there) and
reads the MLflow store back with MlflowClient.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
from pathlib import Path

import holds
from servers import free_port, start_mlflow_server, stop

ROOT = Path(__file__).resolve().parent.parent
TINY = ["--preset", "smoke", "--steps", "het=40k", "--steps", "seq=20k", "--steps", "col=20k",
        "--eval-arenas", "4", "--no-progress"]


def run_cli(args, cwd, timeout=600, env=None, check=True):
    full_env = {**os.environ, "PYTHONPATH": str(ROOT), **(env or {})}
    full_env.pop("MLFLOW_TRACKING_URI", None) if env is None or "MLFLOW_TRACKING_URI" not in env else None
    proc = subprocess.run([sys.executable, "-m", "pipelines.curriculum", *args], cwd=cwd, env=full_env,
                          capture_output=True, text=True, timeout=timeout)
    if check and proc.returncode != 0:
        raise AssertionError(f"exit {proc.returncode}\nstdout:\n{proc.stdout[-4000:]}\nstderr:\n{proc.stderr[-4000:]}")
    return proc


def client(uri):
    from mlflow.tracking import MlflowClient

    return MlflowClient(tracking_uri=uri)


def runs_of(c, experiment="warp-het-curriculum"):
    exp = c.get_experiment_by_name(experiment)
    assert exp is not None
    runs = c.search_runs([exp.experiment_id], max_results=100)
    parents = [r for r in runs if "mlflow.parentRunId" not in r.data.tags]
    children = [r for r in runs if "mlflow.parentRunId" in r.data.tags]
    return parents, children


def check_pipeline(c, stages=("het", "seq", "col")):
    parents, children = runs_of(c)
    assert len(parents) == 1 and parents[0].info.status == "FINISHED"
    parent = parents[0]
    by_stage = {r.data.tags["stage"]: r for r in children}
    assert sorted(by_stage) == sorted(stages)
    het = by_stage["het"]
    for stage, run in by_stage.items():
        tags, data = run.data.tags, run.data
        assert run.info.status == "FINISHED"
        assert tags["mlflow.parentRunId"] == parent.info.run_id
        assert tags["encoding"] == "ste" and tags["types"] == "3" and tags["seed"] == "0"
        assert tags["init_from"] == ("scratch" if stage == "het" else het.info.run_id)
        assert data.params["stage.name"] == stage
        assert "algorithm.training.lr" in data.params or any(k.startswith("algorithm.") for k in data.params)
        for key in ("cum_reward_per_1000", "task_completion_per_1000", "agent_steps_per_s", "entropy",
                    "eval_task_completion"):
            assert key in data.metrics, (stage, key, sorted(data.metrics))
        history = c.get_metric_history(run.info.run_id, "cum_reward_per_1000")
        assert len(history) >= 2
        names = {a.path for a in c.list_artifacts(run.info.run_id)}
        assert {"evaluation.json", "evaluation.md", "training_curves.png", f"{stage}_policy.gif", "checkpoint"} <= names
        table = json.loads(Path(c.download_artifacts(run.info.run_id, "evaluation.json")).read_text())
        metrics = [row["metric"] for row in table["rows"]]
        assert "right A" in metrics and "wrong C" in metrics and "cumulative reward" in metrics
        if stage == "col":
            assert "waiting A" in metrics
    # The pipeline's own run, the row a newcomer sees first, charts every stage: its evaluation results and
    # its training curves (a history of more than one step), equal to the stage run's.
    for stage, run in by_stage.items():
        for key in ("eval_task_completion", "eval_cum_reward"):
            assert parent.data.metrics[f"{stage}/{key}"] == run.data.metrics[key], (stage, key)
        curve = c.get_metric_history(parent.info.run_id, f"{stage}/cum_reward_per_1000")
        assert len(curve) >= 2 and [(m.step, m.value) for m in curve] == \
            [(m.step, m.value) for m in c.get_metric_history(run.info.run_id, "cum_reward_per_1000")]
    return parent, by_stage


def test_smoke_pipeline_end_to_end(tmp_path):
    proc = run_cli(TINY, tmp_path)
    assert "Evaluation: 3-type col" in proc.stdout
    uri = f"sqlite:///{tmp_path}/mlruns/mlflow.db"
    parent, _ = check_pipeline(client(uri))
    # pipelines of one setting are told apart by their start time; the last line says where to look
    assert parent.info.run_name.startswith("curriculum-3type-ste-seed0-") and parent.info.run_name[-11:-7].isdigit()
    last = proc.stdout.strip().splitlines()[-1]
    assert last.startswith("then open http://127.0.0.1:5000/#/experiments/") and last.endswith(parent.info.run_id)
    assert "mlflow ui --backend-store-uri sqlite:///mlruns/mlflow.db --port 5000" in proc.stdout


def test_an_unknown_tracking_scheme_is_one_line_naming_the_flag(tmp_path):
    proc = run_cli(["--tracking-uri", "nonsense://x", "--no-progress"], tmp_path, check=False, timeout=120)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert proc.stderr.strip().splitlines()[-1].startswith("python -m pipelines.curriculum: error: --tracking-uri "
                                                           "'nonsense://x': unknown scheme 'nonsense'")
    assert not (tmp_path / "mlruns").exists()


def test_bad_cli_input_exits_2(tmp_path):
    for args, needle in ((["--stages", "col,het"], "het,seq,col"), (["--stages", "het,foo"], "het,seq,col"),
                         (["--encoding", "bad"], "ste"), (["--steps", "het=lots"], "--steps 'het=lots': expected a step count"),
                         (["--steps", "het=-5"], "--steps 'het=-5'"),
                         (["--steps", "xyz=1M"], "het"), (["--runners", "0"], "--runners"),
                         (["--resume"], "--resume")):
        proc = run_cli(args + ["--no-progress"], tmp_path, check=False, timeout=120)
        assert proc.returncode == 2, (args, proc.returncode, proc.stderr[-2000:])
        assert needle in proc.stderr, (args, proc.stderr[-2000:])


def test_stage_and_tracking_errors_name_fields_and_the_clis_name_flags(tmp_path, capsys):
    """stages.py and tracking.py (the library) name fields; pipelines.curriculum and
    pipelines.evaluate say the flags instead (`options.flag_message`), exit code 2."""
    import pytest

    from pipelines import curriculum, evaluate
    from warp_het.curriculum import stages, tracking
    from warp_het.options import flag_message

    with pytest.raises(ValueError, match=r"^stages: unknown stage\(s\) \['foo'\]"):
        stages.parse_stages("het,foo")
    with pytest.raises(ValueError, match=r"^init_from must be one of"):
        stages.plan(("het",), 3, init_mode="bad")
    with pytest.raises(ValueError, match=r"^steps names stage\(s\) \['seq'\] that are not among the stages het$"):
        stages.plan(("het",), 3, steps={"seq": 10})
    with pytest.raises(ValueError, match=r"^tracking_uri must be a URI"):
        tracking.resolve_tracking_uri("mlruns/x.db")
    blocker = tmp_path / "a-file"
    blocker.write_text("")
    with pytest.raises(tracking.TrackingUnreachable, match=r"; pass another tracking_uri$"):
        tracking.resolve_tracking_uri(f"sqlite:///{blocker}/mlflow.db")

    parser = curriculum.build_parser()
    assert flag_message(parser, "init_from must be one of ('het',), got 'bad'") == \
        "--init-from must be one of ('het',), got 'bad'"
    assert flag_message(parser, "MLflow store sqlite:///a_b/c_d.db: no; pass another tracking_uri") == \
        "MLflow store sqlite:///a_b/c_d.db: no; pass another --tracking-uri"
    assert flag_message(evaluate.build_parser(), "stage: run 1 has stages ['het'], not 'col'") == \
        "--stage: run 1 has stages ['het'], not 'col'"
    for argv, needle in ((["--stages", "het,foo"], "--stages: unknown stage(s) ['foo']"),
                         (["--stages", "het", "--steps", "seq=1M"], "--steps names stage(s) ['seq']"),
                         (["--stages", "het", "--tracking-uri", f"sqlite:///{blocker}/mlflow.db"],
                          "; pass another --tracking-uri")):
        with pytest.raises(SystemExit) as exit_info:
            curriculum.main(argv + ["--no-progress", "--checkpoint-dir", str(tmp_path / "checkpoints")])
        assert exit_info.value.code == 2
        assert needle in capsys.readouterr().err, argv


def test_interrupt_then_resume(tmp_path):
    """Ctrl-C mid-stage saves a checkpoint and marks runs KILLED; --resume finishes without redoing het.

    The run holds after seq's first iteration (warp_het.faults) and is interrupted there, so the
    test never races the budget."""
    args = ["--preset", "smoke", "--stages", "het,seq", "--steps", "het=40k", "--steps", "seq=40k",
            "--eval-arenas", "4", "--no-progress", "--backend", "inline", "--runners", "1"]
    env = {**os.environ, "PYTHONPATH": str(ROOT), "WARP_HET_HOLD": "seq@1", "WARP_HET_HOLD_DIR": str(tmp_path / "holds")}
    env.pop("MLFLOW_TRACKING_URI", None)
    proc = subprocess.Popen([sys.executable, "-m", "pipelines.curriculum", *args], cwd=tmp_path, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    uri = f"sqlite:///{tmp_path}/mlruns/mlflow.db"
    holds.wait_hold(proc, tmp_path / "holds", "seq", 1)
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, (out[-2000:], err[-3000:])
    assert "--resume" in out
    c = client(uri)
    parents, children = runs_of(c)
    assert parents[0].info.status == "KILLED"
    by_stage = {r.data.tags["stage"]: r for r in children}
    assert by_stage["het"].info.status == "FINISHED" and by_stage["seq"].info.status == "KILLED"
    assert list(tmp_path.glob("mlruns/checkpoints/*/seq/set-000000001/checkpoint.pt"))
    proc2 = run_cli(args + ["--resume"], tmp_path)
    assert "finished earlier" in proc2.stdout
    parents, children = runs_of(c)
    assert len(parents) == 1 and parents[0].info.status == "FINISHED"
    assert len(children) == 2 and all(r.info.status == "FINISHED" for r in children)


def test_stale_running_runs_are_closed(tmp_path):
    """A run left RUNNING by a process that no longer exists is marked KILLED at the next start."""
    from warp_het.curriculum import tracking

    uri = tracking.resolve_tracking_uri(f"sqlite:///{tmp_path}/mlruns/mlflow.db")
    c = tracking.client_for(uri)
    exp = tracking.experiment_id(c, "stale", uri)
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    run = c.create_run(exp, tags={"warp_het.host": socket.gethostname(), "warp_het.pid": str(dead.pid)})
    alive = c.create_run(exp, tags=tracking.owner_tags())
    assert tracking.close_stale_runs(c, exp) == [run.info.run_id]
    assert c.get_run(run.info.run_id).info.status == "KILLED"
    assert c.get_run(alive.info.run_id).info.status == "RUNNING"


def test_pipeline_against_mlflow_server(tmp_path):
    port = free_port()
    server = start_mlflow_server(tmp_path, port)
    try:
        uri = f"http://127.0.0.1:{port}"
        run_cli(TINY + ["--tracking-uri", uri, "--backend", "inline", "--runners", "1"], tmp_path)
        check_pipeline(client(uri))
        assert not (tmp_path / "mlruns" / "mlflow.db").exists()
    finally:
        stop(server)


def test_final_train_window_covers_one_episode():
    from warp_het.curriculum.finish import final_train_window

    assert final_train_window(1000, 16) == 63  # 63 x 16 = 1008 steps >= one 1000-step episode
    assert final_train_window(1000, 200) == 5 and final_train_window(20, 8) == 5  # at least 5
    assert final_train_window(64, 16) == 5 and final_train_window(96, 16) == 6


def test_settings_errors_name_fields_and_the_cli_names_flags():
    """PipelineSettings (the library) names its fields; the command line says the flag of the
    field instead (exit code 2 in test_bad_cli_input_exits_2)."""
    import pytest

    from pipelines import curriculum
    from warp_het.curriculum.settings import PipelineSettings
    from warp_het.options import flag_message

    with pytest.raises(ValueError, match=r"^max_runner_restarts must be an int >= 0, got -1$"):
        PipelineSettings(max_runner_restarts=-1)
    with pytest.raises(ValueError, match=r"^arenas must be >= runners \(2\), got 1$"):
        PipelineSettings(arenas=1)
    with pytest.raises(ValueError, match=r"^eval_steps must be an int >= 1, got 0$"):
        PipelineSettings(eval_steps=0)
    parser = curriculum.build_parser()
    assert flag_message(parser, "max_runner_restarts must be an int >= 0, got -1") == \
        "--max-runner-restarts must be an int >= 0, got -1"
    assert flag_message(parser, "checkpoint_every_s must be > 0") == "--checkpoint-every must be > 0"
    assert flag_message(parser, "eval_steps must be an int >= 1, got 0") == "eval_steps must be an int >= 1, got 0"
    assert PipelineSettings.max_runner_restarts == 3 and PipelineSettings.runners == 2  # RunnerSettings' defaults


def test_training_curves_have_one_clock_and_a_panel_each_for_right_and_wrong(tmp_path, monkeypatch):
    """With a decision period the history has every rate per 1000 decisions and per 1000 physics
    steps; the figure draws the decision clock only, right and wrong per label in panels of their
    own, and the labels once, in a legend outside the panels."""
    import matplotlib.figure

    from warp_het.curriculum import artifacts

    history = [{"agent_steps": (i + 1) * 1e5, "cum_reward_per_1000": float(i), "task_completion_per_1000": float(i),
                **{f"{kind}_per_1000_{clock}{label}": float(i) for kind in ("right", "wrong")
                   for clock in ("decisions_", "steps_") for label in ("A", "B", "C")},
                **{f"{kind}_per_1000_{clock}": 1.0 for kind in ("right", "wrong") for clock in ("decisions", "steps")}}
               for i in range(5)]
    seen = {}
    save = matplotlib.figure.Figure.savefig

    def keep(fig, *args, **kwargs):
        seen["axes"] = [(ax.get_title(), [line.get_label() for line in ax.get_lines()]) for ax in fig.axes]
        seen["legends"] = [[t.get_text() for t in legend.get_texts()] for legend in fig.legends]
        seen["inside"] = [ax.get_legend() is not None for ax in fig.axes]
        return save(fig, *args, **kwargs)

    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", keep)
    artifacts.plot_curves(history, tmp_path / "curves.png", "test")
    assert (tmp_path / "curves.png").stat().st_size > 0
    titles = [t for t, _ in seen["axes"]]
    assert titles == ["cumulative reward / 1000 decisions", "task completion / 1000 decisions",
                      "right interactions / 1000 decisions", "wrong interactions / 1000 decisions"]
    assert [lines for _, lines in seen["axes"][2:]] == [["A", "B", "C"], ["A", "B", "C"]]
    assert seen["legends"] == [["A", "B", "C"]] and not any(seen["inside"])  # one legend, outside the panels
