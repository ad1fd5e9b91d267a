"""Study options: `StudyOptions` and the command-line flags every study CLI shares.

`add_study_args` adds the flags, `options_from_args` validates them into `StudyOptions` (a
ValueError names the field, the parser's dest; the study CLI, `warp_het.options.parse_or_exit`,
names its flag); `grid_dict()` is the part that changes what a cell trains, hashed
into the study key.
"""

from __future__ import annotations

import argparse
import math
import os
from dataclasses import dataclass
from pathlib import Path

from warp_het import options
from warp_het.curriculum.settings import PRESETS, PROTOCOLS, PipelineSettings, world_compute_dtype
from warp_het.curriculum.tracking import DEFAULT_TRACKING_URI
from warp_het.sim import presets
from warp_het.sim.config import ENCODINGS
from warp_het.studies.summaries import RESULTS_DIR

SMOKE_SCALE = 0.03
"""--steps-scale of `--preset smoke` when none is given."""


@dataclass(frozen=True)
class StudyOptions:
    """What every study takes from its command line."""

    seeds: tuple[int, ...] = tuple(range(7))
    types: tuple[int, ...] = (2, 3)
    steps_scale: float = 1.0
    """Multiplies the paper's budgets (0.1: a 10x shorter study)."""
    runners: int = PipelineSettings.runners
    backend: str = PipelineSettings.backend
    arenas: int | None = None
    eval_arenas: int | None = None
    preset: str = PipelineSettings.preset
    gif_frames: int | None = None
    experiment: str | None = None
    """The MLflow experiment of the study's runs; None: one per study and world (`experiment_for`)."""
    checkpoint_dir: str = PipelineSettings.checkpoint_dir
    checkpoint_every_s: float = PipelineSettings.checkpoint_every_s
    reuse: bool = True
    results_dir: str = RESULTS_DIR
    tracking_uri: str | None = None
    progress: bool = True
    max_runner_restarts: int = PipelineSettings.max_runner_restarts
    """Restarts allowed per env runner that dies or hangs (0: a runner failure fails the cell)."""
    world: str = presets.DEFAULT_WORLD
    """The world of every cell's arenas (`presets.WORLDS`); part of each cell's pipeline key."""
    seeds_for: tuple[tuple[int, int], ...] = ()
    """(types, n): only the first n of `seeds` for that type setup (`--seeds-for 3:3`), e.g. where a
    world's 3-type runs cost too much for every seed."""
    compute_dtype: str = "auto"
    """`PolicyConfig.compute_dtype` of every cell ("auto" leaves it out of the cells' settings and
    keys); the study commands take their world's (`curriculum.settings.WORLD_COMPUTE_DTYPES`)."""
    ray_address: str | None = None
    """Run the cells as Ray tasks on the cluster at this address ("host:port" or "auto";
    `warp_het.studies.ray_cells`); None: one after another in this process."""

    def __post_init__(self) -> None:
        presets.check_world(self.world)

    @property
    def study_root(self) -> Path:
        """Where <study>/ of this world goes: `results_dir/<world>` (results/default/,
        results/paper_scale/), so no world reads or overwrites another's reports and summaries."""
        return Path(self.results_dir) / self.world

    def seeds_of(self, types: int) -> tuple[int, ...]:
        """The seeds of type setup `types` (`seeds`, cut by `seeds_for`)."""
        limit = dict(self.seeds_for).get(types)
        return self.seeds if limit is None else self.seeds[:limit]

    def experiment_for(self, study: str) -> str:
        """The MLflow experiment of `study`'s runs: `experiment` if given, else one per study and
        world, so the UI's runs table and chart view show that study's cells and nothing else."""
        return self.experiment or f"{study} ({self.world} world)"

    def grid_dict(self) -> dict:
        """The options that change what a cell trains (not seeds, reuse, paths or output), and
        the world's protocol (`PROTOCOLS`), as in every cell's pipeline key."""
        return {"types": list(self.types), "steps_scale": self.steps_scale, "runners": self.runners,
                "backend": self.backend, "arenas": self.arenas, "eval_arenas": self.eval_arenas,
                "preset": self.preset, "gif_frames": self.gif_frames, "experiment": self.experiment,
                "world": self.world, "protocol": PROTOCOLS[self.world],
                **({"seeds_for": dict(self.seeds_for)} if self.seeds_for else {}),
                **({"compute_dtype": self.compute_dtype} if self.compute_dtype != "auto" else {})}


def _int_list(text: str, field: str, minimum: int) -> tuple[int, ...]:
    try:
        values = tuple(int(v) for v in text.split(",") if v.strip())
    except ValueError:
        raise ValueError(f"{field}: expected comma-separated integers, got {text!r}") from None
    if not values or any(v < minimum for v in values):
        raise ValueError(f"{field}: expected integers >= {minimum}, got {text!r}")
    if len(set(values)) != len(values):
        raise ValueError(f"{field}: repeats a value in {text!r}")
    return values


FINE_TUNE = ("seq", "col")
"""Stages the curriculum study fine-tunes from het."""


def _names(text: str) -> tuple[str, ...]:
    return tuple(v.strip() for v in text.split(",") if v.strip())


def parse_encodings(text: str) -> tuple[str, ...]:
    """`encodings` (--encodings): any of `ENCODINGS`, returned in that order."""
    names = _names(text)
    unknown = [n for n in names if n not in ENCODINGS]
    if not names or unknown:
        raise ValueError(f"encodings: unknown encoding(s) {unknown or [text]}; allowed: {','.join(ENCODINGS)}")
    if len(set(names)) != len(names):
        raise ValueError(f"encodings: repeats an encoding in {text!r}")
    return tuple(n for n in ENCODINGS if n in names)


def parse_fine_tune(text: str) -> tuple[str, ...]:
    """`fine_tune` (--fine-tune): any of `FINE_TUNE`, returned in that order."""
    names = _names(text)
    if not names or any(n not in FINE_TUNE for n in names) or len(set(names)) != len(names):
        raise ValueError(f"fine_tune: expected any of {','.join(FINE_TUNE)} without repeats, got {text!r}")
    return tuple(n for n in FINE_TUNE if n in names)


def add_study_args(p: argparse.ArgumentParser, default_types: str = "2,3") -> None:
    """The options every study shares (passed through to each cell's PipelineSettings)."""
    p.add_argument("--seeds", type=int, default=7, help="seeds 0..N-1 per configuration (the paper: 7); at least 2")
    p.add_argument("--seed-list", default=None, metavar="S,S,...",
                   help="explicit seeds instead of --seeds (default: 0..N-1), e.g. 7,8 to extend a study seed by seed")
    p.add_argument("--types", default=default_types, help="robot-type setups, comma-separated (>= 2)")
    p.add_argument("--seeds-for", default=None, metavar="TYPES:N,...",
                   help="fewer seeds for some type setups: the first N of the seeds, e.g. 3:3 (the paper_scale grid's "
                        "3-type runs at 3 seeds, 2-type at all)")
    p.add_argument("--steps-scale", type=float, default=None,
                   help=f"multiplies the paper's budgets (0.1: 10x shorter); default 1 with --preset paper, "
                        f"{SMOKE_SCALE} with --preset smoke")
    p.add_argument("--reuse", action=argparse.BooleanOptionalAction, default=True,
                   help="reuse finished runs (results/*/runs/ summaries, then the MLflow store) and resume "
                        "interrupted ones; --no-reuse trains every cell anew")
    p.add_argument("--report-only", action="store_true",
                   help="train nothing and open no MLflow store: rebuild report.md from results/*/runs/*.json")
    p.add_argument("--results-dir", default=StudyOptions.results_dir,
                   help="where <world>/<study>/ (report, plots, runs/) is written: results/default/compare_encodings/, "
                        "results/paper_scale/compare_encodings/, ...")
    options.add_world(p)
    p.add_argument("--ray-address", default=None, metavar="HOST:PORT|auto",
                   help="run the cells as Ray tasks on the Ray cluster whose head is at HOST:PORT (or auto: the "
                        "one `ray start` left on this machine), as many at once as its CPUs allow (a cell asks for "
                        "one CPU per env runner); needs --tracking-uri http://... of an MLflow server every node "
                        "reaches. Default: the cells one after another here")
    options.add_tracking_uri(p)
    options.add_experiment(p, "MLflow experiment of the study's runs (default: one per study and world, e.g. "
                              "'compare_encodings (default world)')", default=None)
    options.add_runner_args(p, "EnvRunners per run (runs are sequential)")
    p.add_argument("--arenas", type=int, default=None,
                   help="training arenas per run (default: the algorithm's; 32 with --preset smoke)")
    p.add_argument("--eval-arenas", type=int, default=None,
                   help="fresh arenas of each stage's 1000-step evaluation (default 64; 8 with --preset smoke)")
    p.add_argument("--gif-frames", type=int, default=None, help="frames of each stage's GIF (default 150; 60 smoke; 0: none)")
    p.add_argument("--preset", default=PipelineSettings.preset, choices=PRESETS,
                   help="smoke: small arenas and budgets, same code path, to check the set-up")
    options.add_run_tail(p)


def options_from_args(args: argparse.Namespace) -> StudyOptions:
    """Validated StudyOptions; ValueError naming the field (the parser's dest) on bad input."""
    if args.seed_list is not None:
        seeds = _int_list(args.seed_list, "seed_list", 0)
        if len(seeds) < 2:
            raise ValueError(f"seed_list: the t-tests need at least 2 seeds per configuration, got {args.seed_list!r}")
    else:
        if args.seeds < 2:
            raise ValueError(f"seeds: the t-tests need at least 2 seeds per configuration, got {args.seeds}")
        seeds = tuple(range(args.seeds))
    types = _int_list(args.types, "types", 2)
    seeds_for = ()
    if args.seeds_for:
        try:
            seeds_for = tuple((int(t), int(n)) for t, n in (item.split(":") for item in args.seeds_for.split(",")))
        except ValueError:
            raise ValueError(f"seeds_for: expected TYPES:N pairs such as 3:3, got {args.seeds_for!r}") from None
        bad = [(t, n) for t, n in seeds_for if t not in types or n < 2]
        if bad:
            raise ValueError(f"seeds_for: each TYPES must be one of the types {args.types} and N >= 2 (the t-tests), "
                             f"got {args.seeds_for!r}")
    scale = args.steps_scale if args.steps_scale is not None else (SMOKE_SCALE if args.preset == "smoke" else 1.0)
    if not (math.isfinite(scale) and scale > 0):
        raise ValueError(f"steps_scale must be a positive number, got {args.steps_scale}")
    if args.runners < 1:
        raise ValueError(f"runners must be >= 1, got {args.runners}")
    if args.arenas is not None and args.arenas < args.runners:
        raise ValueError(f"arenas must be >= runners ({args.runners}), got {args.arenas}")
    if args.eval_arenas is not None and args.eval_arenas < 1:
        raise ValueError(f"eval_arenas must be >= 1, got {args.eval_arenas}")
    if args.ray_address is not None:
        uri = args.tracking_uri or os.environ.get("MLFLOW_TRACKING_URI") or DEFAULT_TRACKING_URI
        if not uri.startswith(("http://", "https://")):
            raise ValueError(f"ray_address: Ray workers log to MLflow, so give tracking_uri http://host:port of a "
                             f"tracking server every node reaches (`mlflow server --host 0.0.0.0`), got {uri!r}")
        if not args.ray_address.strip():
            raise ValueError("ray_address must be host:port of a Ray head or auto, got ''")
    if args.tracking_uri is not None and "://" not in args.tracking_uri:
        raise ValueError(f"tracking_uri must be a URI such as {DEFAULT_TRACKING_URI} or http://host:port, "
                         f"got {args.tracking_uri!r}")
    if args.gif_frames is not None and args.gif_frames < 0:
        raise ValueError(f"gif_frames must be >= 0, got {args.gif_frames}")
    if args.max_runner_restarts < 0:
        raise ValueError(f"max_runner_restarts must be >= 0, got {args.max_runner_restarts}")
    return StudyOptions(seeds=seeds, types=types, steps_scale=float(scale), runners=args.runners, backend=args.backend,
                        arenas=args.arenas, eval_arenas=args.eval_arenas, preset=args.preset, gif_frames=args.gif_frames,
                        experiment=args.experiment, checkpoint_dir=args.checkpoint_dir,
                        checkpoint_every_s=args.checkpoint_every, reuse=args.reuse, results_dir=args.results_dir,
                        tracking_uri=args.tracking_uri, progress=not args.no_progress,
                        max_runner_restarts=args.max_runner_restarts, world=args.world, ray_address=args.ray_address,
                        seeds_for=seeds_for, compute_dtype=world_compute_dtype(args.world))

