"""`python -m pipelines.evaluate`: the paper's per-1000-step metrics (Tables V-VI) of a trained policy.

SOURCE is a checkpoint written by `Algorithm.save` (e.g. mlruns/checkpoints/<run>/het/set-<iteration>/checkpoint.pt)
or an MLflow run id: a stage run, or a pipeline run (then --stage picks the stage, default its
last). The arena is the one the policy was trained in (from the checkpoint's config), in the
task mode of --mode if given. Prints the table as markdown; --json also writes it as JSON.
"""

from __future__ import annotations

import json
import os
import re
import sys
from pathlib import Path

from warp_het import options
from warp_het.cli import run_main
from warp_het.options import MODES


def build_parser():
    p = options.new_parser(
        "pipelines.evaluate",
        "Evaluate a trained shared policy for --steps steps on --arenas fresh arenas and print the paper's metrics "
        "per arena per 1000 steps: right and wrong interactions per task type, interaction delay, waiting per robot "
        "type (col), task completion, full completions, cumulative reward (mean and std over arenas).")
    p.add_argument("source", help="checkpoint file (Algorithm.save) or MLflow run id (stage or pipeline run)")
    p.add_argument("--stage", default=None, choices=MODES, help="stage of a pipeline run id (default: its last stage)")
    p.add_argument("--mode", default=None, choices=MODES,
                   help="task mode of the evaluation arenas (default: the mode the policy was trained in)")
    p.add_argument("--arenas", type=int, default=64, help="fresh evaluation arenas")
    p.add_argument("--steps", type=int, default=1000, help="steps per arena (the paper: 1000)")
    p.add_argument("--seed", type=int, default=0, help="seed of the evaluation arenas and of action sampling")
    p.add_argument("--greedy", action="store_true", help="most likely action instead of sampling (ML-Agents samples)")
    p.add_argument("--json", default=None, metavar="PATH", help="also write the table as JSON here")
    options.add_tracking_uri(p, "MLflow tracking URI for a run id")
    return p


def checkpoint_of_run(run_id: str, stage: str | None, tracking_uri: str | None) -> tuple[str, str]:
    """(checkpoint path, description) of an MLflow stage or pipeline run; ValueError if none."""
    from warp_het.curriculum import tracking

    client = tracking.client_for(tracking.resolve_tracking_uri(tracking_uri))
    try:
        run = client.get_run(run_id)
    except Exception as error:  # MlflowException: unknown id
        raise ValueError(f"source: {run_id!r} is neither a checkpoint file nor a run in the MLflow store "
                         f"({type(error).__name__})") from None
    if "stage" not in run.data.tags:
        children = client.search_runs([run.info.experiment_id],
                                      filter_string=f"tags.`mlflow.parentRunId` = '{run_id}'", max_results=100)
        by_stage = {c.data.tags.get("stage"): c for c in children if c.data.tags.get("stage")}
        if not by_stage:
            raise ValueError(f"source: run {run_id} is not a stage run and has no stage runs under it")
        if stage is None:
            stage = max(by_stage, key=MODES.index)
        if stage not in by_stage:
            raise ValueError(f"--stage: run {run_id} has stages {sorted(by_stage, key=MODES.index)}, not {stage!r}")
        run = by_stage[stage]
    elif stage is not None and run.data.tags["stage"] != stage:
        raise ValueError(f"--stage: run {run_id} is the {run.data.tags['stage']} stage, not {stage!r}")
    result = json.loads(run.data.tags.get("warp_het.result", "{}"))
    path = result.get("checkpoint")
    if path and os.path.isfile(path):
        return path, f"run {result.get('run_id', run.info.run_id)} ({run.data.tags['stage']})"
    try:
        local = client.download_artifacts(result.get("run_id", run.info.run_id), "checkpoint/checkpoint.pt")
    except Exception:
        raise ValueError(f"source: run {run.info.run_id} has no checkpoint (not finished?)") from None
    return local, f"run {run.info.run_id} ({run.data.tags['stage']})"


def load_checkpoint(path: str, mode: str | None):
    """(ArenaConfig, SharedPolicy) of an Algorithm.save checkpoint."""
    import torch

    from warp_het.sim.config import ArenaConfig
    from warp_het.rl.policy import PolicyConfig, SharedPolicy

    state = torch.load(path, map_location="cpu", weights_only=True)
    if not isinstance(state, dict) or "config" not in state or "learner" not in state:
        raise ValueError(f"source: {path} is not a warp-het checkpoint")
    config = state["config"]
    skip = {"arena_count", "seed", "obs_dim"}
    arena = ArenaConfig(**{k.split(".", 1)[1]: v for k, v in config.items()
                           if k.startswith("environment.") and k.split(".", 1)[1] not in skip})
    if mode is not None:
        arena = arena.replace(mode=mode)
    policy = SharedPolicy(arena.obs_dim, PolicyConfig(hidden_sizes=tuple(config["training.hidden_sizes"]),
                                                      activation=config["training.activation"],
                                                      action_count=int(config["training.action_count"])))
    policy.load_state_dict(state["learner"]["policy"])
    return arena, policy


def main(argv: list[str] | None = None, out=sys.stdout) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    options.require_minimum(parser, args, arenas=1, steps=1, seed=0)
    try:
        if os.path.isfile(args.source):
            path, what = args.source, args.source
        elif re.fullmatch(r"[0-9a-f]{32}", args.source):
            path, what = checkpoint_of_run(args.source, args.stage, args.tracking_uri)
        else:
            raise ValueError(f"source: {args.source!r} is neither a checkpoint file nor an MLflow run id (32 hex digits)")
        arena, policy = load_checkpoint(path, args.mode)
    except ValueError as error:
        parser.error(str(error))  # exit code 2

    from warp_het.curriculum import stages as stage_lib

    metrics, _ = stage_lib.evaluate_policy(policy, arena, arena_count=args.arenas, steps=args.steps, seed=args.seed,
                                           greedy=args.greedy)
    table = stage_lib.evaluation_table(metrics, arena)
    title = f"{arena.type_count}-type {arena.mode} ({arena.encoding}), {what}"
    print(stage_lib.table_markdown(table, title), file=out)
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(stage_lib.table_json(table))
    return 0


if __name__ == "__main__":
    run_main(main)
