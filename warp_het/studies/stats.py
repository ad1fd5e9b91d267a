"""Statistics of training runs: the paper's (Tables III–IV) through scipy, plus IQM and the stratified bootstrap.

The paper reports, over 7 seeds per configuration, mean, standard deviation and t-based 95%
confidence interval of the final cumulative reward, and two-sided two-sample t-tests. Beside
those, the aggregates of Agarwal et al., "Deep Reinforcement Learning at the Edge of the
Statistical Precipice" (NeurIPS 2021, `rliable`): the interquartile mean (IQM), stratified-
bootstrap percentile confidence intervals and the probability of improvement.

scipy computes what it has: `ttest_ind` (Student and Welch), `trim_mean` (the IQM), `bootstrap`
(percentile intervals; one sample per task is exactly the stratified resampling) and
`mannwhitneyu` (P(X > Y) = U / (n·m)), `linregress` and `permutation_test` (a trend's exact
Spearman p over every ordering of a few points). Kept here: Cohen's d and Hedges' g, the tasks of a score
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

__all__ = ["summary", "t_test", "hedges_correction", "iqm", "stratified_bootstrap_ci",
           "probability_of_improvement", "probability_of_improvement_ci", "curve_mean", "steps_to_reach", "rank_test",
           "trend_test"]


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
    `welch_t`, `welch_p`, `df_welch` (`equal_var=False`); `cohens_d` = mean_diff / pooled SD;
    `hedges_g` = J(n_a + n_b − 2) · d.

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
    return {
        "mean_diff": diff,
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


# Learning speed (pre-registered for the STE vs one-hot claim, docs/DESIGN.md §2) ---------------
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


def rank_test(a: Sequence[float], b: Sequence[float]) -> dict[str, float]:
    """Two-sided Mann–Whitney U test of a vs b (inf allowed: a run that never reached a threshold
    ranks last), with the median of each side and P(a < b) (ties 1/2): for steps-to-threshold,
    where smaller is faster and some runs are censored."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    if len(a) < 2 or len(b) < 2 or np.isnan(a).any() or np.isnan(b).any():
        raise ValueError(f"rank_test needs >= 2 non-NaN values per side, got {len(a)} and {len(b)}")
    both_inf = np.isinf(a).all() and np.isinf(b).all()
    if both_inf:
        u, p = 0.5 * len(a) * len(b), 1.0
    else:
        finite = np.concatenate([a, b])
        cap = np.max(finite[np.isfinite(finite)]) * 2 + 1  # ranks only: inf -> a value above every finite one
        res = _sps.mannwhitneyu(np.where(np.isinf(a), cap, a), np.where(np.isinf(b), cap, b),
                                alternative="two-sided", method="auto")
        u, p = float(res.statistic), float(res.pvalue)
    return {"u": u, "p": p, "p_a_smaller": 1.0 - u / (len(a) * len(b)), "median_a": float(np.median(a)),
            "median_b": float(np.median(b)), "reached_a": int(np.isfinite(a).sum()),
            "reached_b": int(np.isfinite(b).sum()), "n_a": len(a), "n_b": len(b)}


EXACT_TREND_MAX_N = 8  # 8! = 40,320 orderings: Spearman's p is exact up to here


def trend_test(x: Sequence[float], y: Sequence[float]) -> dict[str, float]:
    """Does y grow with x? A least-squares line (`slope`, its two-sided t-test `p`) and Spearman's
    rank correlation (`spearman`, two-sided `spearman_p`, `n`).

    scipy's `spearmanr` p-value is a t approximation, which for a few points is far off (a perfect
    ρ = 1 over 5 points gives p ≈ 0, where only 2 of the 5! orderings are as extreme: p = 1/60).
    Up to `EXACT_TREND_MAX_N` points the p is therefore the exact permutation p over every pairing
    of y with x (`scipy.stats.permutation_test`); beyond, 20,000 random pairings (seeded)."""
    x, y = _as_1d(x, "x", 3), _as_1d(y, "y", 3)
    if len(x) != len(y):
        raise ValueError(f"trend_test needs as many x as y values, got {len(x)} and {len(y)}")
    fit = _sps.linregress(x, y)

    def rho(yy):
        return _sps.spearmanr(x, yy).statistic
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", _sps.ConstantInputWarning)
        observed = float(rho(y))
        if not np.isfinite(observed):  # constant x or y: no trend to rank
            return {"slope": float(fit.slope), "p": float(fit.pvalue), "spearman": math.nan,
                    "spearman_p": 1.0, "n": len(x)}
        res = _sps.permutation_test((y,), rho, permutation_type="pairings", alternative="two-sided",
                                    n_resamples=math.inf if len(x) <= EXACT_TREND_MAX_N else 20_000,
                                    random_state=np.random.default_rng(0))
    return {"slope": float(fit.slope), "p": float(fit.pvalue), "spearman": observed,
            "spearman_p": float(res.pvalue), "n": len(x)}
