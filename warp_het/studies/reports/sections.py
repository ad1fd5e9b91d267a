"""The sections every study report has: the header (title, set-up, the quantities' definitions) and the
runs section (failed or missing runs, the run list, compute wall time and where the runs were trained)."""

from __future__ import annotations

import os
from collections import Counter
from pathlib import Path

import numpy as np

from warp_het.sim.presets import DEFAULT_WORLD
from warp_het.studies.context import StudyContext
from warp_het.studies.paper_numbers import DEFINITIONS
from warp_het.studies.reports.markdown import hms
from warp_het.studies.summaries import describe_provenance, provenance


def header(ctx: StudyContext, title: str, what: str) -> list[str]:
    o = ctx.options
    done = sum(1 for c in ctx.cells if ctx.summaries.get(c.name) is not None)
    world = "" if o.world == DEFAULT_WORLD else (
        f" World `{o.world}` (`--world {o.world}`, README): rates are per 1000 decisions, delays and waiting "
        f"in physics steps converted to seconds.")
    return [f"# {title}", "", what, "",
            f"Seeds {', '.join(map(str, o.seeds))}; type setups {', '.join(map(str, o.types))}; budgets = the paper's × "
            f"{o.steps_scale:g}; preset `{o.preset}`; {done}/{len(ctx.cells)} runs available. Regenerate with "
            f"`--report-only` (from `runs/*.json` alone).{world}", "", DEFINITIONS, ""]


def wall_times(ctx: StudyContext) -> dict:
    """Compute time of the runs this study trained itself (adopted stages excluded), of the runs it
    shares with other studies, of the ones it trained again (`StudyContext.trained_again`), and of
    its invocations; `provenance`: the runs this study trained by (cpu, dtype, source) of
    `summaries.provenance`, most first."""
    own, shared, again, where = [], [], [], Counter()
    for c in ctx.cells:
        s = ctx.summaries.get(c.name)
        if s is not None and s.get("wall_s"):
            mine = s.get("study") == ctx.name
            (again if mine and c.name in ctx.trained_again else own if mine else shared).append(s["wall_s"])
            if mine:
                p = provenance(s)
                where[p["cpu"], p["dtype"], p["source"]] += 1
    return {"cells_wall_s": float(sum(own)) if own else None, "cells_with_wall": len(own),
            "shared_wall_s": float(sum(shared)) if shared else None, "shared_cells": len(shared),
            "again_wall_s": float(sum(again)) if again else None, "again_cells": len(again),
            "invocations_wall_s": float(sum(i.get("wall_s") or 0 for i in ctx.invocations)),
            "invocations": len(ctx.invocations),
            "provenance": [{"cpu": cpu, "dtype": dtype, "source": source, "runs": n} for (cpu, dtype, source), n
                           in sorted(where.items(), key=lambda kv: (-kv[1], str(kv[0])))]}


def all_seeds_wall_s(report: dict) -> float | None:
    """With --seeds-for cutting some type setups' seeds: the compute this study's own runs would take
    at every seed of `options.seeds`, as the median measured wall time of each kind of run (cell
    labels but the seed; runs trained again excluded) x the seeds; None when no seeds were cut or
    nothing was measured."""
    if not report["options"].get("seeds_for"):
        return None
    kinds: dict[tuple, list[float]] = {}
    for cell in report["cells"].values():
        if cell.get("wall_s") and cell.get("trained_in") == report["study"] and not cell.get("trained_first_in"):
            kind = tuple(sorted((k, str(v)) for k, v in cell["labels"].items() if k != "seed"))
            kinds.setdefault(kind, []).append(float(cell["wall_s"]))
    if not kinds:
        return None
    return float(sum(np.median(walls) for walls in kinds.values()) * len(report["options"]["seeds"]))


def provenance_sentence(counts: list[dict]) -> str:
    """" Runs this study trained, by CPU and matmul dtype: ..." from `wall_times(ctx)["provenance"]`
    ("" without runs)."""
    if not counts:
        return ""
    text = " Runs this study trained, by CPU and matmul dtype: " + ", ".join(
        f"{describe_provenance(c['cpu'], c['dtype'], c['source'])} {c['runs']}" for c in counts)
    if len(counts) > 1:
        text += " (wall times on different CPUs or dtypes do not compare)"
    if any(c["source"] != "recorded" for c in counts):
        text += ("; runs summarised before provenance was recorded: inferred from their throughput or recorded "
                 "CPU where that supports it, else unknown (`warp_het.studies.summaries.provenance`)")
    return text + "."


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
              f"Compute wall time of the {w['cells_with_wall']} runs this study trained: **{hms(w['cells_wall_s'])}**"
              f" (plus {w['shared_cells']} runs shared with other studies, {hms(w['shared_wall_s'])}, counted there; "
              f"adopted stages are counted where they were trained)"
              + (f"; {w['again_cells']} run(s) trained here again, which another study had trained first (a fresh "
                 f"machine lacked their checkpoints), {hms(w['again_wall_s'])}, not counted above" if w["again_cells"] else "")
              + f"; {w['invocations']} invocation(s) of this "
              f"command took {hms(w['invocations_wall_s'])} in total (reused runs take seconds; an invocation killed "
              f"outright is not recorded). A resumed run's wall time is its last attempt plus the training "
              f"iterations of the attempts before it."
              + provenance_sentence(w["provenance"]), "",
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
        if cell.name in ctx.trained_again:
            source += f", again (first trained in {ctx.trained_again[cell.name]})"
        rel = os.path.relpath(ctx.summary_paths.get(cell.name, ""), ctx.study_dir) if ctx.summary_paths.get(cell.name) else ""
        lines.append(f"| {cell.name} | {source} | `{(s.get('pipeline_run_id') or '')[:8]}` | {stages} | {steps:,} | "
                     f"{hms(s.get('wall_s'))} | [{Path(rel).name}]({rel}) |")
    return "\n".join(lines) + "\n"
