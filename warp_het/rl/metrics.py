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
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

PER_1000 = "per 1000 steps"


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


def _rate_row(key: str, metric: str, counts: np.ndarray, scale: np.ndarray) -> MetricRow:
    values = counts.astype(np.float64) * scale
    return MetricRow(key, metric, PER_1000, float(values.mean()) if values.size else math.nan, _std(values))


def _pooled_rows(key: str, metric: str, unit: str, per_arena_mean: np.ndarray, counts: np.ndarray,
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
    """
    steps = np.maximum(np.asarray(per_arena["steps"], np.float64), 1.0)
    scale = 1000.0 / steps
    right, wrong = np.asarray(per_arena["right"]), np.asarray(per_arena["wrong"])
    rows = [_rate_row(f"right_per_1000_{n}", f"right {n}", right[:, i], scale) for i, n in enumerate(type_names)]
    rows += [_rate_row(f"wrong_per_1000_{n}", f"wrong {n}", wrong[:, i], scale) for i, n in enumerate(type_names)]
    delay, delay_count = per_arena["interaction_delay"], per_arena["interaction_count"]
    for i, n in enumerate(type_names):
        rows.append(_pooled_rows(f"interaction_delay_{n}", f"interaction delay {n}", "steps",
                                 delay[:, i], delay_count[:, i]))
        if dt is not None:
            rows.append(_pooled_rows(f"interaction_delay_{n}_s", f"interaction delay {n} (s)", "s",
                                     delay[:, i], delay_count[:, i], dt))
    if waiting:
        rows += [_pooled_rows(f"waiting_{n}", f"waiting {n}", "steps per engagement",
                              per_arena["waiting"][:, i], per_arena["waiting_count"][:, i])
                 for i, n in enumerate(type_names)]
    rows += [
        _rate_row("task_completion_per_1000", "task completion", per_arena["task_completion"], scale),
        _rate_row("full_completions_per_1000", "full completions", per_arena["full_completions"], scale),
        _rate_row("cum_reward_per_1000", "cumulative reward", per_arena["cum_reward"], scale),
        _rate_row("right_per_1000", "right", right.sum(1), scale),
        _rate_row("wrong_per_1000", "wrong", wrong.sum(1), scale),
    ]
    return rows


def right_wrong_ratio(per_arena: dict[str, np.ndarray]) -> float:
    """Total right over total wrong interactions (inf when nothing was wrong)."""
    total_wrong = int(np.asarray(per_arena["wrong"]).sum())
    return float(np.asarray(per_arena["right"]).sum() / total_wrong) if total_wrong else math.inf


def summarize_metrics(per_arena: dict[str, np.ndarray], type_names: tuple[str, ...]) -> dict[str, float]:
    """Training metrics: the mean of every row of `metric_rows`, keyed by row key, plus
    `right_wrong_ratio`."""
    out = {row.key: row.mean for row in metric_rows(per_arena, type_names)}
    out["right_wrong_ratio"] = right_wrong_ratio(per_arena)
    return out
