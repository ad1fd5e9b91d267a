"""Ordinary least squares with the textbook standard errors, t-tests and confidence intervals.

Used by the type-scaling report: every run's reward regressed on encoding x number of types
(`interaction_fit`), so the question "does the STE - one-hot gap change with N?" is one
coefficient tested on all the seeds, not a trend fitted through a handful of means.
"""

from __future__ import annotations

import math
from typing import Any, Sequence

import numpy as np
from scipy import stats as sps

INTERACTION_TERMS = ("intercept", "indicator", "x", "indicator:x")
"""Default coefficient names of `interaction_fit`, in the order of `interaction_design`'s columns."""


def _as_float(values: Any, name: str, ndim: int) -> np.ndarray:
    """`values` as a finite float64 array of `ndim` dimensions, or ValueError naming `name`."""
    try:
        arr = np.asarray(values, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name}: could not convert to a float array ({exc})") from exc
    if arr.ndim != ndim:
        raise ValueError(f"{name}: expected a {ndim}-D array, got shape {arr.shape}")
    if arr.size == 0:
        raise ValueError(f"{name}: is empty (shape {arr.shape})")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name}: contains non-finite values (NaN or inf)")
    return arr


def ols(design: Any, response: Any, names: Sequence[str] | None = None, confidence: float = 0.95) -> dict:
    """Least-squares fit of `response` [rows] on the columns of `design` [rows, coefficients].

    The design is used as given: include a column of ones for an intercept. Coefficients come
    from `numpy.linalg.lstsq`; their covariance is s^2 (X'X)^-1 with s^2 = RSS / (rows -
    coefficients), the residual degrees of freedom `df`; `t` = estimate / se, two-sided `p` and
    the `confidence` interval estimate -/+ t_{(1+c)/2, df} se from Student's t with `df`.

    Returns `n`, `df`, `rss`, `sigma` (s), `r2` (NaN for a constant response), `confidence`, and
    `coefficients`: {name: {estimate, se, t, p, ci_low, ci_high}} in column order (names default
    to "x0", "x1", ...). An exact fit has se 0: t is +/-inf and p 0 (NaN for an estimate of 0).
    ValueError: non-finite input, mismatched shapes, no more rows than coefficients (no
    residual df), linearly dependent columns, or a confidence outside (0, 1).
    """
    x = _as_float(design, "design", 2)
    y = _as_float(response, "response", 1)
    rows, k = x.shape
    if y.shape[0] != rows:
        raise ValueError(f"response: has {y.shape[0]} values but design has {rows} rows")
    if rows <= k:
        raise ValueError(f"design: needs more rows than coefficients to estimate the residual variance, "
                         f"got {rows} rows for {k} coefficients")
    names = [f"x{i}" for i in range(k)] if names is None else list(names)
    if len(names) != k or len(set(names)) != k:
        raise ValueError(f"names: need {k} distinct names (one per design column), got {names!r}")
    c = float(confidence) if isinstance(confidence, (int, float)) and not isinstance(confidence, bool) else math.nan
    if not 0.0 < c < 1.0:
        raise ValueError(f"confidence: must be a number in (0, 1), got {confidence!r}")
    beta, _, rank, _ = np.linalg.lstsq(x, y, rcond=None)
    if rank < k:
        raise ValueError(f"design: its {k} columns are linearly dependent (rank {rank}); e.g. a predictor that is "
                         f"constant over the rows, or an interaction without both of its groups")
    resid = y - x @ beta
    df = rows - k
    rss = float(resid @ resid)
    sigma2 = rss / df
    pinv = np.linalg.pinv(x)
    se = np.sqrt(np.maximum(np.diag(pinv @ pinv.T), 0.0) * sigma2)  # (X'X)^-1 = X^+ X^+' for full column rank
    with np.errstate(divide="ignore", invalid="ignore"):
        t = beta / se
    p = np.where(np.isnan(t), np.nan, 2.0 * sps.t.sf(np.abs(t), df))
    half = float(sps.t.ppf(0.5 * (1.0 + c), df)) * se
    tss = float(np.sum((y - y.mean()) ** 2))
    coefficients = {name: {"estimate": float(b), "se": float(s), "t": float(tt), "p": float(pp),
                           "ci_low": float(b - h), "ci_high": float(b + h)}
                    for name, b, s, tt, pp, h in zip(names, beta, se, t, p, half)}
    return {"n": int(rows), "df": int(df), "rss": rss, "sigma": math.sqrt(sigma2),
            "r2": 1.0 - rss / tss if tss > 0.0 else math.nan, "confidence": c, "coefficients": coefficients}


def interaction_design(indicator: Any, x: Any) -> np.ndarray:
    """The design [rows, 4] of y ~ indicator * x: columns 1, indicator, x, indicator * x.

    `indicator`: 0/1 per row (e.g. 1 for STE, 0 for one-hot); `x`: a number per row (e.g. the
    number of robot types N). The coefficient of indicator * x is how much the indicator's effect
    changes per unit of x (the difference of the two groups' slopes in x)."""
    d = _as_float(indicator, "indicator", 1)
    v = _as_float(x, "x", 1)
    if d.shape != v.shape:
        raise ValueError(f"indicator and x: need one value each per row, got {d.size} and {v.size}")
    if not np.all((d == 0.0) | (d == 1.0)):
        raise ValueError(f"indicator: must be 0 or 1 in every row, got {sorted(set(d.tolist()))}")
    return np.column_stack([np.ones_like(v), d, v, d * v])


def interaction_fit(indicator: Any, x: Any, response: Any, names: Sequence[str] = INTERACTION_TERMS,
                    confidence: float = 0.95) -> dict:
    """`ols` of `response` on `interaction_design(indicator, x)`: intercept, indicator, x and their
    interaction, named by `names` in that order."""
    return ols(interaction_design(indicator, x), response, names=names, confidence=confidence)
