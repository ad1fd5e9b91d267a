"""Parts the paper's study reports share: the quantities compared, per-seed values, best runs, table cells."""

from __future__ import annotations

import math

from warp_het.sim.presets import DEFAULT_WORLD
from warp_het.studies.cell import Cell
from warp_het.studies.context import StudyContext
from warp_het.studies.paper_numbers import DEFINITIONS
from warp_het.studies import stats
from warp_het.studies.report import curve_arrays, fmt, fmt_p, stage_value

PRIMARY = "eval:cum_reward"


SECONDARY = "train:cum_reward_per_1000"


ALPHA = 0.05


def values_of(ctx: StudyContext, stage: str, metric: str, **labels) -> list[float | None]:
    """Per-seed values (in seed order, None where missing) of the cells matching `labels`."""
    out = []
    for seed in ctx.options.seeds:
        cell = next((c for c in ctx.cells if c.labels.get("seed") == seed and c.labels.get("stage") == stage
                     and all(c.labels.get(k) == v for k, v in labels.items())
                     and ("arm" in labels or "arm" not in c.labels)), None)
        out.append(stage_value(ctx.summaries.get(cell.name), stage, metric) if cell else None)
    return out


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


def speed_test(a: list[float | None], b: list[float | None]) -> dict | None:
    """`stats.rank_test` of steps-to-threshold a vs b on the values present (None if < 2 a side)."""
    a, b = [v for v in a if v is not None], [v for v in b if v is not None]
    return stats.rank_test(a, b) if len(a) >= 2 and len(b) >= 2 else None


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


def wrong_share(right: list, wrong: list) -> list:
    """Per seed: wrong / (right + wrong) interactions of an evaluation; "never" where a seed made no
    interaction at all (no specialization shown: it ranks last in a rank test); None where missing."""
    out = []
    for r, w in zip(right, wrong):
        out.append(None if r is None or w is None else (w / (r + w) if r + w > 0 else "never"))
    return out


def cells_of(ctx: StudyContext, stage: str, **labels) -> list[Cell]:
    return [c for c in ctx.cells if c.labels.get("stage") == stage and all(c.labels.get(k) == v for k, v in labels.items())
            and ("arm" in labels or "arm" not in c.labels)]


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


def row_cells(row: dict, keys: tuple[str, ...], paper: bool = False) -> str:
    def one(v):
        if paper and v is not None and abs(v * 10 - round(v * 10)) > 1e-6:
            return fmt(v, ".2f")  # keep the paper's two decimals (e.g. 2.18, 50.57)
        return fmt(v)
    return " | ".join(one(row.get(k)) for k in keys)


def stats_cell(g: dict, spec: str = ".1f") -> str:
    if not g.get("n"):
        return "–"
    if g["n"] < 2:
        return f"{fmt(g['mean'], spec)} (n=1)"
    return f"{fmt(g['mean'], spec)} ± {fmt(g['std'], spec)}"


def significance(test: dict | None, better: bool = True) -> str:
    if test is None:
        return "n/a (needs ≥ 2 seeds each)"
    sig = test["welch_p"] is not None and math.isfinite(test["welch_p"]) and test["welch_p"] < ALPHA
    direction = test["mean_diff"] > 0 if better else test["mean_diff"] < 0
    return "yes" if sig and direction else "no"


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


def img(name: str, alt: str) -> str:
    return f"![{alt}]({name})"


SETTING = {"het": "Heterogeneous", "seq": "Sequential", "col": "Collaborative"}


def tp(r: dict | None, kind: str) -> str:
    return f"{fmt(r[kind + '_t'], '.2f')} / {fmt_p(r[kind + '_p'])}" if r else "–"

