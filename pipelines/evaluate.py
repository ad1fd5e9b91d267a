"""`python -m pipelines.evaluate`: the paper's per-1000-step metrics (Tables V-VI) of a trained policy.

SOURCE is a checkpoint written by `Algorithm.save` (e.g. mlruns/checkpoints/<run>/het/set-<iteration>/checkpoint.pt)
or an MLflow run id: a stage run, or a pipeline run (then --stage picks the stage, default its
last). The arena is the one the policy was trained in (from the checkpoint's config), in the
task mode of --mode if given. Prints the table as markdown; --json also writes it as JSON.
"""

from __future__ import annotations

import os
import re
import sys

from warp_het import options
from warp_het.cli import run_main
from warp_het.curriculum import tracking
from warp_het.files import atomic_write_text
from warp_het.options import MODES

# torch, Warp and MLflow load inside the functions, after `run_main` has set the process up (warp_het.cli).


def build_parser():
    from warp_het.curriculum.settings import PipelineSettings
    from warp_het.training.evaluation import EVAL_STEPS

    p = options.new_parser(
        "pipelines.evaluate",
        "Evaluate a trained shared policy for --steps steps on --arenas fresh arenas and print the paper's metrics "
        "per arena per 1000 steps: right and wrong interactions per task type, interaction delay, waiting per robot "
        "type (col), task completion, full completions, cumulative reward (mean and std over arenas).")
    p.add_argument("source", help="checkpoint file (Algorithm.save) or MLflow run id (stage or pipeline run)")
    p.add_argument("--stage", default=None, choices=MODES, help="stage of a pipeline run id (default: its last stage)")
    p.add_argument("--mode", default=None, choices=MODES,
                   help="task mode of the evaluation arenas (default: the mode the policy was trained in)")
    p.add_argument("--arenas", type=int, default=PipelineSettings.eval_arenas, help="fresh evaluation arenas")
    p.add_argument("--steps", type=int, default=EVAL_STEPS, help="steps per arena (the paper: 1000)")
    p.add_argument("--seed", type=int, default=0, help="seed of the evaluation arenas and of action sampling")
    p.add_argument("--greedy", action="store_true", help="most likely action instead of sampling (ML-Agents samples)")
    p.add_argument("--json", default=None, metavar="PATH", help="also write the table as JSON here")
    options.add_tracking_uri(p, "MLflow tracking URI for a run id")
    return p


def main(argv: list[str] | None = None, out=sys.stdout) -> int:
    from warp_het.curriculum import stages as stage_lib
    from warp_het.curriculum.checkpoints import load_policy
    from warp_het.training.evaluation import evaluate_policy

    parser = build_parser()
    args = parser.parse_args(argv)
    options.require_minimum(parser, args, arenas=1, steps=1, seed=0)
    try:
        if os.path.isfile(args.source):
            path, what = args.source, args.source
        elif re.fullmatch(r"[0-9a-f]{32}", args.source):
            path, what = tracking.stage_checkpoint(args.source, args.stage, args.tracking_uri)
        else:
            raise ValueError(f"source: {args.source!r} is neither a checkpoint file nor an MLflow run id (32 hex digits)")
        arena, policy = load_policy(path, args.mode)
    except ValueError as error:
        parser.error(options.flag_message(parser, str(error)))  # exit code 2

    metrics, _ = evaluate_policy(policy, arena, arena_count=args.arenas, steps=args.steps, seed=args.seed,
                                 greedy=args.greedy)
    table = stage_lib.evaluation_table(metrics, arena)
    title = f"{arena.type_count}-type {arena.mode} ({arena.encoding}), {what}"
    print(stage_lib.table_markdown(table, title), file=out)
    if args.json:
        atomic_write_text(args.json, stage_lib.table_json(table))
    return 0


if __name__ == "__main__":
    run_main(main)
