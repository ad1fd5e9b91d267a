"""`python -m pipelines.curriculum`: the paper's curriculum (het -> seq / col), tracked in MLflow.

Thin command line over `warp_het.curriculum.pipeline`; run with --help for every option and its default.
"""

from __future__ import annotations

import argparse
import re
import sys

from typing import TYPE_CHECKING

from warp_het import options
from warp_het.cli import StopSignals, exit_code, is_operator_fault, report_fault, run_main
from warp_het.curriculum.tracking import DEFAULT_TRACKING_URI, TrackingUnreachable

if TYPE_CHECKING:
    from warp_het.curriculum.settings import PipelineSettings

# torch, Warp and MLflow load inside the functions, after `run_main` has set the process up (warp_het.cli).

_SUFFIX = {"": 1, "k": 1_000, "K": 1_000, "m": 1_000_000, "M": 1_000_000}


def parse_count(text: str) -> int:
    """'20M' -> 20_000_000, '300k' -> 300_000, '1500' -> 1500."""
    match = re.fullmatch(r"\s*(\d+(?:\.\d+)?)\s*([kKmM]?)\s*", text)
    if not match:
        raise ValueError(f"expected a step count like 20M, 300k or 150000, got {text!r}")
    return int(round(float(match.group(1)) * _SUFFIX[match.group(2)]))


def parse_steps(items: list[str]) -> tuple[tuple[str, int], ...]:
    from warp_het.curriculum import stages as stage_lib

    out = {}
    for item in items:
        if "=" not in item:
            raise ValueError(f"--steps expects STAGE=N (STAGE in {','.join(stage_lib.STAGES)}), got {item!r}")
        stage, count = item.split("=", 1)
        if stage not in stage_lib.STAGES:
            raise ValueError(f"--steps: unknown stage {stage!r}; allowed: {', '.join(stage_lib.STAGES)}")
        try:
            out[stage] = parse_count(count)
        except ValueError as error:
            raise ValueError(f"--steps {item!r}: {error}") from None
    return tuple(out.items())


def build_parser() -> argparse.ArgumentParser:
    from warp_het.curriculum import stages as stage_lib
    from warp_het.curriculum.settings import PRESETS, PipelineSettings
    from warp_het.rl.policy import COMPUTE_DTYPES

    p = options.new_parser(
        "pipelines.curriculum",
        "Train one shared policy through the paper's curriculum: het from scratch, then seq and col fine-tuned from "
        "it (Algorithm 2). Each stage ends with a 1000-step evaluation on fresh arenas (Table VI rows). Everything "
        f"is tracked in MLflow: view it with `mlflow ui --backend-store-uri {DEFAULT_TRACKING_URI}`.")
    p.add_argument("--stages", default=",".join(stage_lib.STAGES),
                   help="comma-separated stages, any of het,seq,col in that order")
    p.add_argument("--types", type=int, default=PipelineSettings.types,
                   help="robot types N (Table I presets for 1-3; 4 robots and 20 tasks per type beyond)")
    p.add_argument("--encoding", default=PipelineSettings.encoding, choices=options.ENCODINGS,
                   help="type encoding in the observation (Eq. 2-4)")
    options.add_world(p)
    p.add_argument("--compute-dtype", default=None, choices=tuple(COMPUTE_DTYPES),
                   help="the policy's matmul dtype; auto: bfloat16 on a CPU with AMX or AVX512-BF16, float32 elsewhere "
                        "(default: the world's, float32 in paper_scale like its study grid, auto elsewhere)")
    p.add_argument("--seed", type=int, default=PipelineSettings.seed, help="random seed (arena streams, policy init, sampling)")
    p.add_argument("--steps", action="append", default=[], metavar="STAGE=N",
                   help="agent-step budget of a stage, e.g. --steps het=20M --steps col=5M (repeatable); "
                        "default: the paper's, 2-type het 10M, 3-type het 20M, then 10M each for seq and col")
    p.add_argument("--init-from", default=PipelineSettings.init_from, choices=stage_lib.INIT_MODES,
                   help="het: seq and col both start from the trained het policy (the paper); chain: het->seq->col; "
                        "scratch: every stage from scratch")
    options.add_runner_args(p, "EnvRunners sampling in parallel")
    p.add_argument("--arenas", type=int, default=None, help="training arenas over all runners (default: the algorithm's)")
    p.add_argument("--eval-arenas", type=int, default=PipelineSettings.eval_arenas,
                   help="fresh arenas for each stage's 1000-step evaluation")
    p.add_argument("--preset", default=PipelineSettings.preset, choices=PRESETS,
                   help="smoke: a run of a minute or two (small budgets and arenas) to check the set-up")
    p.add_argument("--resume", action="store_true",
                   help="continue the latest unfinished pipeline with the same settings: finished stages are reused, "
                        "an interrupted stage continues from its last checkpoint")
    options.add_tracking_uri(p)
    options.add_experiment(p)
    options.add_run_tail(p)
    return p


def settings_from_args(args: argparse.Namespace) -> PipelineSettings:
    from warp_het.curriculum import stages as stage_lib
    from warp_het.curriculum.settings import PipelineSettings, dtype_training, world_compute_dtype

    stages = stage_lib.parse_stages(args.stages)
    kwargs = dict(stages=stages, types=args.types, encoding=args.encoding, world=args.world, seed=args.seed,
                  init_from=args.init_from,
                  runners=args.runners, backend=args.backend, eval_arenas=args.eval_arenas,
                  experiment=args.experiment, checkpoint_dir=args.checkpoint_dir,
                  checkpoint_every_s=args.checkpoint_every, max_runner_restarts=args.max_runner_restarts)
    kwargs["training"] = dtype_training(args.compute_dtype or world_compute_dtype(args.world))
    steps = parse_steps(args.steps)
    if args.preset == "smoke":
        settings = PipelineSettings.smoke(**kwargs)
        if steps:
            settings = PipelineSettings(**{**settings.__dict__, "steps": tuple({**dict(settings.steps), **dict(steps)}.items())})
        if args.arenas is not None:
            settings = PipelineSettings(**{**settings.__dict__, "arenas": args.arenas})
        return settings
    return PipelineSettings(steps=steps, arenas=args.arenas, **kwargs)


def main(argv: list[str] | None = None) -> int:
    from warp_het.curriculum.pipeline import CurriculumPipeline
    from warp_het.curriculum.settings import NothingToResume

    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    args = parser.parse_args(argv)
    settings = options.parse_or_exit(parser, lambda: settings_from_args(args))
    pipeline = None
    with StopSignals() as stops:
        try:
            pipeline = CurriculumPipeline(settings, tracking_uri=args.tracking_uri, resume=args.resume,
                                          progress=not args.no_progress, argv=argv)
            pipeline.run()
        except KeyboardInterrupt as error:  # SIGINT, SIGTERM, SIGHUP: the pipeline saved and said so
            return exit_code(error)
        except (NothingToResume, TrackingUnreachable) as error:
            parser.error(options.flag_message(parser, str(error)))  # exit code 2
        except Exception as error:
            if is_operator_fault(error):  # a dead runner, a damaged checkpoint, a full disk, MLflow gone
                report_fault(error, pipeline.resume_command() if pipeline and pipeline.parent_id else None)
                return 1
            raise
        stops.finished()
    page = f"#/experiments/{pipeline.exp_id}/runs/{pipeline.parent_id}"
    if pipeline.uri.startswith(("http://", "https://")):
        print(f"\ndone. The pipeline's run in MLflow (experiment {settings.experiment!r}): {pipeline.uri.rstrip('/')}/{page}")
    else:
        print(f"\ndone. See it in MLflow (experiment {settings.experiment!r}): run\n  mlflow ui --backend-store-uri "
              f"{pipeline.uri} --port 5000\nthen open http://127.0.0.1:5000/{page}")
    return 0


if __name__ == "__main__":
    run_main(main)
