"""Curriculum stages (paper Section III.B, Algorithm 2) and their evaluation (Tables V-VI).

A stage is a task mode (`het`, `seq`, `col`) with a step budget and the stage whose final
weights it starts from (`None`: from scratch). The observation width is the same in every mode,
so seq and col fine-tune the het policy with no change of architecture.

The evaluation itself is `warp_het.training.evaluation.evaluate_policy`;
`evaluation_table` turns its per-arena counters into the paper's rows (the one aggregation of
`warp_het.rl.metrics`): right and wrong interactions per task type, interaction delay, waiting
per robot type, task completion, full completions and cumulative reward, per arena per 1000
steps (mean and std over arenas).
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass

import numpy as np

from warp_het.training.evaluation import EVAL_STEPS
from warp_het.rl.metrics import metric_rows, right_wrong_ratio
from warp_het.sim import presets
from warp_het.sim.config import MODES, ArenaConfig

__all__ = ["EVAL_STEPS", "INIT_MODES", "STAGES", "StageSpec",
           "evaluation_table", "paper_steps", "parse_stages", "plan", "stage_config", "table_json",
           "table_markdown"]

STAGES = MODES  # a stage is trained in the task mode of its name
INIT_MODES = ("het", "chain", "scratch")
# The paper's budgets (Section V): 2-type het 10M, 3-type het 20M, then +10M for seq and col.
_PAPER_HET_STEPS = {1: 10_000_000, 2: 10_000_000, 3: 20_000_000}
_PAPER_FINE_TUNE_STEPS = 10_000_000


@dataclass(frozen=True)
class StageSpec:
    """One stage of a pipeline."""

    name: str
    """Task mode: `het`, `seq` or `col`."""
    steps: int
    """Training budget in agent-steps (robots x steps, as the paper counts)."""
    init_from: str | None
    """Stage whose final weights this one starts from; None trains from scratch."""

    def to_dict(self) -> dict:
        return asdict(self)


def paper_steps(types: int, stage: str) -> int:
    """The paper's step budget of `stage` for `types` robot types."""
    if stage == "het":
        return _PAPER_HET_STEPS.get(types, 20_000_000)
    return _PAPER_FINE_TUNE_STEPS


def parse_stages(text: str) -> tuple[str, ...]:
    """`"het,seq,col"` -> ("het", "seq", "col"); any subset of STAGES in their order."""
    names = tuple(s.strip() for s in text.split(",") if s.strip())
    unknown = [s for s in names if s not in STAGES]
    if not names or unknown:
        raise ValueError(f"stages: unknown stage(s) {unknown or [text]}; allowed: any of {','.join(STAGES)} in that order")
    if len(set(names)) != len(names) or list(names) != sorted(names, key=STAGES.index):
        raise ValueError(f"stages: {text!r} is out of order or repeats a stage; allowed: any of {','.join(STAGES)} in that order")
    return names


def plan(stages: tuple[str, ...], types: int, init_mode: str = "het", steps: dict[str, int] | None = None) -> list[StageSpec]:
    """The stage list of a pipeline.

    init_mode `het` (the paper's): every stage after het starts from het's final weights;
    `chain`: each stage starts from the one before it; `scratch`: every stage from scratch.
    """
    if init_mode not in INIT_MODES:
        raise ValueError(f"init_from must be one of {INIT_MODES}, got {init_mode!r}")
    steps = dict(steps or {})
    unknown = [s for s in steps if s not in stages]
    if unknown:
        raise ValueError(f"steps names stage(s) {unknown} that are not among the stages {','.join(stages)}")
    specs = []
    for i, name in enumerate(stages):
        if init_mode == "scratch" or i == 0:
            source = None
        elif init_mode == "het":
            source = "het" if "het" in stages else None
        else:
            source = stages[i - 1]
        budget = steps.get(name, paper_steps(types, name))
        if budget < 1:
            raise ValueError(f"steps {name}={budget}: a stage needs at least 1 agent-step")
        specs.append(StageSpec(name, int(budget), source))
    return specs


def stage_config(types: int, stage: str, encoding: str, world: str = presets.DEFAULT_WORLD,
                 **overrides) -> ArenaConfig:
    """The Table I arena of `types` types in the task mode of `stage`, in `world` (`presets.WORLDS`)."""
    return presets.world(world, types, mode=stage, encoding=encoding, **overrides)


# Evaluation tables ---------------------------------------------------------------------------
_TRAINING_ONLY = {"right_per_1000", "wrong_per_1000", "right_per_1000_decisions", "wrong_per_1000_decisions",
                  "right_per_1000_steps", "wrong_per_1000_steps"}  # totals over labels: curves, not table rows


def evaluation_table(metrics: dict[str, np.ndarray], config: ArenaConfig) -> dict:
    """The paper's metric rows (Tables V-VI) of an evaluation's per-arena counters: the rows of
    `warp_het.rl.metrics.metric_rows` (mean and std over arenas), waiting only in col.

    Returns {"mode", "types", "rows": [{"metric", "unit", "mean", "std"}...], "summary": {...}}
    where summary holds the headline numbers (cum_reward, task_completion, full_completions,
    right_wrong_ratio, wrong [all wrong interactions, per 1000 steps], arenas, steps_per_arena [physics steps]; with decision_period > 1 the
    headline rates are per 1000 decisions and decisions_per_arena is added).
    """
    names = config.type_names
    every = metric_rows(metrics, names, dt=config.dt, waiting=config.mode == "col")
    rows = [row for row in every if row.key not in _TRAINING_ONLY]
    means = {row.key: row.mean for row in rows}
    means["wrong_per_1000"] = next((r.mean for r in every if r.key == "wrong_per_1000"),
                                   next((r.mean for r in every if r.key == "wrong_per_1000_decisions"), math.nan))
    for key in ("cum_reward_per_1000", "task_completion_per_1000", "full_completions_per_1000"):
        means.setdefault(key, means.get(f"{key}_decisions"))  # decision_period > 1: per 1000 decisions
    steps = metrics["steps"]
    summary = {
        "cum_reward": means["cum_reward_per_1000"],
        "task_completion": means["task_completion_per_1000"],
        "full_completions": means["full_completions_per_1000"],
        "right_wrong_ratio": right_wrong_ratio(metrics),
        "wrong": means["wrong_per_1000"],
        "arenas": int(len(steps)),
        "steps_per_arena": int(steps.max()) if len(steps) else 0,
    }
    decisions = metrics.get("decisions")
    if decisions is not None and not np.array_equal(decisions, steps):  # decision_period > 1
        summary["decisions_per_arena"] = int(decisions.max()) if len(decisions) else 0
    return {"mode": config.mode, "types": list(names),
            "rows": [{"metric": r.metric, "unit": r.unit, "mean": r.mean, "std": r.std} for r in rows],
            "summary": summary}


def table_markdown(table: dict, title: str | None = None) -> str:
    """The evaluation table as GitHub markdown."""
    lines = [f"### {title}", ""] if title else []
    lines += ["| metric | mean | std | unit |", "| --- | ---: | ---: | --- |"]
    for row in table["rows"]:
        mean = "n/a" if not math.isfinite(row["mean"]) else f"{row['mean']:.1f}"
        std = "n/a" if not math.isfinite(row["std"]) else f"{row['std']:.1f}"
        lines.append(f"| {row['metric']} | {mean} | {std} | {row['unit']} |")
    s = table["summary"]
    clock = f"{s['steps_per_arena']} steps" if "decisions_per_arena" not in s else \
        f"{s['steps_per_arena']} physics steps ({s['decisions_per_arena']} decisions)"
    lines += ["", f"{s['arenas']} arenas x {clock}; right/wrong = {s['right_wrong_ratio']:.2f}."]
    return "\n".join(lines)


def table_json(table: dict) -> str:
    """The table as JSON, non-finite numbers as null (strict JSON), nested tables (`also`) too."""
    def clean(value):
        if isinstance(value, dict):
            return {k: clean(v) for k, v in value.items()}
        if isinstance(value, (list, tuple)):
            return [clean(v) for v in value]
        if isinstance(value, float) and not math.isfinite(value):
            return None
        return value

    return json.dumps(clean(table), indent=2)
