"""The numbers the reports read out of the cells' summaries: the quantities compared (`PRIMARY`,
`SECONDARY`), a stage's headline value, per-seed values of matching cells, learning speed from the
training curves, the evaluations in other modes, best runs and the arena a comparison ran in."""

from __future__ import annotations

import math

import numpy as np

from warp_het.studies import stats
from warp_het.studies.cell import Cell
from warp_het.studies.context import StudyContext


PRIMARY = "eval:cum_reward"


SECONDARY = "train:cum_reward_per_1000"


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


def also_value(summary: dict | None, stage: str, who: str, mode: str, key: str) -> float | None:
    """A headline number of the evaluation of `stage`'s final policy (`who` "policy") or of the
    random policy (`who` "random") in `mode` (`PipelineSettings.also_evaluate_in`)."""
    if summary is None or stage not in summary.get("stages", {}):
        return None
    v = summary["stages"][stage].get("also", {}).get(who, {}).get(mode, {}).get("summary", {}).get(key)
    return float(v) if isinstance(v, (int, float)) and np.isfinite(v) else None


def cells_of(ctx: StudyContext, stage: str, **labels) -> list[Cell]:
    return [c for c in ctx.cells if c.labels.get("stage") == stage and all(c.labels.get(k) == v for k, v in labels.items())
            and ("arm" in labels or "arm" not in c.labels)]


def values_of(ctx: StudyContext, stage: str, metric: str, **labels) -> list[float | None]:
    """Per-seed values (in seed order, None where missing) of the cells matching `labels`."""
    out = []
    for seed in ctx.options.seeds:
        cell = next((c for c in ctx.cells if c.labels.get("seed") == seed and c.labels.get("stage") == stage
                     and all(c.labels.get(k) == v for k, v in labels.items())
                     and ("arm" in labels or "arm" not in c.labels)), None)
        out.append(stage_value(ctx.summaries.get(cell.name), stage, metric) if cell else None)
    return out


def curve_arrays(summary: dict | None, stage: str, key: str = "cum_reward_per_1000",
                 offset: float = 0.0) -> tuple[np.ndarray, np.ndarray] | None:
    if summary is None or stage not in summary["stages"]:
        return None
    pts = [p for p in summary["stages"][stage]["curve"] if p.get(key) is not None and p.get("agent_steps") is not None]
    if len(pts) < 1:
        return None
    x = np.array([p["agent_steps"] for p in pts], float) + offset
    return x, np.array([p[key] for p in pts], float)


def speed_values(ctx: StudyContext, stage: str, threshold: float | None,
                 **labels) -> tuple[list[float | None], list[float | None]]:
    """Per seed (as `values_of`): the training curve's mean over the stage's budget
    (`stats.curve_mean`: the area under the curve) and the agent-steps its trailing mean first
    reaches `threshold` (`stats.steps_to_reach`; inf: never; None: no threshold or no curve)."""
    means, reach = [], []
    for seed in ctx.options.seeds:
        cell = next((c for c in cells_of(ctx, stage, **labels) if c.labels.get("seed") == seed), None)
        summary = ctx.summaries.get(cell.name) if cell else None
        curve = curve_arrays(summary, stage)
        if curve is None or len(curve[0]) < 2:
            means.append(None)
            reach.append(None)
            continue
        budget = summary["stages"][stage]["steps"]
        means.append(stats.curve_mean(*curve, budget))
        reach.append(None if threshold is None else stats.steps_to_reach(*curve, threshold))
    return means, reach


def wrong_share(right: list, wrong: list) -> list:
    """Per seed: wrong / (right + wrong) interactions of an evaluation; "never" where a seed made no
    interaction at all (no specialization shown: it ranks last in a rank test); None where missing."""
    out = []
    for r, w in zip(right, wrong):
        out.append(None if r is None or w is None else (w / (r + w) if r + w > 0 else "never"))
    return out


def arena_facts(ctx: StudyContext, stage: str, **labels) -> dict | None:
    """What the arena of the matching cells' `stage` holds, read from their own settings
    (`PipelineSettings.arena_config`) and budget: robots, tasks, arena side and area, densities per
    100 m², budget. None without cells; ValueError when the cells differ in arena or budget."""
    found = {(cfg.robots_per_type, cfg.tasks_per_label, float(cfg.arena_size),
              int(next(s.steps for s in c.settings.plan() if s.name == stage)))
             for c in cells_of(ctx, stage, **labels) for cfg in [c.settings.arena_config(stage)]}
    if not found:
        return None
    if len(found) > 1:
        raise ValueError(f"the cells {labels} differ in arena or budget ({sorted(found)}); a comparison needs one")
    robots, tasks, side, budget = found.pop()
    area = side * side
    return {"robots": sum(robots), "robots_per_type": list(robots), "tasks": sum(tasks),
            "tasks_per_label": list(tasks), "arena_side_m": side, "arena_area_m2": area,
            "robots_per_100m2": 100.0 * sum(robots) / area, "tasks_per_100m2": 100.0 * sum(tasks) / area,
            "budget": budget}


SELECT_BY = SECONDARY
"""The best run of Tables V-VI is the seed with the highest training-curve end, as the paper
picks it; its evaluation (fresh arenas of the evaluation seed, never trained on) is then
reported: the table's numbers never choose the run they come from."""


def best_run(ctx: StudyContext, cells: list[Cell], stage: str) -> tuple[Cell, dict] | None:
    """The cell of `cells` with the highest `SELECT_BY` value of `stage`, and its summary."""
    scored = [(stage_value(ctx.summaries.get(c.name), stage, SELECT_BY), c) for c in cells]
    scored = [(v, c) for v, c in scored if v is not None]
    if not scored:
        return None
    _, cell = max(scored, key=lambda vc: vc[0])
    return cell, ctx.summaries[cell.name]


def het_end(summary: dict) -> float:
    """Agent-steps het actually trained (its last iteration may overshoot the budget): where the
    fine-tuning curves start in the plots."""
    het = summary["stages"]["het"]
    return float(het["curve"][-1]["agent_steps"]) if het.get("curve") else float(het["steps"])


def our_row(summary: dict, stage: str) -> dict:
    """A best run's evaluation in the paper's row keys (delay and waiting in seconds)."""
    st = summary["stages"][stage]
    rows: dict = {}
    for r in st["rows"]:  # with decision_period > 1 a rate has two rows: keep the first, per 1000 decisions
        rows.setdefault(r["metric"], r["mean"])
    dt = st.get("dt") or 0.1
    out = {}
    for letter in "ABC":
        out[f"right {letter}"] = rows.get(f"right {letter}")
        out[f"wrong {letter}"] = rows.get(f"wrong {letter}")
        out[f"delay {letter}"] = rows.get(f"interaction delay {letter} (s)")
        w = rows.get(f"waiting {letter}")
        out[f"waiting {letter}"] = w * dt if w is not None else None
    out["task completion"] = rows.get("task completion")
    out["cumulative reward"] = rows.get("cumulative reward")
    return out
