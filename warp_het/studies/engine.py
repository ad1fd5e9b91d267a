"""Studies: grids of curriculum pipelines over seeds and configurations, with reuse and reports.

A study is a list of `Cell`s; a cell is one `CurriculumPipeline` (its `PipelineSettings`) plus
labels (types, encoding, seed, stage) for the report. `Study.run()` works through the cells in
order under one MLflow parent run (tag `study=<name>`, reopened by later invocations of the same
grid so a study can grow seed by seed), each pipeline nested under it, and then writes the
report. For every cell, first found wins:

1. a finished-run summary with the same pipeline key anywhere under `results/*/runs/` (so the
   curriculum study reuses the encoding study's STE het runs, on any machine);
2. a FINISHED pipeline with the same settings in the MLflow store (`finished_results()`);
3. an unfinished one (interrupted, crashed): resumed from its last checkpoint;
4. otherwise it is trained. Stages named in `Cell.given` are adopted from another cell's result
   (their checkpoint) instead of being trained again.

A cell that raises is recorded (cell, error) and the study goes on; its dependants are skipped
and the exit status is 1. Ctrl-C, SIGTERM or SIGHUP marks the study run KILLED (exit 130 / 143 / 129);
the same command continues.

Each finished cell leaves `results/<study>/runs/<cell>-<key>.json` (settings, run ids, final
metrics, evaluation rows, training curve subsampled to <= 200 points, wall time): small,
committed, and enough to rebuild the report anywhere (`--report-only`). Checkpoints and the
sqlite store stay in `mlruns/` (ignored by git).
"""

from __future__ import annotations

import argparse
import contextlib
import fnmatch
import hashlib
import json
import math
import os
import shlex
import socket
import sys
import time
import traceback
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

from warp_het.studies import stats
from warp_het.curriculum.checkpoints import DamagedCheckpoint, verify_file
from warp_het.cli import EXIT_CODES_HELP, StopSignals, add_fault_args, exit_code, fault_line, is_operator_fault
from warp_het.faults import FAIL_ENV  # test hook: cell-name patterns that raise instead of running
from warp_het.curriculum.pipeline import BACKENDS, PRESETS, CurriculumPipeline, PipelineSettings
from warp_het.signals import shielded
from warp_het.curriculum.tracking import DEFAULT_EXPERIMENT, DEFAULT_TRACKING_URI, TrackingUnreachable

SUMMARY_FORMAT = 1
CURVE_POINTS = 200
CURVE_KEYS = ("agent_steps", "cum_reward_per_1000", "task_completion_per_1000", "right_wrong_ratio")
SMOKE_SCALE = 0.03
ENCODINGS = ("none", "ohe", "ste")


# ------------------------------------------------------------------------------- options
@dataclass(frozen=True)
class StudyOptions:
    """What every study takes from its command line."""

    seeds: tuple[int, ...] = tuple(range(7))
    types: tuple[int, ...] = (2, 3)
    steps_scale: float = 1.0
    """Multiplies the paper's budgets (0.1: a 10x shorter study)."""
    runners: int = 2
    backend: str = "process"
    arenas: int | None = None
    eval_arenas: int | None = None
    preset: str = "paper"
    gif_frames: int | None = None
    experiment: str = DEFAULT_EXPERIMENT
    checkpoint_dir: str = "mlruns/checkpoints"
    checkpoint_every_s: float = 120.0
    reuse: bool = True
    results_dir: str = "results"
    tracking_uri: str | None = None
    progress: bool = True
    max_runner_restarts: int = 3
    """Restarts allowed per env runner that dies or hangs (0: a runner failure fails the cell)."""

    def grid_dict(self) -> dict:
        """The options that change what a cell trains (not seeds, reuse, paths or output)."""
        return {"types": list(self.types), "steps_scale": self.steps_scale, "runners": self.runners,
                "backend": self.backend, "arenas": self.arenas, "eval_arenas": self.eval_arenas,
                "preset": self.preset, "gif_frames": self.gif_frames, "experiment": self.experiment}


def scaled(steps: int, scale: float) -> int:
    return max(1, int(round(steps * scale)))


def cell_settings(opts: StudyOptions, types: int, encoding: str, seed: int, stages: tuple[str, ...],
                  steps: dict[str, int] | None = None) -> PipelineSettings:
    """The pipeline of one cell; the same inputs give the same settings (and key) in every study.

    Budgets: `steps` where given, else the paper's (stages.paper_steps) times `steps_scale`."""
    from warp_het.curriculum import stages as stage_lib

    budget = {s: (steps or {}).get(s, scaled(stage_lib.paper_steps(types, s), opts.steps_scale)) for s in stages}
    smoke = opts.preset == "smoke"
    return PipelineSettings(
        stages=stages, types=types, encoding=encoding, seed=seed, steps=tuple(budget.items()), init_from="het",
        runners=opts.runners, backend=opts.backend,
        arenas=opts.arenas if opts.arenas is not None else (32 if smoke else None),
        eval_arenas=opts.eval_arenas if opts.eval_arenas is not None else (8 if smoke else 64),
        gif_frames=opts.gif_frames if opts.gif_frames is not None else (60 if smoke else 150),
        preset=opts.preset, experiment=opts.experiment, checkpoint_dir=opts.checkpoint_dir,
        checkpoint_every_s=opts.checkpoint_every_s if not smoke else min(opts.checkpoint_every_s, 30.0),
        max_runner_restarts=opts.max_runner_restarts)


@dataclass(frozen=True, eq=False)
class Cell:
    """One pipeline of a study."""

    name: str
    """Unique in the study, e.g. `het-2type-ste-seed0`."""
    settings: PipelineSettings
    labels: dict = field(default_factory=dict)
    """types, encoding, seed, arm... for grouping in the report."""
    given: tuple[tuple[str, str], ...] = ()
    """(stage, cell name): stages adopted from that (earlier) cell's result instead of trained."""

    @property
    def key(self) -> str:
        return self.settings.key()


# ------------------------------------------------------------------------------- CLI helpers
def _int_list(text: str, flag: str, minimum: int) -> tuple[int, ...]:
    try:
        values = tuple(int(v) for v in text.split(",") if v.strip())
    except ValueError:
        raise ValueError(f"{flag}: expected comma-separated integers, got {text!r}") from None
    if not values or any(v < minimum for v in values):
        raise ValueError(f"{flag}: expected integers >= {minimum}, got {text!r}")
    if len(set(values)) != len(values):
        raise ValueError(f"{flag}: repeats a value in {text!r}")
    return values


def parse_encodings(text: str) -> tuple[str, ...]:
    names = tuple(v.strip() for v in text.split(",") if v.strip())
    unknown = [n for n in names if n not in ENCODINGS]
    if not names or unknown:
        raise ValueError(f"--encodings: unknown encoding(s) {unknown or [text]}; allowed: {','.join(ENCODINGS)}")
    if len(set(names)) != len(names):
        raise ValueError(f"--encodings: repeats an encoding in {text!r}")
    return tuple(n for n in ENCODINGS if n in names)


class HelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """Shows defaults, except "(default: None)" where the help already says what None means."""

    def _get_help_string(self, action):
        if action.default is None and "default" in (action.help or ""):
            return action.help
        return super()._get_help_string(action)


def add_study_args(p: argparse.ArgumentParser, default_types: str = "2,3") -> None:
    """The options every study shares (passed through to each cell's PipelineSettings)."""
    p.add_argument("--seeds", type=int, default=7, help="seeds 0..N-1 per configuration (the paper: 7); at least 2")
    p.add_argument("--seed-list", default=None, metavar="S,S,...",
                   help="explicit seeds instead of --seeds (default: 0..N-1), e.g. 7,8 to extend a study seed by seed")
    p.add_argument("--types", default=default_types, help="robot-type setups, comma-separated (>= 2)")
    p.add_argument("--steps-scale", type=float, default=None,
                   help=f"multiplies the paper's budgets (0.1: 10x shorter); default 1 with --preset paper, "
                        f"{SMOKE_SCALE} with --preset smoke")
    p.add_argument("--reuse", action=argparse.BooleanOptionalAction, default=True,
                   help="reuse finished runs (results/*/runs/ summaries, then the MLflow store) and resume "
                        "interrupted ones; --no-reuse trains every cell anew")
    p.add_argument("--report-only", action="store_true",
                   help="train nothing and open no MLflow store: rebuild report.md from results/*/runs/*.json")
    p.add_argument("--results-dir", default="results", help="where results/<study>/ (report, plots, runs/) is written")
    p.add_argument("--tracking-uri", default=None,
                   help=f"MLflow tracking URI (default: $MLFLOW_TRACKING_URI or {DEFAULT_TRACKING_URI})")
    p.add_argument("--experiment", default=DEFAULT_EXPERIMENT, help="MLflow experiment (keep one for all studies)")
    p.add_argument("--runners", type=int, default=2, help="EnvRunners per run (runs are sequential)")
    p.add_argument("--backend", default="process", choices=BACKENDS, help="where EnvRunners run")
    p.add_argument("--arenas", type=int, default=None,
                   help="training arenas per run (default: the algorithm's; 32 with --preset smoke)")
    p.add_argument("--eval-arenas", type=int, default=None,
                   help="fresh arenas of each stage's 1000-step evaluation (default 64; 8 with --preset smoke)")
    p.add_argument("--gif-frames", type=int, default=None, help="frames of each stage's GIF (default 150; 60 smoke; 0: none)")
    p.add_argument("--preset", default="paper", choices=PRESETS,
                   help="smoke: small arenas and budgets, same code path, to check the set-up")
    p.add_argument("--checkpoint-dir", default="mlruns/checkpoints", help="where stage checkpoints are kept")
    p.add_argument("--checkpoint-every", type=float, default=120.0, metavar="SECONDS",
                   help="save a checkpoint during a stage at most this often")
    add_fault_args(p)
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.epilog = EXIT_CODES_HELP


def options_from_args(args: argparse.Namespace) -> StudyOptions:
    """Validated StudyOptions; ValueError naming the flag on bad input."""
    if args.seed_list is not None:
        seeds = _int_list(args.seed_list, "--seed-list", 0)
        if len(seeds) < 2:
            raise ValueError(f"--seed-list: the t-tests need at least 2 seeds per configuration, got {args.seed_list!r}")
    else:
        if args.seeds < 2:
            raise ValueError(f"--seeds: the t-tests need at least 2 seeds per configuration, got {args.seeds}")
        seeds = tuple(range(args.seeds))
    types = _int_list(args.types, "--types", 2)
    scale = args.steps_scale if args.steps_scale is not None else (SMOKE_SCALE if args.preset == "smoke" else 1.0)
    if not (math.isfinite(scale) and scale > 0):
        raise ValueError(f"--steps-scale must be a positive number, got {args.steps_scale}")
    if args.runners < 1:
        raise ValueError(f"--runners must be >= 1, got {args.runners}")
    if args.arenas is not None and args.arenas < args.runners:
        raise ValueError(f"--arenas must be >= --runners ({args.runners}), got {args.arenas}")
    if args.eval_arenas is not None and args.eval_arenas < 1:
        raise ValueError(f"--eval-arenas must be >= 1, got {args.eval_arenas}")
    if args.tracking_uri is not None and "://" not in args.tracking_uri:
        raise ValueError(f"--tracking-uri must be a URI such as {DEFAULT_TRACKING_URI} or http://host:port, "
                         f"got {args.tracking_uri!r}")
    if args.gif_frames is not None and args.gif_frames < 0:
        raise ValueError(f"--gif-frames must be >= 0, got {args.gif_frames}")
    if args.max_runner_restarts < 0:
        raise ValueError(f"--max-runner-restarts must be >= 0, got {args.max_runner_restarts}")
    return StudyOptions(seeds=seeds, types=types, steps_scale=float(scale), runners=args.runners, backend=args.backend,
                        arenas=args.arenas, eval_arenas=args.eval_arenas, preset=args.preset, gif_frames=args.gif_frames,
                        experiment=args.experiment, checkpoint_dir=args.checkpoint_dir,
                        checkpoint_every_s=args.checkpoint_every, reuse=args.reuse, results_dir=args.results_dir,
                        tracking_uri=args.tracking_uri, progress=not args.no_progress,
                        max_runner_restarts=args.max_runner_restarts)


# ------------------------------------------------------------------------------- summaries
def _now() -> str:
    return datetime.now(timezone.utc).isoformat(timespec="seconds")


def atomic_write(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    tmp.write_text(text)
    os.replace(tmp, path)


def _clean(value):
    """JSON-safe: non-finite floats -> None, numpy scalars -> Python, tuples -> lists."""
    if isinstance(value, dict):
        return {str(k): _clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_clean(v) for v in value]
    if isinstance(value, (np.floating, float)):
        return float(value) if math.isfinite(value) else None
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.bool_):
        return bool(value)
    return value


def subsample(points: list[dict], limit: int = CURVE_POINTS) -> list[dict]:
    """At most `limit` points, evenly spaced, first and last kept."""
    if len(points) <= limit:
        return points
    idx = np.unique(np.linspace(0, len(points) - 1, limit).round().astype(int))
    return [points[i] for i in idx]


def _curve_from_history(history: list[dict]) -> list[dict]:
    return subsample([{k: h.get(k) for k in CURVE_KEYS if k in h} for h in history])


def _load_curve(client, result: dict) -> list[dict]:
    path = result.get("history")
    if path and os.path.isfile(path):
        return _curve_from_history(json.loads(Path(path).read_text()))
    if client is None:
        return []
    by_step: dict[int, dict] = {}
    for key in CURVE_KEYS[1:]:
        for m in client.get_metric_history(result["run_id"], key):
            by_step.setdefault(int(m.step), {"agent_steps": float(m.step)})[key] = float(m.value)
    return subsample([by_step[s] for s in sorted(by_step)])


def _load_table(client, result: dict) -> dict:
    path = result.get("table")
    if path and os.path.isfile(path):
        return json.loads(Path(path).read_text())
    if client is None:
        return {"rows": []}
    local = client.download_artifacts(result["run_id"], "evaluation.json")
    return json.loads(Path(local).read_text())


def _run_wall_s(client, run_id: str) -> float | None:
    if client is None:
        return None
    info = client.get_run(run_id).info
    if info.end_time and info.start_time:
        return (info.end_time - info.start_time) / 1000.0
    return None


def make_summary(study: str, cell: Cell, results: dict[str, dict], client, pipeline_run_id: str | None,
                 study_run_id: str | None, source: str, wall_s: float | None) -> dict:
    """The committed record of one finished cell (see the module docstring)."""
    from warp_het.curriculum import stages as stage_lib

    s = cell.settings
    adopted = {stage for stage, _ in cell.given}
    out_stages = {}
    for spec in s.plan():
        r = results[spec.name]
        table = _load_table(client, r)
        out_stages[spec.name] = {
            "run_id": r["run_id"], "steps": spec.steps, "init_from": spec.init_from, "adopted": spec.name in adopted,
            "summary": r.get("summary", {}), "final_train": r.get("final_train", {}),
            "rows": table.get("rows", []), "type_names": table.get("types"), "mode": table.get("mode", spec.name),
            "dt": stage_lib.stage_config(s.types, spec.name, s.encoding).dt,
            "curve": _load_curve(client, r), "wall_s": None if spec.name in adopted else _run_wall_s(client, r["run_id"]),
            "result": r,
        }
    if wall_s is None:
        walls = [v["wall_s"] for v in out_stages.values() if v["wall_s"] is not None and not v["adopted"]]
        wall_s = float(sum(walls)) if walls else None
    return _clean({
        "format": SUMMARY_FORMAT, "study": study, "cell": cell.name, "key": cell.key, "labels": cell.labels,
        "settings": s.to_dict(), "given": {stage: name for stage, name in cell.given},
        "pipeline_run_id": pipeline_run_id, "study_run_id": study_run_id, "source": source,
        "wall_s": wall_s, "host": socket.gethostname(), "finished_at": _now(), "stages": out_stages,
    })


class SummaryIndex:
    """Finished-cell summaries under results/*/runs/, by pipeline key (the latest wins)."""

    def __init__(self, results_dir: Path):
        self.results_dir = Path(results_dir)
        self.by_key: dict[str, tuple[Path, dict]] = {}
        for path in sorted(self.results_dir.glob("*/runs/*.json")):
            try:
                summary = json.loads(path.read_text())
            except (OSError, ValueError):
                continue
            if isinstance(summary, dict) and summary.get("format") == SUMMARY_FORMAT and "key" in summary:
                self._keep(path, summary)

    def _keep(self, path: Path, summary: dict) -> None:
        old = self.by_key.get(summary["key"])
        if old is None or old[1].get("finished_at", "") <= summary.get("finished_at", ""):
            self.by_key[summary["key"]] = (path, summary)

    def get(self, key: str) -> dict | None:
        found = self.by_key.get(key)
        return found[1] if found else None

    def path(self, key: str) -> Path | None:
        found = self.by_key.get(key)
        return found[0] if found else None

    def add(self, path: Path, summary: dict) -> None:
        atomic_write(path, json.dumps(summary, indent=1))
        self._keep(path, summary)


# ------------------------------------------------------------------------------- the study
@dataclass
class StudyContext:
    """What a report builder gets: the cells, their summaries (None: not available) and failures."""

    name: str
    cells: list[Cell]
    summaries: dict[str, dict | None]
    failures: dict[str, str]
    options: StudyOptions
    study_dir: Path
    invocations: list[dict]
    sources: dict[str, str]
    summary_paths: dict[str, str]


class CellSkipped(RuntimeError):
    pass


class Study:
    """Runs `cells` (see the module docstring) and writes the report with `build_report(ctx)`.

    `build_report` returns (markdown, data); it may write figures into `ctx.study_dir`."""

    def __init__(self, name: str, cells: list[Cell], options: StudyOptions, build_report,
                 argv: list[str] | None = None, out=sys.stdout, command: str | None = None):
        names = [c.name for c in cells]
        if len(set(names)) != len(names):
            raise ValueError(f"duplicate cell names in study {name}")
        self.name = name
        self.cells = cells
        self.opts = options
        self.build_report = build_report
        self.argv = argv
        self.out = out
        self.command = command or f"python -m pipelines.{name}"
        self.study_dir = Path(options.results_dir) / name
        self.index = SummaryIndex(Path(options.results_dir))
        self.summaries: dict[str, dict | None] = {}
        self.failures: dict[str, str] = {}
        self.sources: dict[str, str] = {}
        self.client = None
        self.exp_id = None
        self.study_run_id: str | None = None
        self.stop_code = 130
        """Exit status after a stop: 128 + the signal (warp_het.signals)."""

    def _say(self, text: str) -> None:
        print(text, file=self.out, flush=True)

    @property
    def study_key(self) -> str:
        d = {"study": self.name, **self.opts.grid_dict()}
        return hashlib.sha1(json.dumps(d, sort_keys=True, default=str).encode()).hexdigest()[:16]

    # MLflow --------------------------------------------------------------------------------
    def _open_tracking(self) -> None:
        from warp_het.curriculum import tracking

        uri = tracking.resolve_tracking_uri(self.opts.tracking_uri)
        tracking.check_tracking_uri(uri)  # a server that does not answer fails here, in seconds
        self.uri = uri
        self.client = tracking.client_for(uri)
        self.exp_id = tracking.experiment_id(self.client, self.opts.experiment, uri)
        tracking.close_stale_runs(self.client, self.exp_id)
        runs = self.client.search_runs([self.exp_id], filter_string=f"tags.`warp_het.study_key` = '{self.study_key}'",
                                       order_by=["attributes.start_time DESC"], max_results=1)
        tags = {"seeds": ",".join(map(str, self.opts.seeds)), **tracking.owner_tags()}
        if self.argv is not None:
            tags["command"] = f"{self.command} {shlex.join(self.argv)}"
        if runs:
            self.study_run_id = runs[0].info.run_id
            self.client.update_run(self.study_run_id, status="RUNNING")
            self._say(f"study {self.name}: continuing MLflow study run {self.study_run_id}")
        else:
            run = self.client.create_run(self.exp_id, run_name=f"study-{self.name}",
                                         tags={"study": self.name, "warp_het.study_key": self.study_key, **tags})
            self.study_run_id = run.info.run_id
            tracking.log_params(self.client, self.study_run_id, tracking.flatten("", self.opts.grid_dict()))
        for k, v in tags.items():
            self.client.set_tag(self.study_run_id, k, v)

    def _unfinished_parent(self, key: str) -> tuple[bool, str | None]:
        """(True, its parent run id) if an unfinished pipeline with this key can be resumed."""
        runs = self.client.search_runs(
            [self.exp_id], filter_string=f"tags.`warp_het.pipeline_key` = '{key}' and attributes.status != 'FINISHED'",
            order_by=["attributes.start_time DESC"], max_results=1)
        if not runs:
            return False, None
        return True, runs[0].data.tags.get("mlflow.parentRunId")

    # Cells ---------------------------------------------------------------------------------
    def _pipeline(self, cell: Cell, **kw) -> CurriculumPipeline:
        return CurriculumPipeline(cell.settings, tracking_uri=self.uri, progress=self.opts.progress, out=self.out,
                                  run_name=cell.name, **kw)

    def _given(self, cell: Cell, by_name: dict[str, Cell]) -> dict[str, dict]:
        """Results of the stages `cell` adopts; a dependency whose checkpoint is gone is retrained."""
        given = {}
        for stage, dep_name in cell.given:
            dep = self.summaries.get(dep_name)
            if dep is None:
                raise CellSkipped(f"needs {dep_name}, which {'failed' if dep_name in self.failures else 'has no result'}")
            result = dep["stages"][stage]["result"]
            try:
                verify_file(result.get("checkpoint", ""))
            except (FileNotFoundError, DamagedCheckpoint) as error:
                self._say(f"[{cell.name}] checkpoint of {dep_name} cannot be used ({error}); "
                          f"training {dep_name} again")
                dep = self._train(by_name[dep_name], {}, fresh=True)
                self.summaries[dep_name] = dep
                result = dep["stages"][stage]["result"]
            given[stage] = result
        return given

    def _train(self, cell: Cell, given: dict[str, dict], fresh: bool = False) -> dict:
        t0 = time.monotonic()
        resumable, parent = (False, None) if fresh or not self.opts.reuse else self._unfinished_parent(cell.key)
        if resumable:
            self._say(f"[{cell.name}] resuming its unfinished pipeline")
            pipeline = self._pipeline(cell, resume=True, parent_run_id=parent, given=given)
            source = "resumed"
        else:
            pipeline = self._pipeline(cell, parent_run_id=self.study_run_id, given=given)
            source = "trained"
        results = pipeline.run()
        summary = make_summary(self.name, cell, results, self.client, pipeline.parent_id, self.study_run_id, source,
                               time.monotonic() - t0)
        self.index.add(self.study_dir / "runs" / f"{cell.name}-{cell.key}.json", summary)
        self.sources[cell.name] = source
        return summary

    def _process(self, cell: Cell, by_name: dict[str, Cell]) -> dict:
        patterns = [p for p in os.environ.get(FAIL_ENV, "").split(",") if p.strip()]
        if any(fnmatch.fnmatch(cell.name, p.strip()) for p in patterns):
            raise RuntimeError(f"injected failure ({FAIL_ENV})")
        if self.opts.reuse:
            found = self.index.get(cell.key)
            if found is not None:
                self.sources[cell.name] = "results"
                return found
            pipeline = self._pipeline(cell)
            results = pipeline.finished_results()
            if results is not None:
                summary = make_summary(self.name, cell, results, self.client, pipeline.parent_id, self.study_run_id,
                                       "store", None)
                self.index.add(self.study_dir / "runs" / f"{cell.name}-{cell.key}.json", summary)
                self.sources[cell.name] = "store"
                return summary
        return self._train(cell, self._given(cell, by_name), fresh=not self.opts.reuse)

    # The study -----------------------------------------------------------------------------
    def run(self, report_only: bool = False) -> int:
        """Exit status: 0 all cells done, 1 some failed, 130 interrupted."""
        started, t0 = _now(), time.monotonic()
        status = "finished"
        try:
            if report_only:
                for cell in self.cells:
                    self.summaries[cell.name] = self.index.get(cell.key)
                    if self.summaries[cell.name] is not None:
                        self.sources[cell.name] = "results"
            else:
                self._open_tracking()
                by_name = {c.name: c for c in self.cells}
                for i, cell in enumerate(self.cells):
                    self._say(f"\n== study {self.name}: cell {i + 1}/{len(self.cells)} {cell.name} ==")
                    try:
                        self.summaries[cell.name] = self._process(cell, by_name)
                        self._say(f"[{cell.name}] {self.sources.get(cell.name)}")
                    except KeyboardInterrupt:
                        raise
                    except Exception as error:  # one failing cell must not stop the others
                        self.summaries[cell.name] = None
                        kind = "skipped" if isinstance(error, CellSkipped) else "failed"
                        fault = is_operator_fault(error)  # a dead runner, MLflow gone...: one line
                        line = fault_line(error) if fault else f"{type(error).__name__}: {error}"
                        self.failures[cell.name] = f"{kind}: {line}"
                        self._say(f"[{cell.name}] {kind}: {line}")
                        if kind == "failed" and not fault:
                            self._say("".join(traceback.format_exception(error))[-3000:])
                status = "failed" if self.failures else "finished"
        except KeyboardInterrupt as error:
            status = "interrupted"
            self.stop_code = exit_code(error)
        with shielded() if status == "interrupted" else contextlib.nullcontext():
            return self._close(status, started, t0, report_only)

    def _close(self, status: str, started: str, t0: float, report_only: bool) -> int:
        """Records the invocation, writes the report, closes the study run; the exit status."""
        wall = time.monotonic() - t0
        if not report_only:
            self._record_invocation(started, wall, status)
        self._write_report(report_only)
        if self.client is not None and self.study_run_id is not None:
            self._finish_tracking(status)
        done = sum(1 for v in self.summaries.values() if v is not None)
        trained = sum(1 for v in self.sources.values() if v in ("trained", "resumed"))
        self._say(f"\nstudy {self.name}: {done}/{len(self.cells)} cells done ({trained} trained now, "
                  f"{done - trained} reused), {len(self.failures)} failed or skipped, wall time {_hms(wall)}; "
                  f"report: {self.study_dir / 'report.md'}")
        for name, error in self.failures.items():
            self._say(f"  {name}: {error}")
        if status == "interrupted":
            self._say(f"interrupted: rerun the same command to continue ({self.command} "
                      f"{shlex.join(self.argv or [])}); finished cells are reused, the interrupted one resumes")
            return self.stop_code
        return 1 if self.failures else 0

    def _record_invocation(self, started: str, wall: float, status: str) -> None:
        path = self.study_dir / "invocations.json"
        history = json.loads(path.read_text()) if path.exists() else []
        history.append(_clean({
            "started": started, "wall_s": round(wall, 1), "status": status, "host": socket.gethostname(),
            "command": f"{self.command} {shlex.join(self.argv or [])}", "study_run_id": self.study_run_id,
            "trained": [n for n, s in self.sources.items() if s in ("trained", "resumed")],
            "reused": [n for n, s in self.sources.items() if s in ("results", "store")],
            "failed": self.failures, "options": {**self.opts.grid_dict(), "seeds": list(self.opts.seeds)},
        }))
        atomic_write(path, json.dumps(history, indent=1))

    def _write_report(self, report_only: bool) -> None:
        path = self.study_dir / "invocations.json"
        invocations = json.loads(path.read_text()) if path.exists() else []
        failures = dict(self.failures)
        if report_only and invocations:  # say why a cell is missing if its last attempt recorded it
            for name, error in invocations[-1].get("failed", {}).items():
                if self.summaries.get(name) is None:
                    failures[name] = error
        paths = {c.name: str(self.index.path(c.key)) for c in self.cells if self.index.path(c.key)}
        ctx = StudyContext(self.name, self.cells, self.summaries, failures, self.opts, self.study_dir, invocations,
                           dict(self.sources), paths)
        self.study_dir.mkdir(parents=True, exist_ok=True)
        markdown, data = self.build_report(ctx)
        markdown += "\n" + runs_section(ctx)
        data = {"study": self.name, "generated_at": _now(), "options": {**self.opts.grid_dict(),
                "seeds": list(self.opts.seeds)}, "failures": failures, "wall": wall_times(ctx),
                "cells": {c.name: {"key": c.key, "available": self.summaries.get(c.name) is not None,
                                   "labels": c.labels, "wall_s": (self.summaries.get(c.name) or {}).get("wall_s"),
                                   "trained_in": (self.summaries.get(c.name) or {}).get("study")}
                          for c in self.cells}, **data}
        atomic_write(self.study_dir / "report.md", markdown)
        atomic_write(self.study_dir / "report.json", json.dumps(_clean(data), indent=1))

    def _finish_tracking(self, status: str) -> None:
        try:
            self.client.log_artifacts(self.study_run_id, str(self.study_dir), artifact_path="report")
            from mlflow.entities import Metric

            stamp = int(time.time() * 1000)
            done = sum(1 for v in self.summaries.values() if v is not None)
            self.client.log_batch(self.study_run_id, metrics=[Metric("cells_done", done, stamp, 0),
                                                              Metric("cells_failed", len(self.failures), stamp, 0)])
        finally:
            mlflow_status = {"finished": "FINISHED", "failed": "FAILED", "interrupted": "KILLED"}[status]
            self.client.set_terminated(self.study_run_id, status=mlflow_status)


# ------------------------------------------------------------------------------- report helpers
def _hms(seconds: float | None) -> str:
    if seconds is None or not math.isfinite(seconds):
        return "n/a"
    seconds = int(round(seconds))
    return f"{seconds // 3600}:{seconds // 60 % 60:02d}:{seconds % 60:02d}"


def wall_times(ctx: StudyContext) -> dict:
    """Compute time of the runs this study trained itself (adopted stages excluded), of the runs it
    shares with other studies, and of its invocations."""
    own, shared = [], []
    for c in ctx.cells:
        s = ctx.summaries.get(c.name)
        if s is not None and s.get("wall_s"):
            (own if s.get("study") == ctx.name else shared).append(s["wall_s"])
    return {"cells_wall_s": float(sum(own)) if own else None, "cells_with_wall": len(own),
            "shared_wall_s": float(sum(shared)) if shared else None, "shared_cells": len(shared),
            "invocations_wall_s": float(sum(i.get("wall_s") or 0 for i in ctx.invocations)),
            "invocations": len(ctx.invocations)}


def runs_section(ctx: StudyContext) -> str:
    """Failures, the run list (cell, source, MLflow ids, wall time) and the study's wall time."""
    lines = []
    missing = [c.name for c in ctx.cells if ctx.summaries.get(c.name) is None]
    if ctx.failures or missing:
        lines += ["## Failed or missing runs", "", "| cell | status |", "| --- | --- |"]
        for name in missing:
            lines.append(f"| {name} | {ctx.failures.get(name, 'not run yet').replace('|', '/')} |")
        lines.append("")
    w = wall_times(ctx)
    lines += ["## Runs", "",
              f"Compute wall time of the {w['cells_with_wall']} runs this study trained: **{_hms(w['cells_wall_s'])}**"
              f" (plus {w['shared_cells']} runs shared with other studies, {_hms(w['shared_wall_s'])}, counted there; "
              f"adopted stages are counted where they were trained); {w['invocations']} invocation(s) of this "
              f"command took {_hms(w['invocations_wall_s'])} in total (reused runs take seconds).", "",
              "| cell | source | MLflow pipeline run | stage runs | agent-steps | wall time | summary |",
              "| --- | --- | --- | --- | ---: | ---: | --- |"]
    for cell in ctx.cells:
        s = ctx.summaries.get(cell.name)
        if s is None:
            continue
        stages = ", ".join(f"{k}{' (adopted)' if v.get('adopted') else ''}: `{v['run_id'][:8]}`"
                           for k, v in s["stages"].items())
        steps = sum(v["steps"] for v in s["stages"].values() if not v.get("adopted"))
        source = ctx.sources.get(cell.name, "results")
        rel = os.path.relpath(ctx.summary_paths.get(cell.name, ""), ctx.study_dir) if ctx.summary_paths.get(cell.name) else ""
        lines.append(f"| {cell.name} | {source} | `{(s.get('pipeline_run_id') or '')[:8]}` | {stages} | {steps:,} | "
                     f"{_hms(s.get('wall_s'))} | [{Path(rel).name}]({rel}) |")
    return "\n".join(lines) + "\n"


def stage_value(summary: dict | None, stage: str, metric: str) -> float | None:
    """A headline number of a stage: `eval:<summary key>`, `train:<final_train key>` or a row metric."""
    if summary is None or stage not in summary.get("stages", {}):
        return None
    st = summary["stages"][stage]
    if metric.startswith("eval:"):
        v = st["summary"].get(metric[5:])
    elif metric.startswith("train:"):
        v = st["final_train"].get(metric[6:])
    else:
        v = next((r["mean"] for r in st["rows"] if r["metric"] == metric), None)
    return float(v) if isinstance(v, (int, float)) and math.isfinite(v) else None


def group_stats(values: list[float]) -> dict:
    """summary() + IQM with stratified-bootstrap CI, or what is possible with fewer than 2 values."""
    values = [v for v in values if v is not None and math.isfinite(v)]
    out: dict = {"n": len(values), "values": values}
    if not values:
        return out
    out.update(mean=float(np.mean(values)), min=float(min(values)), max=float(max(values)))
    if len(values) >= 2:
        out.update(stats.summary(values))
        point, low, high = stats.stratified_bootstrap_ci(values, stats.iqm)
        out.update(iqm=point, iqm_low=low, iqm_high=high)
    return out


def compare_groups(a: list[float], b: list[float], paired: bool = False) -> dict | None:
    """Tests of a vs b (t_test: Student and Welch, Cohen's d, Hedges' g; P(a > b) with CI); paired
    adds scipy's related-samples t-test. None if either side has fewer than 2 values."""
    a = [v for v in a if v is not None and math.isfinite(v)]
    b = [v for v in b if v is not None and math.isfinite(v)]
    if len(a) < 2 or len(b) < 2:
        return None
    out = stats.t_test(a, b)
    out["poi"], out["poi_low"], out["poi_high"] = stats.probability_of_improvement_ci(a, b)
    out["n_a"], out["n_b"] = len(a), len(b)
    return out


def paired_test(a: list[float | None], b: list[float | None]) -> dict | None:
    """Related-samples t-test of a vs b on the pairs where both exist (scipy.stats.ttest_rel)."""
    from scipy import stats as sps

    pairs = [(x, y) for x, y in zip(a, b) if x is not None and y is not None]
    if len(pairs) < 2:
        return None
    x, y = np.array(pairs).T
    d = x - y
    if np.all(d == d[0]):  # zero variance of the differences: stats.t_test's convention
        t, p = (math.nan, math.nan) if d[0] == 0 else (math.copysign(math.inf, d[0]), 0.0)
        return {"n_pairs": len(pairs), "t": t, "p": p, "mean_diff": float(d[0])}
    res = sps.ttest_rel(x, y)
    return {"n_pairs": len(pairs), "t": float(res.statistic), "p": float(res.pvalue), "mean_diff": float(np.mean(x - y))}


def fmt(value, spec: str = ".1f") -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "–"
    return format(value, spec)


def fmt_p(p) -> str:
    if p is None or not math.isfinite(p):
        return "–"
    return f"{p:.2e}" if p < 1e-3 else f"{p:.4f}"


def fmt_ci(low, high, spec: str = ".1f") -> str:
    if low is None or high is None:
        return "–"
    return f"({fmt(low, spec)}, {fmt(high, spec)})"


def curve_arrays(summary: dict | None, stage: str, key: str = "cum_reward_per_1000",
                 offset: float = 0.0) -> tuple[np.ndarray, np.ndarray] | None:
    if summary is None or stage not in summary["stages"]:
        return None
    pts = [p for p in summary["stages"][stage]["curve"] if p.get(key) is not None and p.get("agent_steps") is not None]
    if len(pts) < 1:
        return None
    x = np.array([p["agent_steps"] for p in pts], float) + offset
    return x, np.array([p[key] for p in pts], float)


def mean_ci_band(curves: list[tuple[np.ndarray, np.ndarray]], points: int = 100,
                 confidence: float = 0.95) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None:
    """Curves interpolated onto the steps all of them cover; mean and t-based CI over curves."""
    from scipy import stats as sps

    curves = [c for c in curves if c is not None and len(c[0]) >= 1]
    if not curves:
        return None
    lo, hi = max(c[0][0] for c in curves), min(c[0][-1] for c in curves)
    grid = np.linspace(lo, hi, points) if hi > lo else np.array([hi])
    ys = np.array([np.interp(grid, x, y) for x, y in curves])
    mean = ys.mean(0)
    if len(curves) < 2:
        return grid, mean, mean, mean
    half = sps.t.ppf(0.5 * (1 + confidence), len(curves) - 1) * ys.std(0, ddof=1) / np.sqrt(len(curves))
    return grid, mean, mean - half, mean + half


def plot_band(ax, curves, label: str, color=None, points: int = 100) -> None:
    band = mean_ci_band(curves, points)
    if band is None:
        return
    grid, mean, low, high = band
    line, = ax.plot(grid / 1e6, mean, label=f"{label} (n={len([c for c in curves if c is not None])})", color=color)
    ax.fill_between(grid / 1e6, low, high, alpha=0.25, color=line.get_color())


def new_figure(ncols: int, width: float = 4.2, height: float = 3.4):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, ncols, figsize=(width * ncols, height), squeeze=False)
    return fig, axes[0]


def save_figure(fig, path: Path) -> str:
    import matplotlib.pyplot as plt

    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    tmp = path.with_name(f".{path.stem}.tmp.png")
    fig.savefig(tmp, dpi=90)
    plt.close(fig)
    os.replace(tmp, path)
    return path.name


def exit_with_study(study: Study, report_only: bool) -> int:
    """Runs `study` as a CLI does: stop signals as Ctrl-C, the exit codes of `warp_het.cli`."""
    with StopSignals() as stops:
        try:
            code = study.run(report_only=report_only)
        except KeyboardInterrupt as error:
            return exit_code(error)
        except TrackingUnreachable as error:  # checked before any cell trains: bad input, exit 2
            print(f"{study.command}: error: {error}", file=sys.stderr, flush=True)
            return 2
        stops.finished()
    return code
