"""Statistics of training runs: the paper's (Tables III–IV) through scipy, plus IQM and the stratified bootstrap.

The paper reports, over 7 seeds per configuration, mean, standard deviation and t-based 95%
confidence interval of the final cumulative reward, and two-sided two-sample t-tests. Beside
those, the aggregates of Agarwal et al., "Deep Reinforcement Learning at the Edge of the
Statistical Precipice" (NeurIPS 2021, `rliable`): the interquartile mean (IQM), stratified-
bootstrap percentile confidence intervals and the probability of improvement.

scipy computes what it has: `ttest_ind` (Student and Welch), `trim_mean` (the IQM), `bootstrap`
(percentile intervals; one sample per task is exactly the stratified resampling) and
`mannwhitneyu` (P(X > Y) = U / (n·m)), `permutation_test` (exact p of rank and spread tests over
every split of a few seeds), `ttest_rel` / `ttest_1samp` / `levene`. Kept here: Holm's correction, Cohen's d and Hedges' g, the tasks of a score
matrix as strata, and the conventions below.

* Standard deviations are sample SDs (ddof=1), as in the paper's tables.
* `t_test(a, b)` reports mean(a) − mean(b): a positive t or d means `a` is larger.
* Score matrices are [runs, tasks]: rows are seeds, columns are tasks (strata); 1-D is one task.
* Randomness comes from `numpy.random.default_rng(seed)`: same inputs and seed, same outputs.

Only numpy and scipy are imported (never warp or torch), so reports can be built anywhere.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from scipy import special
from scipy import stats as _sps

__all__ = ["summary", "t_test", "paired_t_test", "one_sample_t_test", "hedges_correction", "iqm",
           "stratified_bootstrap_ci", "probability_of_improvement", "probability_of_improvement_ci", "curve_mean",
           "steps_to_reach", "rank_test", "spread_test", "holm", "smallest_p", "detectable_effect"]


def _as_1d(values: Any, name: str, min_n: int = 1) -> np.ndarray:
    """A finite 1-D float64 array with at least `min_n` entries, else ValueError naming it."""
    try:
        arr = np.asarray(values, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name}: could not convert to a float array ({exc})") from exc
    if arr.ndim != 1:
        raise ValueError(f"{name}: expected a 1-D sequence of numbers, got shape {arr.shape}")
    if arr.size == 0:
        raise ValueError(f"{name}: is empty")
    if arr.size < min_n:
        raise ValueError(f"{name}: needs at least {min_n} values, got {arr.size}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name}: contains non-finite values (NaN or inf)")
    return arr


def _as_score_matrix(values: Any, name: str, min_runs: int = 1) -> tuple[np.ndarray, bool]:
    """A finite [runs, tasks] float64 matrix and whether the input was 1-D."""
    try:
        arr = np.asarray(values, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name}: could not convert to a float array ({exc})") from exc
    was_1d = arr.ndim == 1
    if was_1d:
        arr = arr[:, None]
    if arr.ndim != 2:
        raise ValueError(f"{name}: expected a 1-D array [runs] or 2-D array [runs, tasks], got shape {arr.shape}")
    if arr.size == 0:
        raise ValueError(f"{name}: is empty (shape {arr.shape})")
    if arr.shape[0] < min_runs:
        raise ValueError(f"{name}: needs at least {min_runs} runs (rows), got {arr.shape[0]}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name}: contains non-finite values (NaN or inf)")
    return arr, was_1d


def _check_confidence(confidence: float) -> float:
    try:
        c = float(confidence)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"confidence: must be a number in (0, 1), got {confidence!r}") from exc
    if not (0.0 < c < 1.0):
        raise ValueError(f"confidence: must be in (0, 1), got {confidence!r}")
    return c


def _check_reps(reps: int) -> int:
    if isinstance(reps, bool) or not isinstance(reps, (int, np.integer)) or reps < 1:
        raise ValueError(f"reps: must be a positive integer, got {reps!r}")
    return int(reps)


# ----------------------------------------------------------------------------- the paper's statistics


def summary(values: Sequence[float], confidence: float = 0.95) -> dict[str, float]:
    """Mean, sample SD and t-based confidence interval of the mean (paper Table III).

    `values`: at least 2 finite numbers (e.g. each seed's final cumulative reward). Returns `n`,
    `mean`, `std` (ddof=1), `sem` (std / sqrt(n)), `ci_low`, `ci_high` = mean ∓ t_{(1+c)/2, n-1}·sem.
    """
    x = _as_1d(values, "values", min_n=2)
    c = _check_confidence(confidence)
    n = x.size
    mean = float(np.mean(x))
    std = float(np.std(x, ddof=1))
    sem = std / math.sqrt(n)
    half = float(_sps.t.ppf(0.5 * (1.0 + c), n - 1)) * sem
    return {"n": int(n), "mean": mean, "std": std, "sem": sem, "ci_low": mean - half, "ci_high": mean + half}


def hedges_correction(df: float) -> float:
    """Exact small-sample bias correction J(df) = Γ(df/2) / (sqrt(df/2) Γ((df−1)/2)); df > 1.

    Hedges' g = J(n_a + n_b − 2) · Cohen's d; J ≈ 1 − 3 / (4 df − 1)."""
    df = float(df)
    if not (df > 1.0) or not math.isfinite(df):
        raise ValueError(f"df: must be a finite number > 1, got {df!r}")
    return float(math.exp(special.gammaln(df / 2.0) - 0.5 * math.log(df / 2.0) - special.gammaln((df - 1.0) / 2.0)))


def t_test(a: Sequence[float], b: Sequence[float]) -> dict[str, float]:
    """Two-sided two-sample t-tests of `a` vs `b` with effect sizes (paper Table IV).

    `a`, `b`: at least 2 finite numbers each. Returns `mean_diff` = mean(a) − mean(b);
    `student_t`, `student_p`, `df_student` (scipy's `ttest_ind(a, b, equal_var=True)`);
    `welch_t`, `welch_p`, `df_welch` (`equal_var=False`); `ci_low`, `ci_high`: Welch's 95% confidence
    interval of mean_diff; `cohens_d` = mean_diff / pooled SD; `hedges_g` = J(n_a + n_b − 2) · d.

    Both groups constant: t = ±inf and p = 0 if the means differ, NaN if they are equal (scipy's
    convention); d likewise ±inf or NaN, and `df_welch` NaN (it is 0/0).
    """
    x = _as_1d(a, "a", min_n=2)
    y = _as_1d(b, "b", min_n=2)
    na, nb = x.size, y.size
    diff = float(np.mean(x)) - float(np.mean(y))
    va, vb = float(np.var(x, ddof=1)), float(np.var(y, ddof=1))
    with warnings.catch_warnings():  # constant groups: scipy warns, and returns the values documented above
        warnings.simplefilter("ignore", RuntimeWarning)
        student = _sps.ttest_ind(x, y, equal_var=True)
        welch = _sps.ttest_ind(x, y, equal_var=False)
    df_student = float(na + nb - 2)
    pooled_sd = math.sqrt(((na - 1) * va + (nb - 1) * vb) / df_student)
    if pooled_sd > 0.0:
        cohens_d = diff / pooled_sd
    else:
        cohens_d = math.nan if diff == 0.0 else math.copysign(math.inf, diff)
    ci = welch.confidence_interval(0.95) if va + vb > 0.0 else None
    return {
        "mean_diff": diff,
        "ci_low": float(ci.low) if ci is not None else diff,
        "ci_high": float(ci.high) if ci is not None else diff,
        "student_t": float(student.statistic),
        "student_p": float(student.pvalue),
        "df_student": df_student,
        "welch_t": float(welch.statistic),
        "welch_p": float(welch.pvalue),
        "df_welch": float(welch.df) if va + vb > 0.0 else math.nan,
        "cohens_d": float(cohens_d),
        "hedges_g": float(cohens_d * hedges_correction(df_student)) if df_student > 1 else math.nan,
    }


# ----------------------------------------------------------------------------- rliable-style aggregates


def iqm(values: Any) -> float:
    """Interquartile mean: `scipy.stats.trim_mean(values, 0.25, axis=None)`, all values pooled.

    int(0.25 n) values are cut from each end of the sorted data (n < 4: the plain mean); a
    [runs, tasks] matrix is pooled over runs × tasks, as rliable's `aggregate_iqm`."""
    try:
        arr = np.asarray(values, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"values: could not convert to a float array ({exc})") from exc
    if arr.size == 0:
        raise ValueError("values: is empty")
    if not np.all(np.isfinite(arr)):
        raise ValueError("values: contains non-finite values (NaN or inf)")
    return float(_sps.trim_mean(arr, 0.25, axis=None))


def _percentile_ci(samples: tuple[np.ndarray, ...], statistic, reps: int, confidence: float,
                   seed: int | None) -> tuple[float, float]:
    """scipy's percentile bootstrap: every sample resampled on its own, with replacement."""
    res = _sps.bootstrap(samples, statistic, n_resamples=reps, vectorized=True, paired=False, axis=-1,
                         confidence_level=confidence, method="percentile", rng=np.random.default_rng(seed))
    return float(res.confidence_interval.low), float(res.confidence_interval.high)


def stratified_bootstrap_ci(scores: Any, statistic: Callable[[np.ndarray], float] = iqm, reps: int = 2000,
                            confidence: float = 0.95, seed: int | None = 0) -> tuple[float, float, float]:
    """`(statistic(scores), low, high)`: a stratified-bootstrap percentile CI (Agarwal et al. 2021).

    A replicate resamples the runs (rows) with replacement independently within every task
    (column) and recomputes `statistic` on the whole [runs, tasks] matrix; the interval is the
    (1 ∓ confidence)/2 percentiles of the replicates (rliable's "percentile" method). Each task is
    one sample of `scipy.stats.bootstrap`, which resamples its samples independently.

    `scores`: [runs, tasks] or 1-D [runs], finite, at least 2 runs. `statistic` maps an array of
    the input's shape to a float (`iqm` and `np.mean` are evaluated for all replicates at once).
    A percentile interval need not contain the point for very skewed data.
    """
    reps = _check_reps(reps)
    confidence = _check_confidence(confidence)
    if not callable(statistic):
        raise ValueError(f"statistic: must be callable, got {statistic!r}")
    matrix, was_1d = _as_score_matrix(scores, "scores", min_runs=2)
    point = float(statistic(matrix[:, 0] if was_1d else matrix))

    def replicates(*columns: np.ndarray, axis: int = -1) -> np.ndarray:
        sample = np.stack(columns, axis=-1)  # [reps, runs, tasks]
        if statistic is iqm:
            return _sps.trim_mean(sample.reshape(len(sample), -1), 0.25, axis=1)
        if statistic is np.mean:
            return sample.reshape(len(sample), -1).mean(axis=1)
        return np.array([float(statistic(m[:, 0] if was_1d else m)) for m in sample])

    return (point, *_percentile_ci(tuple(matrix.T), replicates, reps, confidence, seed))


def _poi_inputs(x: Any, y: Any, min_runs: int) -> tuple[np.ndarray, np.ndarray]:
    xm, _ = _as_score_matrix(x, "x", min_runs=min_runs)
    ym, _ = _as_score_matrix(y, "y", min_runs=min_runs)
    if xm.shape[1] != ym.shape[1]:
        raise ValueError(f"y: has {ym.shape[1]} tasks (columns) but x has {xm.shape[1]}")
    return xm, ym


def _poi(xs: list[np.ndarray], ys: list[np.ndarray]) -> np.ndarray:
    """Mean over tasks of U / (n m), the Mann–Whitney U of each task's x runs over its y runs (last axis)."""
    u = [_sps.mannwhitneyu(x, y, axis=-1, method="asymptotic").statistic / (x.shape[-1] * y.shape[-1])
         for x, y in zip(xs, ys)]
    return np.mean(u, axis=0)


def probability_of_improvement(x: Any, y: Any) -> float:
    """P(X > Y) of algorithm X over Y, averaged over tasks (rliable).

    Per task: the fraction of (x run, y run) pairs with x > y, ties counting 1/2 — the Mann–Whitney
    U statistic over n_x·n_y. 0.5: no difference; 1.0: every run of X beats every run of Y.
    `x`, `y`: [runs, tasks] (or 1-D) with the same number of tasks; run counts may differ.
    """
    xm, ym = _poi_inputs(x, y, min_runs=1)
    return float(_poi(list(xm.T), list(ym.T)))


def probability_of_improvement_ci(x: Any, y: Any, reps: int = 2000, confidence: float = 0.95,
                                  seed: int | None = 0) -> tuple[float, float, float]:
    """`(point, low, high)`: probability of improvement with a stratified-bootstrap percentile CI.

    A replicate resamples the runs of `x` and of `y` independently, with replacement, within each
    task. Both need at least 2 runs. Deterministic given `seed`."""
    reps = _check_reps(reps)
    confidence = _check_confidence(confidence)
    xm, ym = _poi_inputs(x, y, min_runs=2)
    tasks = xm.shape[1]

    def replicates(*columns: np.ndarray, axis: int = -1) -> np.ndarray:
        return _poi(list(columns[:tasks]), list(columns[tasks:]))

    point = probability_of_improvement(xm, ym)
    return (point, *_percentile_ci((*xm.T, *ym.T), replicates, reps, confidence, seed))


# Learning speed (the STE vs one-hot claim's speed rows, docs/DESIGN.md §2) ---------------------
REACH_WINDOW = 5
"""Curve points averaged (trailing) before a threshold counts as reached: one noisy iteration is
not enough."""


def _curve(steps: Any, values: Any) -> tuple[np.ndarray, np.ndarray]:
    x, y = np.asarray(steps, float), np.asarray(values, float)
    if x.ndim != 1 or x.shape != y.shape or len(x) < 2:
        raise ValueError(f"a curve needs >= 2 (step, value) points of equal length, got {x.shape} and {y.shape}")
    if np.any(np.diff(x) <= 0) or not np.all(np.isfinite(x)) or not np.all(np.isfinite(y)):
        raise ValueError("a curve's steps must increase and its values be finite")
    return x, y


def curve_mean(steps: Any, values: Any, budget: float) -> float:
    """The area under a training curve over [its first point, budget] divided by that span: the
    curve's mean value over the budget (trapezoids; points past the budget are cut at it by
    linear interpolation; the first point is where the curve starts, after one iteration)."""
    x, y = _curve(steps, values)
    end = min(float(budget), float(x[-1]))
    if end <= x[0]:
        raise ValueError(f"budget {budget} ends before the curve's first point {x[0]}")
    keep = x < end
    xs = np.append(x[keep], end)
    ys = np.append(y[keep], np.interp(end, x, y))
    return float(np.trapezoid(ys, xs) / (end - x[0]))


def steps_to_reach(steps: Any, values: Any, threshold: float, window: int = REACH_WINDOW) -> float:
    """The first step at which the trailing mean of `window` curve points is >= threshold (the
    step of the window's last point); inf when the curve never gets there."""
    x, y = _curve(steps, values)
    window = max(1, min(int(window), len(y)))
    means = np.convolve(y, np.ones(window) / window, mode="valid")
    hit = np.nonzero(means >= threshold)[0]
    return float(x[hit[0] + window - 1]) if len(hit) else math.inf


EXACT_MAX_SPLITS = 200_000
"""Permutation tests enumerate every split of the pooled runs up to this many (C(14, 7) = 3,432 at
7 seeds a side); beyond, 100,000 random splits (seeded)."""


def _splits(n_a: int, n_b: int) -> int:
    return math.comb(n_a + n_b, n_a)


def _permutation_p(a: np.ndarray, b: np.ndarray, statistic, alternative: str) -> float:
    """p of `statistic(a, b)` (larger: a above b) over every split of the pooled values into groups of
    len(a) and len(b) (scipy.stats.permutation_test, exact up to EXACT_MAX_SPLITS)."""
    exact = _splits(len(a), len(b)) <= EXACT_MAX_SPLITS
    res = _sps.permutation_test((a, b), statistic, permutation_type="independent", vectorized=True,
                                alternative=alternative, n_resamples=math.inf if exact else 100_000,
                                rng=np.random.default_rng(0))
    return float(min(1.0, res.pvalue))


def _u_statistic(x: np.ndarray, y: np.ndarray, axis: int = -1) -> np.ndarray:
    """Mann–Whitney U of x over y (pairs with x > y, ties 1/2), batched over the leading axes."""
    x, y = np.moveaxis(x, axis, -1), np.moveaxis(y, axis, -1)
    diff = x[..., :, None] - y[..., None, :]
    return (diff > 0).sum(axis=(-2, -1)) + 0.5 * (diff == 0).sum(axis=(-2, -1))


def rank_test(a: Sequence[float], b: Sequence[float], alternative: str = "two-sided") -> dict[str, float]:
    """Mann–Whitney U test of a vs b with an exact permutation p (every split of the pooled runs;
    never the normal approximation, which at a few seeds a side is far off), the median of each
    side and P(a < b) (ties 1/2) with its stratified-bootstrap 95% CI (`p_a_smaller_low`, `_high`).
    inf is allowed: a run that never reached a threshold ranks last. For steps-to-threshold (smaller
    is faster) and other lower-is-better values.

    `alternative`: "two-sided", or "less" (H1: a tends to be smaller than b), or "greater".
    `p_min` is the smallest p this test can give at these n (`smallest_p`)."""
    if alternative not in ("two-sided", "less", "greater"):
        raise ValueError(f"alternative must be one of ['two-sided', 'less', 'greater'], got {alternative!r}")
    a, b = np.asarray(a, float), np.asarray(b, float)
    if len(a) < 2 or len(b) < 2 or np.isnan(a).any() or np.isnan(b).any():
        raise ValueError(f"rank_test needs >= 2 non-NaN values per side, got {len(a)} and {len(b)}")
    if np.isinf(a).all() and np.isinf(b).all():
        u, p, low, high = 0.5 * len(a) * len(b), 1.0, 0.5, 0.5
    else:
        finite = np.concatenate([a, b])
        cap = np.max(np.abs(finite[np.isfinite(finite)])) * 2 + 1  # ranks only: inf -> above every finite value
        x, y = np.where(np.isinf(a), cap, a), np.where(np.isinf(b), cap, b)
        u = float(_u_statistic(x, y))
        p = _permutation_p(x, y, _u_statistic, alternative)
        _, low, high = probability_of_improvement_ci(y, x)  # P(b > a) = P(a < b), ties 1/2
    return {"u": u, "p": p, "alternative": alternative, "p_min": smallest_p("rank", len(a), len(b), alternative),
            "p_a_smaller": 1.0 - u / (len(a) * len(b)), "p_a_smaller_low": low, "p_a_smaller_high": high,
            "median_a": float(np.median(a)),
            "median_b": float(np.median(b)), "reached_a": int(np.isfinite(a).sum()),
            "reached_b": int(np.isfinite(b).sum()), "n_a": len(a), "n_b": len(b)}


def _abs_deviation(values: np.ndarray) -> np.ndarray:
    return np.abs(values - np.median(values))


def spread_test(a: Sequence[float], b: Sequence[float]) -> dict[str, float]:
    """Is a's spread over runs smaller than b's? The Brown–Forsythe reading of Levene's test: each
    run's absolute deviation from its own group's median; H1: a's deviations are smaller, one-sided,
    with an exact permutation p over every split of the pooled deviations (deviations, not raw
    values, are permuted, so a difference in location does not count as one in spread).

    Returns `p` (that one-sided permutation p), `p_min` (`smallest_p`), `brown_forsythe_p`
    (scipy.stats.levene(center="median"), two-sided, F distribution: beside it, for reference),
    `mad_a`, `mad_b` (mean absolute deviation from the median), `sd_a`, `sd_b`, `sd_ratio` = sd_a /
    sd_b with its normal-theory 95% CI (`ratio_low`, `ratio_high`, from the F distribution)."""
    x, y = _as_1d(a, "a", min_n=2), _as_1d(b, "b", min_n=2)
    da, db = _abs_deviation(x), _abs_deviation(y)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        bf = _sps.levene(x, y, center="median")
    if np.all(da == 0) and np.all(db == 0):
        p = 1.0
    else:
        p = _permutation_p(db, da, lambda u, v, axis=-1: np.mean(u, axis=axis) - np.mean(v, axis=axis), "greater")
    sd_a, sd_b = float(np.std(x, ddof=1)), float(np.std(y, ddof=1))
    out = {"p": p, "alternative": "less", "p_min": smallest_p("spread", len(x), len(y), "less"),
           "brown_forsythe_p": float(bf.pvalue) if np.isfinite(bf.pvalue) else 1.0,
           "mad_a": float(np.mean(da)), "mad_b": float(np.mean(db)), "sd_a": sd_a, "sd_b": sd_b,
           "n_a": len(x), "n_b": len(y), "sd_ratio": math.nan, "ratio_low": math.nan, "ratio_high": math.nan}
    if sd_b > 0:
        ratio = sd_a / sd_b
        lo, hi = _sps.f.ppf([0.975, 0.025], len(x) - 1, len(y) - 1)
        out.update(sd_ratio=ratio, ratio_low=ratio / math.sqrt(lo), ratio_high=ratio / math.sqrt(hi))
    return out


def paired_t_test(a: Sequence[float], b: Sequence[float], alternative: str = "two-sided") -> dict[str, float]:
    """Related-samples t-test of a vs b (scipy.stats.ttest_rel; pairs in order, at least 2): `t`, `p`,
    `mean_diff` = mean(a − b) with its 95% CI (`ci_low`, `ci_high`), `d_z` = mean / SD of the
    differences, `n_pairs`. Constant differences: t = ±inf and p = 0, or NaN if they are all 0."""
    x, y = _as_1d(a, "a", min_n=2), _as_1d(b, "b", min_n=2)
    if len(x) != len(y):
        raise ValueError(f"paired_t_test needs as many a as b values, got {len(x)} and {len(y)}")
    d = x - y
    mean = float(np.mean(d))
    if np.all(d == d[0]):
        t, p = (math.nan, math.nan) if d[0] == 0 else (math.copysign(math.inf, d[0]), 0.0)
        return {"n_pairs": len(d), "t": t, "p": p, "mean_diff": mean, "ci_low": mean, "ci_high": mean,
                "d_z": t, "alternative": alternative}
    res = _sps.ttest_rel(x, y, alternative=alternative)
    ci = _sps.ttest_rel(x, y).confidence_interval(0.95)
    return {"n_pairs": len(d), "t": float(res.statistic), "p": float(res.pvalue), "mean_diff": mean,
            "ci_low": float(ci.low), "ci_high": float(ci.high), "d_z": mean / float(np.std(d, ddof=1)),
            "alternative": alternative}


def one_sample_t_test(values: Sequence[float], alternative: str = "greater") -> dict[str, float]:
    """Is the mean of `values` above 0 (`alternative` "greater"; scipy.stats.ttest_1samp)? `t`, `p`,
    `mean` with its two-sided 95% CI, `n`. All values equal: p = 0 if they are above 0 (for
    "greater"), 1 if not."""
    x = _as_1d(values, "values", min_n=2)
    mean = float(np.mean(x))
    if np.all(x == x[0]):
        p = 0.0 if (x[0] > 0 if alternative == "greater" else x[0] < 0) else 1.0
        return {"n": len(x), "t": math.nan, "p": p, "mean": mean, "ci_low": mean, "ci_high": mean,
                "alternative": alternative}
    res = _sps.ttest_1samp(x, 0.0, alternative=alternative)
    ci = _sps.ttest_1samp(x, 0.0).confidence_interval(0.95)
    return {"n": len(x), "t": float(res.statistic), "p": float(res.pvalue), "mean": mean,
            "ci_low": float(ci.low), "ci_high": float(ci.high), "alternative": alternative}


def smallest_p(test: str, n_a: int, n_b: int | None = None, alternative: str = "two-sided") -> float:
    """The smallest p `test` can give at these sample sizes: 0 for the t-tests ("welch", "paired",
    "one_sample": continuous statistics), 1 / C(n_a + n_b, n_a) for the one-sided permutation tests
    ("rank", "spread") and twice that two-sided (the most extreme split and its mirror). A row whose
    smallest p is not below α cannot be decided at its n, whatever the data."""
    if test in ("welch", "paired", "one_sample"):
        return 0.0
    if test not in ("rank", "spread"):
        raise ValueError(f"test must be one of ['welch', 'paired', 'one_sample', 'rank', 'spread'], got {test!r}")
    if n_b is None:
        raise ValueError(f"{test}: needs both sample sizes")
    one = 1.0 / _splits(n_a, n_b)
    return min(1.0, one if alternative != "two-sided" else 2.0 * one)


def holm(pvalues: Sequence[float]) -> list[float]:
    """Holm's step-down adjusted p-values (family-wise error at any α): the k-th smallest p times
    (m − k + 1), made non-decreasing in that order and capped at 1; in the input's order."""
    p = np.asarray([float(v) for v in pvalues], float)
    if p.size == 0:
        return []
    if np.isnan(p).any() or (p < 0).any() or (p > 1).any():
        raise ValueError(f"holm: p-values must lie in [0, 1], got {list(pvalues)}")
    order = np.argsort(p, kind="stable")
    m = p.size
    adjusted = np.maximum.accumulate(p[order] * (m - np.arange(m)))
    out = np.empty(m)
    out[order] = np.minimum(adjusted, 1.0)
    return [float(v) for v in out]


def detectable_effect(n_a: int, n_b: int | None = None, alpha: float = 0.05, power: float = 0.8) -> float:
    """The smallest standardised difference (Cohen's d; for n_b None a paired d_z over n_a pairs)
    that a two-sided t-test at level `alpha` detects with probability `power` (noncentral t)."""
    if n_a < 2 or (n_b is not None and n_b < 2):
        raise ValueError(f"detectable_effect needs >= 2 runs a side, got {n_a} and {n_b}")
    df = n_a - 1 if n_b is None else n_a + n_b - 2
    scale = math.sqrt(n_a) if n_b is None else math.sqrt(n_a * n_b / (n_a + n_b))
    crit = float(_sps.t.ppf(1 - alpha / 2, df))

    def shortfall(d: float) -> float:
        nc = d * scale
        upper, lower = np.nan_to_num(_sps.nct.sf(crit, df, nc), nan=1.0), np.nan_to_num(_sps.nct.cdf(-crit, df, nc))
        return float(upper + lower) - power
    from scipy.optimize import brentq

    return float(brentq(shortfall, 1e-6, 50.0))
