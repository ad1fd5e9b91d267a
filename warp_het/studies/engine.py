"""The study engine: a grid of curriculum pipelines over seeds and configurations, run with reuse, then reported.

A study is a list of `Cell`s; a cell is one `CurriculumPipeline` (its `PipelineSettings`) plus
labels (types, encoding, seed, stage) for the report. `Study.run()` works through the cells in
order and then writes the report. MLflow: one experiment per study and world (`StudyOptions.
experiment_for`, e.g. "compare_encodings (default world)", a model-training experiment), holding the
study's state as experiment tags and one top-level run per cell, named by the cell, tagged with
every label (types, encoding, seed, stage, arm, world) and carrying the trained stage's curves
and final metrics (`single_run`: nothing nested): the runs table and chart view show the
study's cells and can group them by any tag. For every cell, first found wins:

1. a finished-run summary with the same pipeline key anywhere under `results/<world>/*/runs/`
   (so the curriculum study reuses the encoding study's STE het runs, on any machine);
2. a FINISHED pipeline with the same settings in the study's experiment (`finished_results()`);
3. an unfinished one (interrupted, crashed): resumed from its last checkpoint;
4. otherwise it is trained. Stages named in `Cell.given` are adopted from another cell's result
   (their checkpoint) instead of being trained again.

`run_grid` runs several studies' cells in one order (the whole grid of a world,
`warp_het.studies.grid`), each cell in every study that has its key, with the same reuse.

A cell that raises is recorded (cell, error) and the study goes on; its dependants are skipped
and the exit status is 1. Ctrl-C, SIGTERM or SIGHUP marks the cell's runs KILLED (exit 130 / 143 / 129);
the same command continues; the report written at the stop counts every finished cell, reached or not
(as `--report-only` does). Checkpoints and the sqlite store stay in `mlruns/` (ignored by git);
the summaries (`warp_het.studies.summaries`) are committed.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import fnmatch
import hashlib
import json
import os
import shlex
import socket
import sys
import time
import traceback

from warp_het import options
from warp_het.cli import StopSignals, exit_code, fault_line, is_operator_fault
from warp_het.curriculum.checkpoints import DamagedCheckpoint, verify_file
from warp_het.curriculum.pipeline import CurriculumPipeline
from warp_het.curriculum.tracking import TrackingUnreachable
from warp_het.faults import FAIL_ENV  # test hook: cell-name patterns that raise instead of running
from warp_het.files import atomic_write_text
from warp_het.signals import shielded
from warp_het.studies.cell import Cell, CellSkipped, cell_tags
from warp_het.studies.context import StudyContext
from warp_het.studies.options import StudyOptions, add_study_args, options_from_args
from warp_het.studies import ray_cells
from warp_het.studies.ray_cells import RayUnreachable
from warp_het.studies.reports.markdown import hms
from warp_het.studies.reports.sections import runs_section, wall_times
from warp_het.studies.summaries import SummaryIndex, clean, code_of, make_summary, now, provenance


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
        self.study_dir = options.study_root / name
        self.index = SummaryIndex(options.study_root, study=name)
        self.summaries: dict[str, dict | None] = {}
        self.failures: dict[str, str] = {}
        self.sources: dict[str, str] = {}
        self.client = None
        self.exp_id = None
        self.experiment = options.experiment_for(name)
        self.stop_code = 130
        """Exit status after a stop: 128 + the signal (warp_het.signals)."""

    def say(self, text: str) -> None:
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
        self.exp_id = tracking.experiment_id(self.client, self.experiment, uri)
        tracking.close_stale_runs(self.client, self.exp_id)
        # The study itself is the experiment: no run of its own (the chart view then shows cells only).
        tags = {"study": self.name, "world": self.opts.world, "warp_het.study_key": self.study_key,
                "warp_het.study_status": "RUNNING", "seeds": ",".join(map(str, self.opts.seeds))}
        if self.argv is not None:
            tags["command"] = f"{self.command} {shlex.join(self.argv)}"
        for k, v in tags.items():
            self.client.set_experiment_tag(self.exp_id, k, v)
        self.say(f"study {self.name}: MLflow experiment {self.experiment!r} ({self.exp_id}) at {uri}")

    def unfinished_parent(self, key: str) -> tuple[bool, str | None]:
        """(True, its parent run id) if an unfinished pipeline with this key can be resumed."""
        runs = self.client.search_runs(
            [self.exp_id], filter_string=f"tags.`warp_het.pipeline_key` = '{key}' and attributes.status != 'FINISHED'",
            order_by=["attributes.start_time DESC"], max_results=1)
        if not runs:
            return False, None
        return True, runs[0].data.tags.get("mlflow.parentRunId")

    # Cells ---------------------------------------------------------------------------------
    def _pipeline(self, cell: Cell, **kw) -> CurriculumPipeline:
        """The cell's pipeline, in the study's experiment, as one top-level run named by the cell
        with a tag per label, holding its stages (`single_run`)."""
        settings = dataclasses.replace(cell.settings, experiment=self.experiment)  # not part of the key
        return CurriculumPipeline(settings, tracking_uri=self.uri, progress=self.opts.progress, out=self.out,
                                  run_name=cell.name, tags=cell_tags(self.name, cell), single_run=True, **kw)

    def _dependency(self, cell: Cell, stage: str, dep_name: str, by_name: dict[str, Cell]) -> dict:
        """The result of `stage` of the earlier cell `dep_name`; a dependency whose checkpoint is
        gone is trained again (resuming that retraining's unfinished pipeline after a stop)."""
        dep = self.summaries.get(dep_name)
        if dep is None:
            raise CellSkipped(f"needs {dep_name}, which {'failed' if dep_name in self.failures else 'has no result'}")
        result = dep["stages"][stage]["result"]
        try:
            verify_file(result.get("checkpoint", ""))
        except (FileNotFoundError, DamagedCheckpoint) as error:
            self.say(f"[{cell.name}] checkpoint of {dep_name} cannot be used ({error}); "
                      f"training {dep_name} again")
            dep = self._train(by_name[dep_name], {})
            self.summaries[dep_name] = dep
            result = dep["stages"][stage]["result"]
        return result

    def given_results(self, cell: Cell, by_name: dict[str, Cell]) -> dict[str, dict]:
        """Results of the stages `cell` adopts."""
        return {stage: self._dependency(cell, stage, dep_name, by_name) for stage, dep_name in cell.given}

    def start_result(self, cell: Cell, by_name: dict[str, Cell]) -> dict | None:
        """The het result `cell` starts from (`Cell.start`), or None."""
        return self._dependency(cell, "het", cell.start, by_name) if cell.start else None

    def _train(self, cell: Cell, given: dict[str, dict], fresh: bool = False, start: dict | None = None) -> dict:
        t0, since = time.monotonic(), time.time()
        resumable, parent = (False, None) if fresh or not self.opts.reuse else self.unfinished_parent(cell.key)
        if resumable:
            self.say(f"[{cell.name}] resuming its unfinished pipeline")
            pipeline = self._pipeline(cell, resume=True, parent_run_id=parent, given=given, start=start)
            source = "resumed"
        else:
            pipeline = self._pipeline(cell, given=given, start=start)
            source = "trained"
        results = pipeline.run()
        summary = make_summary(self.name, cell, results, self.client, pipeline.parent_id, self.exp_id, source,
                               time.monotonic() - t0, since=since)
        self.index.add(self.study_dir / "runs" / f"{cell.name}-{cell.key}.json", summary)
        self.sources[cell.name] = source
        return summary

    def reused(self, cell: Cell) -> dict | None:
        """Steps 1 and 2 of the module docstring: the cell's finished summary or store run, or None
        (raises for a cell named by the FAIL_ENV test hook)."""
        patterns = [p for p in os.environ.get(FAIL_ENV, "").split(",") if p.strip()]
        if any(fnmatch.fnmatch(cell.name, p.strip()) for p in patterns):
            raise RuntimeError(f"injected failure ({FAIL_ENV})")
        if not self.opts.reuse:
            return None
        found = self.index.get(cell.key)
        if found is not None:
            self.sources[cell.name] = "results"
            return found
        pipeline = self._pipeline(cell)
        results = pipeline.finished_results()
        if results is None:
            return None
        summary = make_summary(self.name, cell, results, self.client, pipeline.parent_id, self.exp_id, "store", None)
        self.index.add(self.study_dir / "runs" / f"{cell.name}-{cell.key}.json", summary)
        self.sources[cell.name] = "store"
        return summary

    def _process(self, cell: Cell, by_name: dict[str, Cell]) -> dict:
        found = self.reused(cell)
        if found is not None:
            return found
        return self._train(cell, self.given_results(cell, by_name), fresh=not self.opts.reuse, start=self.start_result(cell, by_name))

    def record_failure(self, cell: Cell, error: Exception) -> None:
        """Records a cell that raised (one failing cell must not stop the others)."""
        self.summaries[cell.name] = None
        kind = "skipped" if isinstance(error, CellSkipped) else "failed"
        fault = is_operator_fault(error)  # a dead runner, MLflow gone...: one line
        line = fault_line(error) if fault else f"{type(error).__name__}: {str(error).splitlines()[0] if str(error) else ''}"
        self.failures[cell.name] = f"{kind}: {line}"
        self.say(f"[{cell.name}] {kind}: {line}")
        if kind == "failed" and not fault:
            self.say("".join(traceback.format_exception(error))[-3000:])

    def say_cell(self, cell: Cell) -> None:
        self.say(f"\n== study {self.name}: cell {self.cells.index(cell) + 1}/{len(self.cells)} {cell.name} ==")

    def run_cell(self, cell: Cell, by_name: dict[str, Cell]) -> None:
        """One cell: its summary, or its failure recorded (one failing cell must not stop the others)."""
        self.say_cell(cell)
        try:
            self.summaries[cell.name] = self._process(cell, by_name)
            self.say(f"[{cell.name}] {self.sources.get(cell.name)}")
        except KeyboardInterrupt:
            raise
        except Exception as error:
            self.record_failure(cell, error)

    # The study -----------------------------------------------------------------------------
    def run(self, report_only: bool = False) -> int:
        """Exit status: 0 all cells done, 1 some failed, 130 interrupted."""
        started, t0 = now(), time.monotonic()
        status = "finished"
        try:
            if not report_only:
                if self.opts.ray_address:
                    ray_cells.connect(self.opts.ray_address)  # a wrong address fails here, in seconds
                self._open_tracking()
                by_name = {c.name: c for c in self.cells}
                if self.opts.ray_address:
                    ray_cells.run_on_ray(self, by_name)
                for cell in self.cells if not self.opts.ray_address else []:
                    self.run_cell(cell, by_name)
                status = "failed" if self.failures else "finished"
        except KeyboardInterrupt as error:
            status = "interrupted"
            self.stop_code = exit_code(error)
        with shielded() if status == "interrupted" else contextlib.nullcontext():
            return self._close(status, started, t0, report_only)

    def _close(self, status: str, started: str, t0: float, report_only: bool, wall: float | None = None,
               rerun_hint: bool = True) -> int:
        """Records the invocation, writes the report, sets the study experiment's status tags; the exit status.

        `wall`: the invocation's time spent on this study (`run_grid`); None: all of it since `t0`.
        `rerun_hint`: whether a stop says how to continue (`run_grid` says it once, after its last study)."""
        wall = time.monotonic() - t0 if wall is None else wall
        if not report_only:
            self._record_invocation(started, wall, status)
        self._find_unreached(report_only)
        self._write_report(report_only)
        if self.client is not None and self.exp_id is not None:
            self._finish_tracking(status)
        done = sum(1 for v in self.summaries.values() if v is not None)
        trained = sum(1 for v in self.sources.values() if v in ("trained", "resumed"))
        self.say(f"\nstudy {self.name}: {done}/{len(self.cells)} cells done ({trained} trained now, "
                  f"{done - trained} reused), {len(self.failures)} failed or skipped, wall time {hms(wall)}; "
                  f"report: {self.study_dir / 'report.md'}")
        for name, error in self.failures.items():
            self.say(f"  {name}: {error}")
        if status == "interrupted":
            if rerun_hint:
                self.say(f"interrupted: rerun the same command to continue ({self.command} "
                          f"{shlex.join(self.argv or [])}); finished cells are reused, the interrupted one resumes")
            return self.stop_code
        return 1 if self.failures else 0

    def _find_unreached(self, report_only: bool) -> None:
        """Cells not reached (a stop, or not yet in a grid): their finished summary, as --report-only
        and a rerun would find it."""
        if report_only or self.opts.reuse:
            for cell in [c for c in self.cells if c.name not in self.summaries]:
                self.summaries[cell.name] = found = self.index.get(cell.key)
                if found is not None:
                    self.sources[cell.name] = "results"

    def write_interim_report(self) -> None:
        """The report as it stands mid-invocation (cells not reached yet as a rerun would find them),
        leaving this invocation's own record (what it trained and reused) untouched."""
        summaries, sources = dict(self.summaries), dict(self.sources)
        self._find_unreached(False)
        self._write_report(False)
        self.summaries, self.sources = summaries, sources

    def _record_invocation(self, started: str, wall: float, status: str) -> None:
        path = self.study_dir / "invocations.json"
        history = json.loads(path.read_text()) if path.exists() else []
        history.append(clean({
            "started": started, "wall_s": round(wall, 1), "status": status, "host": socket.gethostname(),
            "command": f"{self.command} {shlex.join(self.argv or [])}", "experiment": self.experiment,
            "experiment_id": self.exp_id,
            "trained": [n for n, s in self.sources.items() if s in ("trained", "resumed")],
            "reused": [n for n, s in self.sources.items() if s in ("results", "store")],
            "failed": self.failures, "options": {**self.opts.grid_dict(), "seeds": list(self.opts.seeds)},
        }))
        atomic_write_text(path, json.dumps(history, indent=1))

    def _write_report(self, report_only: bool) -> None:
        path = self.study_dir / "invocations.json"
        invocations = json.loads(path.read_text()) if path.exists() else []
        failures = dict(self.failures)
        if report_only and invocations:  # say why a cell is missing if its last attempt recorded it
            for name, error in invocations[-1].get("failed", {}).items():
                if self.summaries.get(name) is None:
                    failures[name] = error
        paths = {c.name: str(self.index.path(c.key)) for c in self.cells if self.index.path(c.key)}
        again = {c.name: other for c in self.cells if (self.summaries.get(c.name) or {}).get("study") == self.name
                 and (other := self.index.first_elsewhere(c.key, self.name))}
        ctx = StudyContext(self.name, self.cells, self.summaries, failures, self.opts, self.study_dir, invocations,
                           dict(self.sources), paths, again)
        self.study_dir.mkdir(parents=True, exist_ok=True)
        markdown, data = self.build_report(ctx)
        markdown += "\n" + runs_section(ctx)
        data = {"study": self.name, "generated_at": now(), "options": {**self.opts.grid_dict(),
                "seeds": list(self.opts.seeds)}, "failures": failures, "wall": wall_times(ctx),
                "cells": {c.name: {"key": c.key, "available": self.summaries.get(c.name) is not None,
                                   "labels": c.labels, "wall_s": (self.summaries.get(c.name) or {}).get("wall_s"),
                                   "trained_in": (self.summaries.get(c.name) or {}).get("study"),
                                   "trained_first_in": again.get(c.name),
                                   **({"provenance": provenance(s), "code": code_of(s)}
                                      if (s := self.summaries.get(c.name)) else {})}
                          for c in self.cells}, **data}
        atomic_write_text(self.study_dir / "report.md", markdown)
        atomic_write_text(self.study_dir / "report.json", json.dumps(clean(data), indent=1))

    def _finish_tracking(self, status: str) -> None:
        """The study's state as tags of its experiment (the report itself is in results/)."""
        done = sum(1 for v in self.summaries.values() if v is not None)
        tags = {"warp_het.study_status": {"finished": "FINISHED", "failed": "FAILED", "interrupted": "KILLED"}[status],
                "warp_het.cells_done": f"{done}/{len(self.cells)}", "warp_het.cells_failed": str(len(self.failures)),
                "warp_het.report": str(self.study_dir.resolve() / "report.md")}
        for k, v in tags.items():
            self.client.set_experiment_tag(self.exp_id, k, v)


def run_grid(studies: list[Study], groups: list[list[tuple[str, Cell]]], after_group=lambda: None,
             report_only: bool = False) -> int:
    """Several studies' cells in one order (`groups` of (owning study, cell), e.g.
    `warp_het.studies.grid.grid_order`), each cell run by every study that has its key, the owner
    first: the others then reuse its summary, as a later study command would. After each group
    every study's report is written from what has finished and `after_group()` is called, so a stop
    loses at most the group in flight; at the end (or a stop) each study closes as `Study.run` does,
    its invocation's wall time being the time spent on its own cells. Exit status as `Study.run`'s:
    the stop's, else 1 if a cell of any study failed, else 0."""
    keyed = {study.name: {c.key: c for c in study.cells} for study in studies}
    by_name = {study.name: {c.name: c for c in study.cells} for study in studies}
    busy = {study.name: 0.0 for study in studies}
    named = {study.name: study for study in studies}
    started, t0 = now(), time.monotonic()
    stop = None
    try:
        if not report_only:
            for study in studies:
                study._open_tracking()
            for g, group in enumerate(groups):
                studies[0].say(f"\n=== grid: group {g + 1}/{len(groups)}, {len(group)} runs from {group[0][1].name} ===")
                for owner, cell in group:
                    for study in [s for s in studies if cell.key in keyed[s.name]]:
                        t = time.monotonic()
                        try:
                            _grid_cell(study, keyed[study.name][cell.key], by_name[study.name], named[owner], cell)
                        finally:
                            busy[study.name] += time.monotonic() - t
                for study in studies:
                    study.write_interim_report()
                after_group()
    except KeyboardInterrupt as error:
        stop = exit_code(error)
    with shielded() if stop is not None else contextlib.nullcontext():
        codes = []
        for i, study in enumerate(studies):
            study.stop_code = stop or study.stop_code
            status = "interrupted" if stop is not None else "failed" if study.failures else "finished"
            codes.append(study._close(status, started, t0, report_only, wall=busy[study.name],
                                      rerun_hint=i == len(studies) - 1))
        after_group()
    return stop if stop is not None else max(codes)


def _grid_cell(study: Study, cell: Cell, by_name: dict[str, Cell], owner: Study, owner_cell: Cell) -> None:
    """`cell` in `study` (`Study.run_cell`). When another study, `owner`, has just run the same key
    (`owner_cell`): its failure is this cell's (not tried twice), a summary it wrote is made visible
    to this study's index (which then reuses it as a later study command would), and with
    --no-reuse its fresh result is taken as it is (not trained twice)."""
    if owner is not study:
        theirs = owner.summaries.get(owner_cell.name)
        if theirs is None:
            study.say_cell(cell)
            study.record_failure(cell, CellSkipped(f"{owner.name} has no result for it"))
            return
        if owner.sources.get(owner_cell.name) in ("trained", "resumed", "store"):
            study.index = SummaryIndex(study.opts.study_root, study=study.name)
        if not study.opts.reuse:
            study.summaries[cell.name], study.sources[cell.name] = theirs, "results"
            return
    study.run_cell(cell, by_name)


def study_parser(name: str, description: str, own_flag: tuple[str, str, str] | None = None,
                 default_types: str = "2,3") -> argparse.ArgumentParser:
    """The parser of `python -m pipelines.<name>`: the study's own flag (flag, default, help), then the shared ones."""
    p = options.new_parser(f"pipelines.{name}", description)
    if own_flag is not None:
        flag, default, help = own_flag
        p.add_argument(flag, default=default, help=help)
    add_study_args(p, default_types=default_types)
    return p


def study_cli(name: str, build_parser, plan, argv: list[str] | None = None, out=sys.stdout) -> int:
    """A study's command line: parse `argv`, `plan(opts, args)` -> (cells, report builder), run it.

    Bad input is a usage error (exit 2), as is a tracking server that does not answer (checked
    before any cell trains); stop signals act as Ctrl-C; otherwise `Study.run`'s exit status."""
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    args = parser.parse_args(argv)
    opts = options.parse_or_exit(parser, lambda: options_from_args(args))
    cells, build_report = options.parse_or_exit(parser, lambda: plan(opts, args))
    study = Study(name, cells, opts, build_report, argv=argv, out=out)
    with StopSignals() as stops:
        try:
            code = study.run(report_only=args.report_only)
        except KeyboardInterrupt as error:
            return exit_code(error)
        except (TrackingUnreachable, RayUnreachable) as error:  # they name the field: say the flag
            print(f"{study.command}: error: {options.flag_message(parser, str(error))}", file=sys.stderr, flush=True)
            return 2
        stops.finished()
    return code
