"""The curriculum pipeline (paper Algorithm 2): train het, fine-tune seq and col, track in MLflow.

One MLflow parent run per pipeline and a nested run per stage. A stage run holds the full
config as params, the tags `stage`, `encoding`, `types`, `seed`, `world`, `init_from` (the source
stage's run id), metrics per iteration (sent by a background thread), and artifacts: the final
checkpoint, the evaluation table (JSON and markdown), the training curves (PNG) and a GIF of
the evaluated policy in one arena.

Faults (docs/faults.md):
- a stop (Ctrl-C, SIGTERM, SIGHUP: `warp_het.signals.Interrupted`) saves a checkpoint set,
  marks the runs KILLED and prints the resume command;
- a runner that dies or hangs is restarted (`max_runner_restarts` times per runner; each restart
  is printed and counted in the `runner_restarts` metric); past the limit the runs are marked
  FAILED and the error is one line (see `pipelines.curriculum`);
- checkpoints are written as checksummed sets (`warp_het.curriculum.checkpoints`), the last two kept; on
  resume a damaged set is named and the one before it used, or the stage starts again;
- any other exception marks the runs FAILED; runs left RUNNING by a killed process are closed
  at the next start; `resume=True` reopens the latest unfinished pipeline with the same
  settings, reuses its finished stages and continues an interrupted stage from its newest
  intact checkpoint set.
"""

from __future__ import annotations

import json
import os
import shlex
import sys
import time
from pathlib import Path

import numpy as np

from warp_het import faults
from warp_het.curriculum import stages as stage_lib
from warp_het.curriculum import tracking
from warp_het.curriculum.checkpoints import (
    CheckpointStore,
    DamagedCheckpoint,
    load_policy_weights,
    verify_file,
)
from warp_het.curriculum.settings import NothingToResume, PipelineSettings, build_algorithm, stage_seed_offset
from warp_het.curriculum.finish import StageRuns, finish_stage
from warp_het.curriculum.metric_logger import MetricLogger
from warp_het.sim import presets

__all__ = ["CurriculumPipeline", "PIPELINE_CURVES", "RESULT_TAG"]
from warp_het.signals import shielded, signal_name

RESULT_TAG = "warp_het.result"
"""A stage run's result (run id, checkpoint, evaluation summary...) as JSON; with `single_run`
one tag per stage, `warp_het.result.<stage>`."""
RUNNING_STAGE_TAG = "warp_het.stage"
PIPELINE_CURVES = ("cum_reward_per_1000", "task_completion_per_1000", "right_wrong_ratio", "agent_steps_per_s")
"""The training curves a pipeline's own run carries per stage, as `<stage>/<metric>` over the stage's
agent-steps (beside each stage's `<stage>/eval_*` results), so the pipeline's row in the MLflow UI
charts them without opening its stage runs; the stage runs keep every metric."""
"""`single_run`: the stage being trained (found unfinished by --resume)."""


class CurriculumPipeline:
    """Runs the stages of `settings`, logging to the MLflow store at `tracking_uri`."""

    def __init__(self, settings: PipelineSettings, tracking_uri: str | None = None, resume: bool = False,
                 progress: bool = True, argv: list[str] | None = None, out=sys.stdout,
                 parent_run_id: str | None = None, run_name: str | None = None,
                 given: dict[str, dict] | None = None, start: dict | None = None,
                 tags: dict[str, str] | None = None, single_run: bool = False):
        """parent_run_id: nest this pipeline's run under another (a Ray task passes the run it resumes under).

        given: {stage: result} of stages already trained elsewhere with these same settings (a
        study passes the het result of its encoding runs): each is recorded as a FINISHED child
        run tagged `warp_het.adopted_from` and is not retrained; later stages start from its
        checkpoint.

        start: the result (run_id, checkpoint) named by `settings.start_from`, whose weights the
        first stage starts from; needed to train that stage, not to find finished results.

        tags: more tags of the pipeline run (a study's cell: study, cell, stage, arm...).
        single_run: one MLflow run holds the whole pipeline (a study cell, which trains one
        stage): its stages log their params (`stage.*`, `algorithm.*`), per-iteration and
        evaluation metrics into it, their artifacts under `<stage>/`, and their results as tags
        `warp_het.result.<stage>` (an adopted stage: that tag and `warp_het.adopted_from.<stage>`),
        so the MLflow UI's runs table and chart view show one run per cell and nothing nested.
        """
        if start is not None and not settings.start_from:
            raise ValueError("start: given, but settings.start_from names no run to start from")
        self.start = start
        self.tags = {k: str(v) for k, v in (tags or {}).items()}
        self.single_run = single_run
        unknown = sorted(set(given or {}) - set(settings.stages))
        if unknown:
            raise ValueError(f"given: stage(s) {unknown} are not in the pipeline's stages {','.join(settings.stages)}")
        self.given = dict(given or {})
        self.settings = settings
        self.outer_parent_id = parent_run_id
        self.run_name = run_name
        self.uri = tracking.resolve_tracking_uri(tracking_uri)
        tracking.check_tracking_uri(self.uri)  # a server that does not answer fails here, in seconds
        self.resume = resume
        self.progress = progress
        self.argv = argv
        self.out = out
        self.client = tracking.client_for(self.uri)
        self.exp_id = tracking.experiment_id(self.client, settings.experiment, self.uri)
        self.closed = tracking.close_stale_runs(self.client, self.exp_id)
        self.parent_id: str | None = None
        self.results: dict[str, dict] = {}

    # Runs ------------------------------------------------------------------------------------
    def _say(self, text: str) -> None:
        print(text, file=self.out, flush=True)

    def _unfinished(self, key: str) -> str | None:
        runs = self.client.search_runs(
            [self.exp_id], filter_string=f"tags.`warp_het.pipeline_key` = '{key}'",
            order_by=["attributes.start_time DESC"], max_results=20)
        for run in runs:
            if run.info.status != "FINISHED" and run.data.tags.get("mlflow.parentRunId") == self.outer_parent_id:
                return run.info.run_id
        return None

    def _find_resumable(self) -> str:
        found = self._unfinished(self.settings.key())
        if found is not None:
            return found
        for world, key in self.settings.other_world_keys().items():  # a run cannot change worlds
            if self._unfinished(key) is not None:
                raise NothingToResume(
                    f"--resume: the unfinished pipeline with these settings was run with --world {world}, not "
                    f"--world {self.settings.world}; a run cannot change worlds: resume it with --world {world}")
        raise NothingToResume(
            f"--resume: no unfinished pipeline with these settings in experiment {self.settings.experiment!r} "
            f"at {self.uri}; run without --resume to start one")

    def finished_results(self) -> dict[str, dict] | None:
        """Results of the latest FINISHED pipeline with these settings in the store, or None
        (a study uses this to reuse runs instead of retraining them)."""
        runs = self.client.search_runs(
            [self.exp_id], filter_string=f"tags.`warp_het.pipeline_key` = '{self.settings.key()}' "
                                         f"and attributes.status = 'FINISHED'",
            order_by=["attributes.start_time DESC"], max_results=1)
        if not runs:
            return None
        self.parent_id = runs[0].info.run_id
        results = {stage: rec[2] for stage, rec in self._stage_records().items() if rec[0] == "FINISHED" and rec[2]}
        return results if set(results) == set(self.settings.stages) else None

    def _stage_records(self) -> dict[str, tuple[str, str, dict | None]]:
        """{stage: (status, run id, result or None)} of this pipeline's stages so far: its child
        runs, or with `single_run` the tags of its one run."""
        if self.single_run:
            run = self.client.get_run(self.parent_id)
            out = {}
            for key, value in run.data.tags.items():
                if key.startswith(RESULT_TAG + "."):
                    out[key[len(RESULT_TAG) + 1:]] = ("FINISHED", self.parent_id, json.loads(value))
            running = run.data.tags.get(RUNNING_STAGE_TAG)
            if running and running not in out:
                out[running] = ("RUNNING", self.parent_id, None)
            return out
        runs = self.client.search_runs([self.exp_id], filter_string=f"tags.`mlflow.parentRunId` = '{self.parent_id}'",
                                       order_by=["attributes.start_time DESC"], max_results=100)
        out = {}
        for run in runs:
            result = run.data.tags.get(RESULT_TAG)
            out.setdefault(run.data.tags.get("stage"), (run.info.status, run.info.run_id,
                                                        json.loads(result) if result else None))
        return out

    def _start_parent(self) -> None:
        s = self.settings
        if self.resume:
            self.parent_id = self._find_resumable()
            self.client.update_run(self.parent_id, status="RUNNING")
            self.client.set_tag(self.parent_id, "warp_het.pid", str(os.getpid()))
            self._say(f"resuming pipeline run {self.parent_id}")
            return
        tags = {"pipeline": "curriculum", "stages": ",".join(s.stages), "encoding": s.encoding, "types": str(s.types),
                "seed": str(s.seed), "preset": s.preset, "world": s.world, "warp_het.pipeline_key": s.key(),
                **self.tags, **tracking.owner_tags()}
        if self.outer_parent_id:
            tags["mlflow.parentRunId"] = self.outer_parent_id
        if self.argv is not None:
            tags["command"] = "python -m pipelines.curriculum " + shlex.join(self.argv)
        started = time.strftime("%m%d-%H%M%S", time.gmtime())  # pipelines of one setting told apart in the UI
        run = self.client.create_run(self.exp_id, tags=tags,
                                     run_name=self.run_name or f"curriculum-{s.types}type-{s.encoding}-seed{s.seed}"
                                     + ("" if s.world == presets.DEFAULT_WORLD else f"-{s.world}") + f"-{started}")
        self.parent_id = run.info.run_id
        tracking.log_params(self.client, self.parent_id, tracking.flatten("", s.to_dict()))

    def _checkpoint_dir(self, stage: str) -> Path:
        return Path(self.settings.checkpoint_dir) / self.parent_id / stage

    # The pipeline -----------------------------------------------------------------------------
    def resume_command(self) -> str | None:
        """The command that continues this pipeline (None when it is not run from the CLI)."""
        if self.argv is None:
            return None
        resume = "" if "--resume" in self.argv else " --resume"
        return f"python -m pipelines.curriculum {shlex.join(self.argv)}{resume}".replace("  ", " ")

    def _terminate_runs(self, status: str) -> None:
        for run_id in filter(None, (self._current_child, self.parent_id)):
            try:
                self.client.set_terminated(run_id, status=status)
            except Exception as error:  # e.g. the tracking server is gone: say so, do not hide the cause
                self._say(f"could not mark MLflow run {run_id} {status} at {self.uri}: {str(error).splitlines()[0][:200]}")

    def run(self) -> dict[str, dict]:
        """Runs every stage; returns {stage: {"run_id", "table", "checkpoint"}}."""
        self._start_parent()
        records = self._stage_records() if self.resume else {}
        logger = MetricLogger(self.client)
        try:
            for spec in self.settings.plan():
                status, record_id, result = records.get(spec.name, (None, None, None))
                if status == "FINISHED" and result is not None:
                    try:
                        verify_file(result["checkpoint"])
                    except (FileNotFoundError, DamagedCheckpoint) as error:
                        self._say(f"[{spec.name}] finished earlier in run {record_id}, but its checkpoint "
                                  f"cannot be used ({error}); the stage runs again")
                    else:
                        self.results[spec.name] = result
                        self._say(f"[{spec.name}] finished earlier in run {record_id}; reused")
                        continue
                if spec.name in self.given:
                    self._adopt(spec, self.given[spec.name])
                    continue
                self._run_stage(spec, record_id, logger)
            if not logger.close():
                self._say(f"warning: {logger.unsent} metric points could not be sent to {self.uri} "
                          f"({logger.last_error})")
            self.client.set_terminated(self.parent_id, status="FINISHED")
        except KeyboardInterrupt as error:
            with shielded():
                logger.close(timeout_s=10.0)
                self._terminate_runs("KILLED")
                command = self.resume_command()
                self._say(f"\ninterrupted ({signal_name(error)}): checkpoint saved; runs marked KILLED." +
                          (f" Resume with:\n  {command}" if command else ""))
            raise
        except BaseException:
            logger.close(timeout_s=10.0)
            self._terminate_runs("FAILED")
            raise
        return self.results

    _current_child: str | None = None

    def _adopt(self, spec: stage_lib.StageSpec, result: dict) -> None:
        """Records a stage trained elsewhere (see `given`) as a finished child run (`single_run`:
        as tags of the pipeline's run)."""
        s = self.settings
        if self.single_run:
            self.client.set_tag(self.parent_id, f"warp_het.adopted_from.{spec.name}", str(result.get("run_id", "")))
            self.client.set_tag(self.parent_id, f"{RESULT_TAG}.{spec.name}", json.dumps(result))
            self.results[spec.name] = result
            self._say(f"[{spec.name}] adopted from run {result.get('run_id')} (trained elsewhere with these settings)")
            return
        tags = {"stage": spec.name, "encoding": s.encoding, "types": str(s.types), "seed": str(s.seed),
                "world": s.world, "init_from": "adopted", "init_from_stage": spec.init_from or "",
                "warp_het.adopted_from": str(result.get("run_id", "")), "warp_het.result": json.dumps(result),
                "mlflow.parentRunId": self.parent_id, **tracking.owner_tags()}
        run = self.client.create_run(self.exp_id, tags=tags, run_name=f"{spec.name} (adopted)")
        self.client.set_terminated(run.info.run_id, status="FINISHED")
        self.results[spec.name] = result
        self._say(f"[{spec.name}] adopted from run {result.get('run_id')} (trained elsewhere with these settings)")

    def _run_stage(self, spec: stage_lib.StageSpec, run_id: str | None, logger: MetricLogger) -> str:
        s = self.settings
        starts = bool(s.start_from) and spec.name == s.plan()[0].name
        if starts and self.start is None:
            raise ValueError(f"stage {spec.name} starts from run {s.start_from} (start_from), whose result was not "
                             f"given (CurriculumPipeline(start=...))")
        config, algo = build_algorithm(s, spec.name, seed_offset=stage_seed_offset(s, spec.name))
        arena = s.arena_config(spec.name)
        store = CheckpointStore(self._checkpoint_dir(spec.name))
        source = self.results.get(spec.init_from) if spec.init_from else None
        if starts:
            source = self.start  # another run's het
        history: list[dict] = []
        ready = False  # a stop before the weights are in place saves nothing (the older set stays)
        try:
            if spec.init_from and source is None:
                raise RuntimeError(f"stage {spec.name} starts from {spec.init_from}, which has no result")
            resumed = False
            if run_id is not None:
                if not self.single_run:
                    self._current_child = run_id
                    self.client.update_run(run_id, status="RUNNING")
                    self.client.set_tag(run_id, "warp_het.pid", str(os.getpid()))
                resumed, history = self._restore(spec, algo, store)
                self._relog_missing(spec, run_id, history, logger)
            elif self.single_run:
                run_id = self.parent_id
                for key, value in {"init_from": source["run_id"] if source else "scratch",
                                   "init_from_stage": spec.init_from or "", RUNNING_STAGE_TAG: spec.name}.items():
                    self.client.set_tag(run_id, key, value)
                tracking.log_params(self.client, run_id, tracking.flatten("", {"stage": spec.to_dict(),
                                                                              "algorithm": config.to_dict(),
                                                                              "execution": algo.execution()}))
            else:
                tags = {"stage": spec.name, "encoding": s.encoding, "types": str(s.types), "seed": str(s.seed),
                        "world": s.world, "init_from": source["run_id"] if source else "scratch",
                        "init_from_stage": spec.init_from or "", "mlflow.parentRunId": self.parent_id,
                        **tracking.owner_tags()}
                run = self.client.create_run(self.exp_id, tags=tags, run_name=f"{spec.name}")
                run_id = run.info.run_id
                self._current_child = run_id
                params = tracking.flatten("", {"pipeline": s.to_dict(), "stage": spec.to_dict(),
                                               "algorithm": config.to_dict(), "execution": algo.execution()})
                tracking.log_params(self.client, run_id, params)
            if not self.single_run:
                self._current_child = run_id
            if not resumed and source is not None:
                algo.set_weights(load_policy_weights(source["checkpoint"]))
            ready = True
            self._train(algo, spec, run_id, logger, store, history)
            result = finish_stage(self.settings, StageRuns(self.client, run_id, self.parent_id, self._say), algo, spec,
                                  arena, store, history)
            self.results[spec.name] = result
            if self.single_run:
                self.client.set_tag(run_id, f"{RESULT_TAG}.{spec.name}", json.dumps(result))
            else:
                self.client.set_tag(run_id, RESULT_TAG, json.dumps(result))
                self.client.set_terminated(run_id, status="FINISHED")
            self._current_child = None
            return run_id
        except KeyboardInterrupt:
            with shielded():
                if ready:
                    try:
                        saved = store.save(algo, history)
                        self._say(f"[{spec.name}] checkpoint set saved: {saved.path}")
                    except Exception as error:
                        self._say(f"[{spec.name}] could not save a checkpoint at the stop ({error}); "
                                  f"the newest intact set is kept")
                algo.stop()
            raise
        finally:
            algo.stop()

    @staticmethod
    def pipeline_curves(stage: str, metrics: dict) -> dict[str, float]:
        """The `PIPELINE_CURVES` of one iteration's metrics, named `<stage>/<metric>` for the pipeline's run."""
        return {f"{stage}/{k}": float(metrics[k]) for k in PIPELINE_CURVES if k in metrics}

    def _relog_missing(self, spec, run_id: str, history: list[dict], logger: MetricLogger) -> None:
        """Sends the restored iterations that never reached MLflow (e.g. logged while the
        tracking server was down, when the run then ended)."""
        logged = self.client.get_metric_history(run_id, "iteration")
        last = max((m.step for m in logged), default=-1)
        for entry in history:
            if int(entry.get("agent_steps", -1)) > last:
                logger.log(run_id, int(entry["agent_steps"]), entry)
                if not self.single_run:
                    logger.log(self.parent_id, int(entry["agent_steps"]), self.pipeline_curves(spec.name, entry))

    def _restore(self, spec, algo, store: CheckpointStore) -> tuple[bool, list[dict]]:
        """Continues an interrupted stage from its newest intact checkpoint set, if any."""
        found = store.latest_intact(lambda text: self._say(f"[{spec.name}] {text}"))
        if found is not None:
            algo.restore(str(found.checkpoint))
            self._say(f"[{spec.name}] resuming from {found.path} (iteration {found.iteration}, "
                      f"{int(algo.agent_steps):,} agent-steps)")
            return True, found.load_history()
        if store.sets():
            self._say(f"warning: [{spec.name}] no intact checkpoint set in {store.directory}: "
                      f"the stage starts again from its beginning")
        return False, []

    def _train(self, algo, spec, run_id, logger, store: CheckpointStore, history: list[dict]) -> None:
        """Trains until the stage's budget; `history` (the per-iteration metrics) grows in place."""
        from tqdm import tqdm

        done = int(getattr(algo, "agent_steps", 0))
        bar = tqdm(total=spec.steps, initial=min(done, spec.steps), desc=f"{spec.name}", unit="step", unit_scale=True,
                   disable=not self.progress, dynamic_ncols=True, file=sys.stderr)
        last_save = time.monotonic()
        restarts_seen = len(algo.runners.restart_log)
        try:
            while done < spec.steps:
                metrics = algo.train()
                bar.update(min(metrics["agent_steps"], spec.steps) - min(done, spec.steps))
                done = int(metrics["agent_steps"])
                for event in algo.runners.restart_log[restarts_seen:]:
                    bar.clear()
                    self._say(f"[{spec.name}] env runner {event['runner']} restarted ({event['restart']} of "
                              f"{event['max_restarts']} allowed): {event['cause']}")
                restarts_seen = len(algo.runners.restart_log)
                bar.set_postfix({"sps": f"{metrics.get('agent_steps_per_s', 0):,.0f}",
                                 "reward": f"{metrics.get('cum_reward_per_1000', float('nan')):.1f}",
                                 "compl": f"{metrics.get('task_completion_per_1000', float('nan')):.1f}"}, refresh=False)
                scalar = {k: float(v) for k, v in metrics.items() if isinstance(v, (int, float, np.floating, np.integer))}
                history.append({**scalar, "wall_time": time.time()})  # wall_time: for bench_concurrent
                logger.log(run_id, done, scalar)
                if not self.single_run:
                    logger.log(self.parent_id, done, self.pipeline_curves(spec.name, scalar))
                held = faults.hold_requested(spec.name, algo.iteration)
                if held or time.monotonic() - last_save >= self.settings.checkpoint_every_s:
                    store.save(algo, history)
                    last_save = time.monotonic()
                if held:
                    faults.hold(spec.name, algo.iteration, {"runner_pids": list(getattr(algo.runners, "pids", [])),
                                                            "run_id": run_id, "parent_run_id": self.parent_id})
        finally:
            bar.close()
