"""The one aggregation of arena counters into the paper's per-1000-step rows (Tables V-VI).

`ArenaBatch.metrics()` gives counters per arena; `metric_rows` turns them into rows, each with
a mean and a std over arenas. Training metrics (`summarize_metrics`, one value per row, logged
per iteration) and evaluation tables (`warp_het.curriculum.stages.evaluation_table`) are both
this function, so a number means the same in a training curve and in a table:

- rates (right / wrong per label, task completion, full completions, cumulative reward) are
  counts per arena per 1000 steps, averaged over arenas;
- interaction delay and waiting are means over all completions (engagements) of all arenas,
  i.e. weighted by count — an arena with one completion does not weigh as much as one with a
  hundred; their std is over the per-arena means;
- right/wrong is total right over total wrong.

Decision periods (`ArenaConfig.decision_period` k): the counters carry `steps` (physics steps)
and `decisions` (= steps / k). With k = 1 the two are equal and the rows are today's, keyed
`..._per_1000` in unit "per 1000 steps" (a step is a decision). With k > 1 every rate is given
twice, labelled: `..._per_1000_decisions` ("per 1000 decisions") and `..._per_1000_steps`
("per 1000 physics steps"), k times apart; `summarize_metrics` also keeps the totals' plain
keys (`cum_reward_per_1000`, ...) as their per-decision rates, since budgets and curves count
decisions. Delays and waiting are always in physics steps (unit "physics steps" when k > 1)
and, with `dt`, in seconds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

PER_1000 = "per 1000 steps"
PER_1000_DECISIONS = "per 1000 decisions"
PER_1000_PHYSICS_STEPS = "per 1000 physics steps"
# The totals whose plain keys summarize_metrics keeps (per decision) when k > 1.
TOTAL_KEYS = ("task_completion_per_1000", "full_completions_per_1000", "cum_reward_per_1000", "right_per_1000",
              "wrong_per_1000")


@dataclass(frozen=True)
class MetricRow:
    """One row: `key` names it in MLflow and training metrics, `metric` in tables."""

    key: str
    metric: str
    unit: str
    mean: float
    std: float


def _std(values: np.ndarray) -> float:
    finite = values[np.isfinite(values)]
    return float(finite.std(ddof=1)) if finite.size > 1 else math.nan


def _rate_row(key: str, metric: str, counts: np.ndarray, scale: np.ndarray, unit: str = PER_1000) -> MetricRow:
    values = counts.astype(np.float64) * scale
    return MetricRow(key, metric, unit, float(values.mean()) if values.size else math.nan, _std(values))


def _clocks(per_arena: dict[str, np.ndarray]) -> list[tuple[str, str, np.ndarray]]:
    """(key suffix, unit, 1000 / count per arena) of each clock the rates are given in: one
    unlabelled clock when decisions are physics steps (k = 1, or no `decisions` counter), else
    decisions and physics steps, labelled."""
    steps = np.asarray(per_arena["steps"], np.float64)
    decisions = per_arena.get("decisions")
    if decisions is None or np.array_equal(np.asarray(decisions, np.float64), steps):
        return [("", PER_1000, 1000.0 / np.maximum(steps, 1.0))]
    decisions = np.asarray(decisions, np.float64)
    return [("_decisions", PER_1000_DECISIONS, 1000.0 / np.maximum(decisions, 1.0)),
            ("_steps", PER_1000_PHYSICS_STEPS, 1000.0 / np.maximum(steps, 1.0))]


def _rate_rows(key: str, metric: str, counts: np.ndarray, clocks, label: str = "") -> list[MetricRow]:
    """`key` + clock suffix (+ `_label`) for each clock."""
    tail = f"_{label}" if label else ""
    return [_rate_row(f"{key}{suffix}{tail}", metric, counts, scale, unit) for suffix, unit, scale in clocks]


def _pooled_row(key: str, metric: str, unit: str, per_arena_mean: np.ndarray, counts: np.ndarray,
                 factor: float = 1.0) -> MetricRow:
    """Mean over all events of all arenas (the per-arena means weighted by their counts)."""
    total = counts.sum()
    sums = np.where(counts > 0, np.nan_to_num(per_arena_mean) * counts, 0.0).sum()
    mean = float(sums / total) * factor if total else math.nan
    return MetricRow(key, metric, unit, mean, _std(per_arena_mean * factor))


def metric_rows(per_arena: dict[str, np.ndarray], type_names: tuple[str, ...], dt: float | None = None,
                waiting: bool = True) -> list[MetricRow]:
    """The rows of per-arena counters (`ArenaBatch.metrics`, arenas concatenated).

    Row order is the paper's table order: right per label, wrong per label, interaction delay
    per label (and in seconds when `dt` is given), waiting per type (when `waiting`), task
    completion, full completions, cumulative reward; then right and wrong over all labels.
    Rates are per 1000 steps (k = 1) or, when `decisions` differ from `steps`, each rate per
    1000 decisions then per 1000 physics steps (see the module docstring for the keys).
    """
    clocks = _clocks(per_arena)
    labelled = len(clocks) > 1
    step_unit = "physics steps" if labelled else "steps"
    right, wrong = np.asarray(per_arena["right"]), np.asarray(per_arena["wrong"])
    rows = [row for i, n in enumerate(type_names) for row in _rate_rows("right_per_1000", f"right {n}", right[:, i],
                                                                       clocks, n)]
    rows += [row for i, n in enumerate(type_names) for row in _rate_rows("wrong_per_1000", f"wrong {n}", wrong[:, i],
                                                                        clocks, n)]
    delay, delay_count = per_arena["interaction_delay"], per_arena["interaction_count"]
    for i, n in enumerate(type_names):
        rows.append(_pooled_row(f"interaction_delay_{n}", f"interaction delay {n}", step_unit,
                                 delay[:, i], delay_count[:, i]))
        if dt is not None:
            rows.append(_pooled_row(f"interaction_delay_{n}_s", f"interaction delay {n} (s)", "s",
                                     delay[:, i], delay_count[:, i], dt))
    if waiting:
        rows += [_pooled_row(f"waiting_{n}", f"waiting {n}", f"{step_unit} per engagement",
                              per_arena["waiting"][:, i], per_arena["waiting_count"][:, i])
                 for i, n in enumerate(type_names)]
    rows += _rate_rows("task_completion_per_1000", "task completion", per_arena["task_completion"], clocks)
    rows += _rate_rows("full_completions_per_1000", "full completions", per_arena["full_completions"], clocks)
    rows += _rate_rows("cum_reward_per_1000", "cumulative reward", per_arena["cum_reward"], clocks)
    rows += _rate_rows("right_per_1000", "right", right.sum(1), clocks)
    rows += _rate_rows("wrong_per_1000", "wrong", wrong.sum(1), clocks)
    return rows


def right_wrong_ratio(per_arena: dict[str, np.ndarray]) -> float:
    """Total right over total wrong interactions (inf when nothing was wrong)."""
    total_wrong = int(np.asarray(per_arena["wrong"]).sum())
    return float(np.asarray(per_arena["right"]).sum() / total_wrong) if total_wrong else math.inf


def summarize_metrics(per_arena: dict[str, np.ndarray], type_names: tuple[str, ...]) -> dict[str, float]:
    """Training metrics: the mean of every row of `metric_rows`, keyed by row key, plus
    `right_wrong_ratio`; with decision_period > 1 also the totals' plain keys (TOTAL_KEYS), per
    1000 decisions."""
    out = {row.key: row.mean for row in metric_rows(per_arena, type_names)}
    for key in TOTAL_KEYS:
        if key not in out:
            out[key] = out[f"{key}_decisions"]
    out["right_wrong_ratio"] = right_wrong_ratio(per_arena)
    return out
