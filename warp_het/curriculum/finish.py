"""The end of a trained stage: its evaluations, checkpoint set, MLflow artifacts and metrics, result.

`finish_stage(settings, runs, ...)` is `CurriculumPipeline`'s last step of a stage (`StageRuns`: where
it is recorded): the one evaluation
(`warp_het.training.evaluation.evaluate_policy`) in the stage's mode on `eval_arenas` fresh arenas,
`evaluate_also` (the policy in `settings.also_evaluate_in`'s other modes and a uniform-random
policy, on the same arenas), the final checkpoint set with the evaluation table, the artifacts
(evaluation.json/.md, training curves, GIF, checkpoint; under `<stage>/` in a single-run
pipeline), the `eval_*` metrics, and `final_train` over `final_train_window` iterations.
"""

from __future__ import annotations

import math
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from warp_het.curriculum import stages as stage_lib
from warp_het.curriculum.artifacts import make_gif, plot_curves
from warp_het.curriculum.checkpoints import CheckpointStore
from warp_het.curriculum.settings import PipelineSettings
from warp_het.training.evaluation import UniformPolicy, evaluate_policy

FINAL_TRAIN_MIN_ITERATIONS = 5


@dataclass(frozen=True)
class StageRuns:
    """Where a finishing stage is recorded: the MLflow client, the stage's run, the pipeline's run
    (the same run in a single-run pipeline, whose stages log under `<stage>/`), and where to say things."""

    client: object
    run_id: str
    pipeline_run_id: str
    say: Callable[[str], None]

    @property
    def single_run(self) -> bool:
        return self.run_id == self.pipeline_run_id


def final_train_window(episode_length: int, rollout_length: int) -> int:
    """Training iterations averaged into a stage's `final_train`: enough for every arena to run
    at least one whole episode (ceil(episode_length / rollout_length) iterations of
    rollout_length steps), and at least FINAL_TRAIN_MIN_ITERATIONS. Both lengths count
    decisions (with decision_period k, an episode of L physics steps is L / k decisions)."""
    return max(FINAL_TRAIN_MIN_ITERATIONS, math.ceil(episode_length / rollout_length))


def evaluate_also(s: PipelineSettings, policy, stage: str, say: Callable[[str], None]) -> dict:
    """`settings.also_evaluate_in`: {"policy": {mode: table}} of the stage's policy in the
    other modes and {"random": {mode: table}} of a uniform-random policy in those and its
    own, all on the evaluation arenas of the stage's own evaluation (seed, count, steps)."""
    if not s.also_evaluate_in:
        return {}
    out: dict[str, dict] = {"policy": {}, "random": {}}
    random = UniformPolicy(policy.config.action_count)
    for mode in (stage, *[m for m in s.also_evaluate_in if m != stage]):
        config = s.arena_config(mode)
        for who, actor in (("policy", policy), ("random", random)):
            if who == "policy" and mode == stage:
                continue  # the stage's own evaluation
            metrics, _ = evaluate_policy(actor, config, arena_count=s.eval_arenas, steps=s.eval_steps, seed=s.seed)
            out[who][mode] = stage_lib.evaluation_table(metrics, config)
            say(f"[{stage}] {'policy' if who == 'policy' else 'random policy'} in {mode}: task completion "
                f"{out[who][mode]['summary']['task_completion']:.1f}, cumulative reward "
                f"{out[who][mode]['summary']['cum_reward']:.1f} per 1000 steps")
    return out


def finish_stage(s: PipelineSettings, runs: StageRuns, algo, spec, arena, store: CheckpointStore,
                 history: list[dict]) -> dict:
    """A trained stage's end: its evaluation (and `evaluate_also`'s), the final checkpoint set, the
    MLflow artifacts and metrics, and its result {run_id, artifacts, checkpoint, summary,
    final_train, history, table} (the `warp_het.result` tag)."""
    run_id = runs.run_id
    metrics, frames = evaluate_policy(algo.policy, arena, arena_count=s.eval_arenas, steps=s.eval_steps,
                                      seed=s.seed, record_frames=s.gif_frames)
    table = stage_lib.evaluation_table(metrics, arena)
    also = evaluate_also(s, algo.policy, spec.name, runs.say)
    if also:
        table["also"] = also
    title = f"{s.types}-type {spec.name} ({s.encoding}, seed {s.seed})"
    final = store.save(algo, history, evaluation_json=stage_lib.table_json(table))
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        (tmp / "evaluation.json").write_text(stage_lib.table_json(table))
        (tmp / "evaluation.md").write_text(stage_lib.table_markdown(table, f"Evaluation: {title}") + "\n")
        if history:
            plot_curves(history, tmp / "training_curves.png", title)
        if frames:
            make_gif(frames, arena, tmp / f"{spec.name}_policy.gif", title)
        runs.client.log_artifacts(run_id, str(tmp), artifact_path=spec.name if runs.single_run else None)
    prefix = f"{spec.name}/" if runs.single_run else ""
    runs.client.log_artifact(run_id, str(final.checkpoint), artifact_path=f"{prefix}checkpoint")
    summary = {f"eval_{k}": v for k, v in table["summary"].items() if isinstance(v, (int, float)) and np.isfinite(v)}
    for who, tables in also.items():  # eval_in_seq_task_completion, random_in_het_cum_reward, ...
        for mode, other in tables.items():
            summary.update({f"{'eval' if who == 'policy' else who}_in_{mode}_{k}": v
                            for k, v in other["summary"].items() if isinstance(v, (int, float)) and np.isfinite(v)})
    for row in table["rows"]:
        if np.isfinite(row["mean"]):
            summary["eval." + row["metric"].replace(" ", "_").replace("(", "").replace(")", "")] = row["mean"]
    from mlflow.entities import Metric

    stamp = int(time.time() * 1000)
    runs.client.log_batch(run_id, metrics=[Metric(k, float(v), stamp, 0) for k, v in summary.items()], synchronous=True)
    if not runs.single_run:  # the pipeline's own run shows every stage's results (`PIPELINE_CURVES`)
        runs.client.log_batch(runs.pipeline_run_id, metrics=[Metric(f"{spec.name}/{k}", float(v), stamp, 0)
                                                             for k, v in summary.items() if k.startswith("eval_")],
                              synchronous=True)
    runs.say(stage_lib.table_markdown(table, f"Evaluation: {title} (MLflow run {run_id})"))
    decisions = arena.episode_length // arena.decision_period  # rollouts count decisions
    tail = history[-final_train_window(decisions, algo.config.env_runners.rollout_length):]
    final_train = {key: float(np.nanmean([h.get(key, np.nan) for h in tail])) if tail else float("nan")
                   for key in ("cum_reward_per_1000", "task_completion_per_1000")}
    return {"run_id": run_id, "artifacts": prefix, "checkpoint": str(final.checkpoint.resolve()), "summary": table["summary"],
            "final_train": final_train, "history": str(final.history.resolve()),
            "table": str(final.evaluation.resolve())}


