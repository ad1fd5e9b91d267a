"""Statistics for comparing training runs (paper Section V, Tables III/IV, plus rliable-style extras).

The paper reports, over 7 independent seeds per configuration, the mean and standard deviation of the
final cumulative reward, a t-based 95% confidence interval, and independent two-sided t-tests with
p-values. This module implements exactly those quantities and adds the robust aggregates recommended by
Agarwal et al., "Deep Reinforcement Learning at the Edge of the Statistical Precipice" (NeurIPS 2021,
the ``rliable`` library): the interquartile mean (IQM), stratified-bootstrap percentile confidence
intervals, and the probability of improvement.

Conventions
-----------
* Standard deviations use ``ddof=1`` (sample SD), as in the paper's tables.
* ``t_test(a, b)`` reports ``mean(a) - mean(b)``; a positive t / Cohen's d means ``a`` is larger
  (same sign convention as ``scipy.stats.ttest_ind(a, b)``).
* Score matrices are ``[runs, tasks]``: rows are independent runs (seeds), columns are tasks (strata).
  A 1-D array is one task.
* All randomness comes from ``numpy.random.default_rng(seed)``; identical inputs and seed give
  identical outputs.

Only numpy and scipy are imported here (never warp or torch), so reports can be produced anywhere.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np
from scipy import special
from scipy import stats as _sps

__all__ = [
    "summary",
    "t_test",
    "hedges_correction",
    "iqm",
    "stratified_bootstrap_ci",
    "probability_of_improvement",
    "probability_of_improvement_ci",
    "compare",
    "format_markdown_table",
]

# Upper bound on the number of float64 elements materialised at once by the vectorised bootstraps.
_CHUNK_ELEMENTS = 4_000_000


# ----------------------------------------------------------------------------- validation helpers


def _as_1d(values: Any, name: str, min_n: int = 1) -> np.ndarray:
    """Convert to a finite 1-D float64 array with at least ``min_n`` entries, else ValueError naming it."""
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
    """Convert to a finite ``[runs, tasks]`` float64 matrix; returns (matrix, was_1d)."""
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


# ----------------------------------------------------------------------------- paper statistics


def summary(values: Sequence[float], confidence: float = 0.95) -> dict[str, float]:
    """Mean, sample SD and t-based confidence interval of the mean (paper Table III).

    Parameters
    ----------
    values:
        1-D sequence of finite numbers (e.g. the final cumulative reward of each seed); at least 2.
    confidence:
        Two-sided confidence level in (0, 1); default 0.95.

    Returns
    -------
    dict with ``n``, ``mean``, ``std`` (ddof=1), ``sem`` (= std / sqrt(n)), ``ci_low``, ``ci_high``
    where the interval is ``mean -/+ t_{(1+confidence)/2, n-1} * sem`` (identical to
    ``scipy.stats.t.interval(confidence, n-1, loc=mean, scale=sem)``).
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
    """Exact small-sample bias correction J(df) = Gamma(df/2) / (sqrt(df/2) * Gamma((df-1)/2)).

    Hedges' g = J(n_a + n_b - 2) * Cohen's d. J is close to the common approximation
    ``1 - 3 / (4 * df - 1)``. Requires ``df > 1``.
    """
    df = float(df)
    if not (df > 1.0) or not math.isfinite(df):
        raise ValueError(f"df: must be a finite number > 1, got {df!r}")
    return float(math.exp(special.gammaln(df / 2.0) - 0.5 * math.log(df / 2.0) - special.gammaln((df - 1.0) / 2.0)))


def _t_and_p(diff: float, se: float, df: float) -> tuple[float, float]:
    """t = diff / se and two-sided p; degenerate zero-variance cases follow scipy (t=+-inf, p=0 / NaN)."""
    if se > 0.0:
        t = diff / se
        return float(t), float(2.0 * _sps.t.sf(abs(t), df))
    if diff == 0.0:
        return math.nan, math.nan
    return math.copysign(math.inf, diff), 0.0


def t_test(a: Sequence[float], b: Sequence[float]) -> dict[str, float]:
    """Independent two-sided two-sample t-tests of ``a`` vs ``b`` plus effect sizes (paper Table IV).

    Parameters
    ----------
    a, b:
        1-D sequences of finite numbers, each with at least 2 values (variances are needed).

    Returns
    -------
    dict with

    * ``mean_diff`` = mean(a) - mean(b);
    * ``student_t``, ``student_p``, ``df_student`` (= n_a + n_b - 2): pooled-variance Student t-test,
      equal to ``scipy.stats.ttest_ind(a, b, equal_var=True)``;
    * ``welch_t``, ``welch_p``, ``df_welch`` (Welch–Satterthwaite): unequal-variance test, equal to
      ``scipy.stats.ttest_ind(a, b, equal_var=False)``;
    * ``cohens_d`` = mean_diff / s_pooled with
      s_pooled = sqrt(((n_a-1) s_a^2 + (n_b-1) s_b^2) / (n_a + n_b - 2)) (ddof=1 SDs);
    * ``hedges_g`` = J(n_a + n_b - 2) * cohens_d (exact gamma-function correction, see
      :func:`hedges_correction`).

    When both groups have zero variance the standard errors are 0: t is +-inf and p is 0 if the means
    differ (scipy's convention), NaN if they are equal; Cohen's d is likewise +-inf or NaN and
    ``df_welch`` is NaN.
    """
    x = _as_1d(a, "a", min_n=2)
    y = _as_1d(b, "b", min_n=2)
    na, nb = x.size, y.size
    ma, mb = float(np.mean(x)), float(np.mean(y))
    va, vb = float(np.var(x, ddof=1)), float(np.var(y, ddof=1))
    diff = ma - mb

    df_student = float(na + nb - 2)
    pooled_var = ((na - 1) * va + (nb - 1) * vb) / df_student
    se_student = math.sqrt(pooled_var * (1.0 / na + 1.0 / nb))
    student_t, student_p = _t_and_p(diff, se_student, df_student)

    wa, wb = va / na, vb / nb
    se_welch = math.sqrt(wa + wb)
    denom = (wa * wa) / (na - 1) + (wb * wb) / (nb - 1)
    df_welch = (wa + wb) ** 2 / denom if denom > 0.0 else math.nan
    welch_t, welch_p = _t_and_p(diff, se_welch, df_welch)

    pooled_sd = math.sqrt(pooled_var)
    if pooled_sd > 0.0:
        cohens_d = diff / pooled_sd
    else:
        cohens_d = math.nan if diff == 0.0 else math.copysign(math.inf, diff)
    hedges_g = cohens_d * hedges_correction(df_student) if df_student > 1 else math.nan

    return {
        "mean_diff": diff,
        "student_t": student_t,
        "student_p": student_p,
        "df_student": df_student,
        "welch_t": welch_t,
        "welch_p": welch_p,
        "df_welch": float(df_welch),
        "cohens_d": float(cohens_d),
        "hedges_g": float(hedges_g),
    }


# ----------------------------------------------------------------------------- rliable-style aggregates


def iqm(values: Any) -> float:
    """Interquartile mean: mean of the middle 50% of all values (array flattened).

    Defined as ``scipy.stats.trim_mean(values, 0.25, axis=None)``: ``int(0.25 * n)`` values are cut
    from each end of the sorted data (so for n < 4 nothing is cut and the IQM is the plain mean).
    A ``[runs, tasks]`` matrix is pooled over runs x tasks, as rliable's ``aggregate_iqm``.
    """
    try:
        arr = np.asarray(values, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"values: could not convert to a float array ({exc})") from exc
    if arr.size == 0:
        raise ValueError("values: is empty")
    if not np.all(np.isfinite(arr)):
        raise ValueError("values: contains non-finite values (NaN or inf)")
    return float(_sps.trim_mean(arr, 0.25, axis=None))


def _stratified_indices(rng: np.random.Generator, runs: int, tasks: int, reps: int) -> np.ndarray:
    """Run indices [reps, runs, tasks], drawn with replacement independently for each task."""
    return rng.integers(0, runs, size=(reps, runs, tasks))


def _chunks(reps: int, per_rep: int):
    size = max(1, _CHUNK_ELEMENTS // max(1, per_rep))
    for start in range(0, reps, size):
        yield min(size, reps - start)


def _bootstrap_one(
    matrix: np.ndarray,
    was_1d: bool,
    statistic: Callable[[np.ndarray], float],
    reps: int,
    confidence: float,
    seed: int | None,
) -> tuple[float, float, float]:
    runs, tasks = matrix.shape
    view = matrix[:, 0] if was_1d else matrix
    point = float(statistic(view))
    rng = np.random.default_rng(seed)
    cols = np.arange(tasks)
    idx = _stratified_indices(rng, runs, tasks, reps)  # all draws up front: chunking can't change them
    out = np.empty(reps, dtype=np.float64)
    pos = 0
    for n in _chunks(reps, runs * tasks):
        sample = matrix[idx[pos : pos + n], cols]  # [n, runs, tasks]
        if statistic is iqm:
            out[pos : pos + n] = _sps.trim_mean(sample.reshape(n, -1), 0.25, axis=1)
        elif statistic is np.mean:
            out[pos : pos + n] = sample.reshape(n, -1).mean(axis=1)
        else:
            for i in range(n):
                out[pos + i] = float(statistic(sample[i, :, 0] if was_1d else sample[i]))
        pos += n
    alpha = 100.0 * (1.0 - confidence) / 2.0
    low, high = np.percentile(out, [alpha, 100.0 - alpha])
    return point, float(low), float(high)


def stratified_bootstrap_ci(
    scores: Any,
    statistic: Callable[[np.ndarray], float] = iqm,
    reps: int = 2000,
    confidence: float = 0.95,
    seed: int | None = 0,
) -> tuple[float, float, float] | dict[str, tuple[float, float, float]]:
    """Point estimate and stratified-bootstrap percentile CI of an aggregate (Agarwal et al. 2021).

    Each bootstrap replicate resamples the runs (rows) *with replacement, independently within every
    task (column)*, keeping the number of runs per task, and recomputes ``statistic`` on the whole
    resampled ``[runs, tasks]`` matrix; the CI is given by the ``(1-confidence)/2`` and
    ``(1+confidence)/2`` percentiles of the replicates (rliable's "percentile" method).

    Parameters
    ----------
    scores:
        Array ``[runs, tasks]`` (or 1-D ``[runs]`` = a single task) of finite numbers with at least
        2 runs, or a mapping ``name -> such array`` (e.g. one entry per algorithm).
    statistic:
        Callable mapping a score array of the input's shape to a float; default :func:`iqm`
        (``np.mean`` and ``iqm`` use a vectorised fast path).
    reps:
        Number of bootstrap replicates (positive int).
    confidence:
        Two-sided confidence level in (0, 1).
    seed:
        Seed of ``numpy.random.default_rng``; the same seed is used for every entry of a mapping, so
        each entry's result does not depend on the other entries.

    Returns
    -------
    ``(point, low, high)`` with ``point = statistic(scores)``, or for a mapping a dict
    ``name -> (point, low, high)``. Note a percentile interval need not contain the point estimate
    for very skewed data, although it does in typical use.
    """
    reps = _check_reps(reps)
    confidence = _check_confidence(confidence)
    if not callable(statistic):
        raise ValueError(f"statistic: must be callable, got {statistic!r}")
    if isinstance(scores, Mapping):
        if len(scores) == 0:
            raise ValueError("scores: mapping is empty")
        result = {}
        for key, value in scores.items():
            matrix, was_1d = _as_score_matrix(value, f"scores[{key!r}]", min_runs=2)
            result[key] = _bootstrap_one(matrix, was_1d, statistic, reps, confidence, seed)
        return result
    matrix, was_1d = _as_score_matrix(scores, "scores", min_runs=2)
    return _bootstrap_one(matrix, was_1d, statistic, reps, confidence, seed)


def _poi_matrices(x: np.ndarray, y: np.ndarray) -> float:
    """P(X > Y) + 0.5 P(X = Y) per task, averaged over tasks, for [runs_x, tasks] and [runs_y, tasks]."""
    gt = (x[:, None, :] > y[None, :, :]).mean(axis=(0, 1))
    eq = (x[:, None, :] == y[None, :, :]).mean(axis=(0, 1))
    return float(np.mean(gt + 0.5 * eq))


def _poi_inputs(x: Any, y: Any, min_runs: int) -> tuple[np.ndarray, np.ndarray]:
    xm, _ = _as_score_matrix(x, "x", min_runs=min_runs)
    ym, _ = _as_score_matrix(y, "y", min_runs=min_runs)
    if xm.shape[1] != ym.shape[1]:
        raise ValueError(f"y: has {ym.shape[1]} tasks (columns) but x has {xm.shape[1]}")
    return xm, ym


def probability_of_improvement(x: Any, y: Any) -> float:
    """Probability of improvement P(X > Y) of algorithm X over Y, averaged over tasks (rliable).

    For each task m, ``P_m = (1 / (N_x N_y)) * sum_i sum_j S(x_im, y_jm)`` with S = 1 if x > y,
    1/2 if x == y, 0 otherwise (the normalised Mann–Whitney U statistic); the result is the mean of
    ``P_m`` over tasks. 0.5 means no difference, 1.0 means every run of X beats every run of Y.

    Parameters
    ----------
    x, y:
        Arrays ``[runs_x, tasks]`` and ``[runs_y, tasks]`` (or 1-D for a single task) of finite
        numbers with the same number of tasks; run counts may differ.
    """
    xm, ym = _poi_inputs(x, y, min_runs=1)
    return _poi_matrices(xm, ym)


def probability_of_improvement_ci(
    x: Any,
    y: Any,
    reps: int = 2000,
    confidence: float = 0.95,
    seed: int | None = 0,
) -> tuple[float, float, float]:
    """Probability of improvement with a stratified-bootstrap percentile CI: ``(point, low, high)``.

    Each replicate resamples the runs of ``x`` and of ``y`` independently, with replacement and
    separately within each task, then recomputes :func:`probability_of_improvement`. Both inputs
    need at least 2 runs. Deterministic given ``seed``.
    """
    reps = _check_reps(reps)
    confidence = _check_confidence(confidence)
    xm, ym = _poi_inputs(x, y, min_runs=2)
    point = _poi_matrices(xm, ym)
    rng = np.random.default_rng(seed)
    (rx, tasks), ry = xm.shape, ym.shape[0]
    cols = np.arange(tasks)
    x_idx = _stratified_indices(rng, rx, tasks, reps)
    y_idx = _stratified_indices(rng, ry, tasks, reps)
    out = np.empty(reps, dtype=np.float64)
    pos = 0
    for n in _chunks(reps, rx * ry * tasks):
        xs = xm[x_idx[pos : pos + n], cols]  # [n, rx, tasks]
        ys = ym[y_idx[pos : pos + n], cols]  # [n, ry, tasks]
        gt = (xs[:, :, None, :] > ys[:, None, :, :]).mean(axis=(1, 2))
        eq = (xs[:, :, None, :] == ys[:, None, :, :]).mean(axis=(1, 2))
        out[pos : pos + n] = (gt + 0.5 * eq).mean(axis=1)
        pos += n
    alpha = 100.0 * (1.0 - confidence) / 2.0
    low, high = np.percentile(out, [alpha, 100.0 - alpha])
    return point, float(low), float(high)


# ----------------------------------------------------------------------------- reporting helpers


_TTEST_KEYS = ("mean_diff", "student_t", "student_p", "df_student", "welch_t", "welch_p", "df_welch", "cohens_d", "hedges_g")


def compare(
    groups: Mapping[str, Sequence[float]],
    reference: str,
    confidence: float = 0.95,
    reps: int = 2000,
    seed: int | None = 0,
) -> list[dict[str, Any]]:
    """One row per group: summary, IQM with bootstrap CI, and tests of ``reference`` vs that group.

    Parameters
    ----------
    groups:
        Mapping ``name -> 1-D sequence`` of per-seed final scores (at least 2 each), e.g.
        ``{"ste": [...], "ohe": [...], "none": [...]}``.
    reference:
        Key of ``groups`` compared against every other group (e.g. the proposed method).
    confidence, reps, seed:
        Confidence level for the t-interval and both bootstrap intervals; bootstrap replicates; seed.

    Returns
    -------
    List of dicts in the order of ``groups``. Every row has ``group``, ``reference`` (bool), the keys
    of :func:`summary` and ``iqm``, ``iqm_low``, ``iqm_high``. Rows of non-reference groups also have
    ``vs`` (= reference name), the keys of ``t_test(groups[reference], groups[name])`` — so a positive
    t / d means the reference is better — and ``poi``, ``poi_low``, ``poi_high`` = P(reference > group).
    In the reference row those comparison fields are ``None``.
    """
    if not isinstance(groups, Mapping) or len(groups) == 0:
        raise ValueError("groups: must be a non-empty mapping name -> values")
    if reference not in groups:
        raise ValueError(f"reference: {reference!r} is not one of the groups {list(groups)}")
    arrays = {name: _as_1d(vals, f"groups[{name!r}]", min_n=2) for name, vals in groups.items()}
    confidence = _check_confidence(confidence)
    reps = _check_reps(reps)
    ref = arrays[reference]
    rows = []
    for name, arr in arrays.items():
        row: dict[str, Any] = {"group": name, "reference": name == reference}
        row.update(summary(arr, confidence=confidence))
        point, low, high = stratified_bootstrap_ci(arr, iqm, reps=reps, confidence=confidence, seed=seed)
        row.update({"iqm": point, "iqm_low": low, "iqm_high": high})
        if name == reference:
            row["vs"] = None
            row.update({k: None for k in _TTEST_KEYS})
            row.update({"poi": None, "poi_low": None, "poi_high": None})
        else:
            row["vs"] = reference
            row.update(t_test(ref, arr))
            p, pl, ph = probability_of_improvement_ci(ref, arr, reps=reps, confidence=confidence, seed=seed)
            row.update({"poi": p, "poi_low": pl, "poi_high": ph})
        rows.append(row)
    return rows


def _format_cell(value: Any, fmt: str) -> str:
    if value is None:
        return "–"
    if isinstance(value, (bool, np.bool_)):
        return "yes" if value else "no"
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    if isinstance(value, (float, np.floating)):
        v = float(value)
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return format(v, fmt)
    if isinstance(value, (tuple, list)) and value and all(isinstance(v, (int, float, np.number)) for v in value):
        return "(" + ", ".join(_format_cell(v, fmt) for v in value) + ")"
    return str(value).replace("|", "\\|").replace("\n", " ")


def format_markdown_table(
    rows: Sequence[Mapping[str, Any]],
    columns: Sequence[str | tuple[str, str]] | None = None,
    floatfmt: str | Mapping[str, str] = ".4g",
) -> str:
    """Render ``rows`` (dicts) as a GitHub-flavoured markdown table.

    Parameters
    ----------
    rows:
        Sequence of mappings (e.g. the output of :func:`compare`).
    columns:
        Keys to show, in order; each either a key or a ``(key, header)`` pair. Default: keys of the
        first row. Missing keys and ``None`` render as "–".
    floatfmt:
        ``format()`` spec for floats, or a mapping ``key -> spec`` (keys not in it use ".4g").
        Ints print as ints, bools as yes/no, NaN/inf as nan/inf, numeric tuples as "(a, b)".

    Returns
    -------
    The table as a string ending without a trailing newline.
    """
    rows = list(rows)
    if columns is None:
        if not rows:
            raise ValueError("columns: must be given when rows is empty")
        columns = list(rows[0].keys())
    cols: list[tuple[str, str]] = []
    for col in columns:
        if isinstance(col, str):
            cols.append((col, col))
        elif isinstance(col, (tuple, list)) and len(col) == 2:
            cols.append((str(col[0]), str(col[1])))
        else:
            raise ValueError(f"columns: entries must be a key or a (key, header) pair, got {col!r}")
    if not cols:
        raise ValueError("columns: is empty")
    if isinstance(floatfmt, Mapping):
        fmts = {key: floatfmt.get(key, ".4g") for key, _ in cols}
    elif isinstance(floatfmt, str):
        fmts = {key: floatfmt for key, _ in cols}
    else:
        raise ValueError(f"floatfmt: must be a format string or a mapping, got {floatfmt!r}")
    header = "| " + " | ".join(_format_cell(h, "") for _, h in cols) + " |"
    sep = "|" + "|".join("---" for _ in cols) + "|"
    lines = [header, sep]
    for row in rows:
        lines.append("| " + " | ".join(_format_cell(row.get(key), fmts[key]) for key, _ in cols) + " |")
    return "\n".join(lines)
