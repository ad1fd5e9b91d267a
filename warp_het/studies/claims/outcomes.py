"""One outcome per test kind, from per-seed values: Welch, paired and one-sample t, the exact rank
test and the spread test (`warp_het.studies.stats`), each with its effect size and 95% CI in the
evidence line. Values come in seed order with None for a run that is missing."""

from __future__ import annotations

import math

import numpy as np

from warp_het.studies import stats
from warp_het.studies.claims.verdicts import Outcome
from warp_het.studies.reports.markdown import fmt, fmt_steps


def planned(report: dict, types: int) -> int:
    """Seeds planned for a type setup (`--seeds-for` may cut them)."""
    o = report["options"]
    return int((o.get("seeds_for") or {}).get(str(types), len(o["seeds"])))


def present(values: list | None) -> list[float]:
    return [float(v) for v in (values or []) if v is not None and not (isinstance(v, float) and math.isnan(v))]


def mean_sd(values: list[float], spec: str = ".1f") -> str:
    if not values:
        return "–"
    if len(values) < 2:
        return f"{fmt(values[0], spec)} (n = 1)"
    return f"{fmt(float(np.mean(values)), spec)} ± {fmt(float(np.std(values, ddof=1)), spec)}"


def missing(setup: str, why: str) -> Outcome:
    """Too few runs so far to test: interim (the study's report exists, so its runs are planned)."""
    return Outcome(setup, f"{setup}: {why}", complete=False)


def welch(setup: str, a: list, b: list, names: tuple[str, str], plan: int, higher: bool = True) -> Outcome:
    """Welch t of a vs b (two-sided), the claim: a higher (or lower, `higher` False)."""
    x, y = present(a), present(b)
    if len(x) < 2 or len(y) < 2:
        return missing(setup, f"too few seeds ({names[0]} n = {len(x)}, {names[1]} n = {len(y)})")
    t = stats.t_test(x, y)
    line = (f"{setup}: {names[0]} {mean_sd(x)} vs {names[1]} {mean_sd(y)} (n = {len(x)}, {len(y)}); Δ = "
            f"{fmt(t['mean_diff'])} [95% CI {fmt(t['ci_low'])}, {fmt(t['ci_high'])}], Hedges g = {fmt(t['hedges_g'], '.2f')}, "
            f"Welch t = {fmt(t['welch_t'], '.2f')}")
    return Outcome(setup, line, p=t["welch_p"], direction=(t["mean_diff"] > 0) == higher,
                   n=min(len(x), len(y)), complete=min(len(x), len(y)) >= plan)


def paired(setup: str, a: list, b: list, names: tuple[str, str], plan: int, unit: str = "per 1000 steps") -> Outcome:
    """Paired t of a vs b over the seeds where both exist (two-sided), the claim: a higher."""
    pairs = [(x, y) for x, y in zip(a or [], b or []) if x is not None and y is not None]
    if len(pairs) < 2:
        return missing(setup, "too few seeds")
    x, y = np.array(pairs, float).T
    t = stats.paired_t_test(x, y)
    line = (f"{setup}: {names[0]} {fmt(float(x.mean()))} vs {names[1]} {fmt(float(y.mean()))} {unit} (n = {len(x)} "
            f"pairs); Δ = {fmt(t['mean_diff'])} [95% CI {fmt(t['ci_low'])}, {fmt(t['ci_high'])}], d_z = "
            f"{fmt(t['d_z'], '.2f')}")
    return Outcome(setup, line, p=t["p"], direction=t["mean_diff"] > 0, n=len(x), complete=len(x) >= plan)


def above_zero(setup: str, values: list, what: str, plan: int, spec: str = ".2f", unit: str = "s") -> Outcome:
    """One-sample t, one-sided: the mean of `values` above 0."""
    x = present(values)
    if len(x) < 2:
        return missing(setup, f"{what}: too few seeds")
    t = stats.one_sample_t_test(x)
    line = (f"{setup}: {what} {fmt(t['mean'], spec)} {unit} [95% CI {fmt(t['ci_low'], spec)}, "
            f"{fmt(t['ci_high'], spec)}] (n = {len(x)}), one-sided t = {fmt(t['t'], '.2f')}")
    return Outcome(setup, line, p=t["p"], direction=t["mean"] > 0, n=len(x), complete=len(x) >= plan)


def _as_rank_values(values: list) -> list[float]:
    return [math.inf if v == "never" else float(v) for v in values if v is not None]


def rank(setup: str, a: list, b: list, names: tuple[str, str], plan: int, alternative: str = "two-sided",
         steps: bool = True) -> Outcome:
    """Exact Mann–Whitney of a vs b, the claim: a smaller ("never"/inf ranks last)."""
    x, y = _as_rank_values(a or []), _as_rank_values(b or [])
    if len(x) < 2 or len(y) < 2:
        return missing(setup, f"too few seeds ({names[0]} n = {len(x)}, {names[1]} n = {len(y)})")
    r = stats.rank_test(x, y, alternative=alternative)
    low, high = r["p_a_smaller_low"], r["p_a_smaller_high"]
    show = fmt_steps if steps else (lambda v: fmt(v, ".3f"))
    reach = (lambda v: sum(map(math.isfinite, v)))
    line = (f"{setup}: median {names[0]} {show(r['median_a']) if math.isfinite(r['median_a']) else '–'} "
            f"({reach(x)}/{len(x)} {'reach it' if steps else 'with interactions'}) vs {names[1]} "
            f"{show(r['median_b']) if math.isfinite(r['median_b']) else '–'} ({reach(y)}/{len(y)}); "
            f"P({names[0]} lower) = {fmt(r['p_a_smaller'], '.2f')} (95% bootstrap CI {fmt(low, '.2f')}, {fmt(high, '.2f')}), "
            f"U = {fmt(r['u'], 'g')}, "
            f"{'one' if alternative != 'two-sided' else 'two'}-sided exact")
    return Outcome(setup, line, p=r["p"], p_min=r["p_min"], direction=r["p_a_smaller"] > 0.5,
                   n=min(len(x), len(y)), complete=min(len(x), len(y)) >= plan)


def spread(setup: str, a: list, b: list, names: tuple[str, str], plan: int) -> Outcome:
    """Brown–Forsythe spread test, one-sided: a's spread over seeds smaller than b's."""
    x, y = present(a), present(b)
    if len(x) < 2 or len(y) < 2:
        return missing(setup, f"too few seeds ({names[0]} n = {len(x)}, {names[1]} n = {len(y)})")
    r = stats.spread_test(x, y)
    line = (f"{setup}: SD {names[0]} {fmt(r['sd_a'])} vs {names[1]} {fmt(r['sd_b'])} (n = {len(x)}, {len(y)}); "
            f"mean |deviation from median| {fmt(r['mad_a'])} vs {fmt(r['mad_b'])}; SD ratio "
            f"{fmt(r['sd_ratio'], '.2f')} (95% CI {fmt(r['ratio_low'], '.2f')}, {fmt(r['ratio_high'], '.2f')}); Brown–Forsythe "
            f"F p (two-sided) {fmt(r['brown_forsythe_p'], '.3g')}; permutation one-sided")
    return Outcome(setup, line, p=r["p"], p_min=r["p_min"], direction=r["mad_a"] < r["mad_b"],
                   n=min(len(x), len(y)), complete=min(len(x), len(y)) >= plan)


def criterion(setup: str, holds: bool | None, line: str, n: int, plan: int) -> Outcome:
    """A rule without a p-value (a count over seeds)."""
    if holds is None:
        return missing(setup, line)
    return Outcome(setup, line, holds=bool(holds), n=n, complete=n >= plan)
