"""Statistics of a group of per-seed values and the tests between two groups the reports print
(`warp_het.studies.stats` underneath), and the one significance level of the reports and the claims."""

from __future__ import annotations

import math

import numpy as np

from warp_het.studies import stats


ALPHA = 0.05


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


def speed_test(a: list[float | None], b: list[float | None]) -> dict | None:
    """`stats.rank_test` of steps-to-threshold a vs b on the values present (None if < 2 a side)."""
    a, b = [v for v in a if v is not None], [v for v in b if v is not None]
    return stats.rank_test(a, b) if len(a) >= 2 and len(b) >= 2 else None


def significance(test: dict | None, better: bool = True) -> str:
    if test is None:
        return "n/a (needs ≥ 2 seeds each)"
    sig = test["welch_p"] is not None and math.isfinite(test["welch_p"]) and test["welch_p"] < ALPHA
    direction = test["mean_diff"] > 0 if better else test["mean_diff"] < 0
    return "yes" if sig and direction else "no"
