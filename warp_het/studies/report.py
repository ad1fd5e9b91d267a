"""Report helpers every study uses: the runs section, stage values, group statistics and tests, formatting, plots."""

from __future__ import annotations

import math
import os
from collections import Counter
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from scipy import stats as sps

from warp_het.files import atomic_path
from warp_het.studies import stats
from warp_het.studies.summaries import describe_provenance, provenance

if TYPE_CHECKING:
    from warp_het.studies.context import StudyContext

def hms(seconds: float | None) -> str:
    """h:mm:ss, or n/a."""
    if seconds is None or not math.isfinite(seconds):
        return "n/a"
    seconds = int(round(seconds))
    return f"{seconds // 3600}:{seconds // 60 % 60:02d}:{seconds % 60:02d}"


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
    """`stats.paired_t_test` of a vs b on the pairs where both exist; None with fewer than 2 pairs."""
    pairs = [(x, y) for x, y in zip(a, b) if x is not None and y is not None]
    if len(pairs) < 2:
        return None
    x, y = np.array(pairs).T
    return stats.paired_t_test(x, y)


def fmt(value, spec: str = ".1f") -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "–"
    return format(value, spec)


def fmt_p(p) -> str:
    if p is None or not math.isfinite(p):
        return "–"
    return f"{p:.2e}" if p < 1e-3 else f"{p:.4f}"


def fmt_steps(value: float | None) -> str:
    """Agent-steps in millions ("2.46M"), "never" for an infinite or NaN count, "–" for None."""
    if value is None:
        return "–"
    return f"{value / 1e6:.2f}M" if math.isfinite(value) else "never"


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


def legend(ax, fontsize: int = 8) -> None:
    """A legend when the axes has labelled artists (a study with one seed has no band to label)."""
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=fontsize)


def new_figure(ncols: int, width: float = 4.2, height: float = 3.4):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, ncols, figsize=(width * ncols, height), squeeze=False)
    return fig, axes[0]


def save_figure(fig, path: Path) -> str:
    import matplotlib.pyplot as plt

    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=90, format="png")
    plt.close(fig)
    return path.name

