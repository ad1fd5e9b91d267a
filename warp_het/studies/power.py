"""The power of each deciding test at its n, for the effect it saw: which "not reproduced" reads "not
detectable here" rather than "no effect".

The samples. Power is computed from exactly the per-seed values each deciding test was judged on. The
claims code (`warp_het/studies/claims/`, with `stats.py`) is frozen for the registered replication, so
it cannot be changed to hand its samples out; and rebuilding them here from the reports would be a second
copy of its selection rules (which seeds, which arm, "never" as inf) that could drift from the judged one.
Instead `recording()` temporarily replaces the outcome builders on the `claims.outcomes` module
(`welch`, `paired`, `above_zero`, `rank`, `spread`; the claim modules call them as `oc.welch(...)`) by
wrappers that call the original unchanged and file the `Outcome` it returns, by identity, with the
samples it was built from (reduced as the builder reduces them: missing seeds dropped, pairs where both
exist, "never" → inf) and its options (`higher`, `alternative`, arm names). The originals are put back
in a `finally`, whatever happens. Inside it, every claim is judged as `claims.reproduction` judges it
(`claim.judge(report)`, then `verdicts.judge(rows)` for Holm and the statuses), so each deciding outcome
found in the rows is the very one REPRODUCTION.md shows, with its samples beside it. Not thread-safe:
nothing else may judge claims while it is active.

The power, per deciding outcome with a p-value, at its n and α = `ALPHA` before Holm (Holm's adjusted
level is lower, so the power the row actually faced is lower still). It is the probability that the
test gives p < α *and* the effect goes the claimed way, if the true effect were the one seen:

* Welch t: Hedges' g of the two arms (pooled SD, as in the evidence line), two-sided, power from the
  noncentral t with df n_a + n_b − 2 (as `stats.detectable_effect`; Welch's df differ a little), the
  claimed tail only (at no effect that is α/2).
* paired t: d_z = mean / SD of the differences, two-sided, noncentral t with df n − 1.
* one-sample t (one-sided, mean above 0): d = mean / SD, noncentral t with df n − 1.
* rank (exact Mann–Whitney): simulated. Each arm's observed values are resampled with replacement (n
  each; inf, "never reached", stays inf), the exact rank test with the same alternative applied, and the
  fraction of `DRAWS` draws with p < α (and, two-sided, the claimed arm lower) is the power.
* spread (Brown–Forsythe, one-sided exact permutation): simulated with normal samples whose SDs are the
  arms' observed SDs (n each), the same permutation p, fraction of `DRAWS` draws below α.

Both simulations compute the exact permutation p of `stats.rank_test` / `stats.spread_test` themselves,
vectorised over the draws (`rank_p`, `spread_p`: the same splits, statistic and tolerance as
`scipy.stats.permutation_test`; the tests hold them equal to the stats functions, which also compute
bootstrap intervals and are too slow to call thousands of times). The random generator is seeded
(`SEED`), so the section is the same every time it is built.

For the t rows the power at the observed effect is a function of the observed p (about 50% where p ≈ α):
it restates the evidence on the scale of detectability rather than adding any. Degenerate samples
(an arm or the differences constant, all values equal) get no power ("–") and the reason.
"""

from __future__ import annotations

import functools
import inspect
import itertools
import math
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy import stats as sps

from warp_het.sim.presets import WORLDS
from warp_het.studies import stats
from warp_het.studies.claims import outcomes as oc
from warp_het.studies.claims import verdicts
from warp_het.studies.claims.reproduction import CLAIMS, STUDIES
from warp_het.studies.claims.verdicts import FAILS, Outcome
from warp_het.studies.reports.groups import ALPHA
from warp_het.studies.reports.markdown import fmt
from warp_het.studies.summaries import load_report

KINDS = ("welch", "paired", "above_zero", "rank", "spread")
"""The outcome builders of `claims.outcomes` that `recording` wraps (the ones that give a p-value)."""
KIND_NAMES = {"welch": "Welch t", "paired": "paired t", "above_zero": "one-sample t", "rank": "rank (exact)",
              "spread": "Brown–Forsythe spread"}
DRAWS = 2000
"""Simulated draws per rank or spread outcome (Monte Carlo SE ≤ 1.1 points of power)."""
SEED = 20261226
"""The seed of every simulation (one fresh generator per outcome, so each is independent of the others)."""
LOW_POWER = 0.5
"""Below this, a failed row reads "not detectable here" rather than "no effect"."""
_RANDOM_SPLITS = 20_000
"""Past `stats.EXACT_MAX_SPLITS` splits, this many random ones (stats itself then samples 100,000)."""


# ----------------------------------------------------------------------------- recording the samples


@dataclass
class Sample:
    """What one outcome builder was given, reduced as it reduces it."""

    kind: str
    arms: tuple[np.ndarray, ...]
    """welch, rank, spread: (a, b); paired: (a − b,) over the pairs; above_zero: (values,)."""
    names: tuple[str, ...] = ()
    options: dict = field(default_factory=dict)
    """welch: {"higher"}; rank: {"alternative"}."""


def _rank_values(values) -> np.ndarray:
    return np.array([math.inf if v == "never" else float(v) for v in (values or []) if v is not None], float)


def _sample(kind: str, args: dict) -> Sample:
    if kind == "paired":
        pairs = [(x, y) for x, y in zip(args["a"] or [], args["b"] or []) if x is not None and y is not None]
        d = np.array([float(x) - float(y) for x, y in pairs], float)
        return Sample(kind, (d,), tuple(args["names"]))
    if kind == "above_zero":
        return Sample(kind, (np.array(oc.present(args["values"]), float),), (args["what"],))
    if kind == "rank":
        return Sample(kind, (_rank_values(args["a"]), _rank_values(args["b"])), tuple(args["names"]),
                      {"alternative": args["alternative"]})
    a, b = np.array(oc.present(args["a"]), float), np.array(oc.present(args["b"]), float)
    return Sample(kind, (a, b), tuple(args["names"]), {"higher": args["higher"]} if kind == "welch" else {})


class Recorder:
    """The outcomes built while `recording` was active, each with its `Sample`, found by identity."""

    def __init__(self) -> None:
        self._by_id: dict[int, tuple[Outcome, Sample]] = {}

    def add(self, outcome: Outcome, sample: Sample) -> None:
        self._by_id[id(outcome)] = (outcome, sample)  # the outcome is kept, so its id stays its own

    def get(self, outcome: Outcome) -> Sample | None:
        found = self._by_id.get(id(outcome))
        return found[1] if found is not None and found[0] is outcome else None

    def __len__(self) -> int:
        return len(self._by_id)


@contextmanager
def recording() -> Iterator[Recorder]:
    """Within it, `claims.outcomes`' builders record what every outcome was built from (module
    docstring); the originals are restored on leaving, also on an exception."""
    recorder = Recorder()
    originals = {kind: getattr(oc, kind) for kind in KINDS}

    def wrap(kind: str, builder):
        signature = inspect.signature(builder)

        @functools.wraps(builder)
        def recorded(*args, **kwargs):
            outcome = builder(*args, **kwargs)
            bound = signature.bind(*args, **kwargs)
            bound.apply_defaults()
            recorder.add(outcome, _sample(kind, bound.arguments))
            return outcome
        return recorded

    try:
        for kind, builder in originals.items():
            setattr(oc, kind, wrap(kind, builder))
        yield recorder
    finally:
        for kind, builder in originals.items():
            setattr(oc, kind, builder)


# ----------------------------------------------------------------------------- analytic power (t tests)


def _nct_sf(crit: float, df: float, nc: float) -> float:
    value = float(sps.nct.sf(crit, df, nc))
    if not math.isfinite(value):
        value = 1.0 if nc > crit else 0.0
    return min(1.0, max(0.0, value))


def t_power(d: float, n_a: int, n_b: int | None = None, alpha: float = ALPHA, sided: str = "two") -> float:
    """The probability that a t-test at level `alpha` gives p < alpha with the effect on the claimed
    (positive) side when the true standardised effect is `d` (negative: against the claim).

    Two samples (`n_b` given): Cohen's d, df n_a + n_b − 2, noncentrality d·sqrt(n_a n_b / (n_a + n_b)).
    One sample or paired (`n_b` None): d (d_z for differences), df n_a − 1, noncentrality d·sqrt(n_a).
    `sided` "two": the critical t at 1 − α/2, only its upper tail counted; "one": at 1 − α."""
    if n_a < 2 or (n_b is not None and n_b < 2):
        raise ValueError(f"t_power needs >= 2 values a side, got {n_a} and {n_b}")
    if sided not in ("one", "two"):
        raise ValueError(f"sided must be 'one' or 'two', got {sided!r}")
    if not math.isfinite(d):
        raise ValueError(f"t_power needs a finite effect, got {d!r}")
    df = n_a - 1 if n_b is None else n_a + n_b - 2
    scale = math.sqrt(n_a) if n_b is None else math.sqrt(n_a * n_b / (n_a + n_b))
    crit = float(sps.t.ppf(1 - (alpha / 2 if sided == "two" else alpha), df))
    return _nct_sf(crit, df, d * scale)


# ----------------------------------------------------------------------------- exact permutation p, vectorised


@functools.lru_cache(maxsize=8)
def _exact_splits(n: int, k: int) -> np.ndarray:
    """[C(n, k), n] 0/1: every choice of the first group's k places among n; row 0 is places 0..k−1."""
    combos = np.array(list(itertools.combinations(range(n), k)), np.intp)
    out = np.zeros((len(combos), n))
    np.put_along_axis(out, combos, 1.0, axis=1)
    return out


def _splits(n: int, k: int) -> tuple[np.ndarray, bool]:
    if math.comb(n, k) <= stats.EXACT_MAX_SPLITS:
        return _exact_splits(n, k), True
    rng = np.random.default_rng(SEED)
    places = np.argsort(rng.random((_RANDOM_SPLITS, n)), axis=1)[:, :k]
    out = np.zeros((_RANDOM_SPLITS, n))
    np.put_along_axis(out, places, 1.0, axis=1)
    return out, False


def _split_p(pooled: np.ndarray, k: int, alternative: str) -> np.ndarray:
    """Permutation p per row of `pooled` [R, n] whose first group is its first k values, for a statistic
    that increases with the first group's sum at a fixed total (U is the rank sum − k(k+1)/2; a mean
    difference is that sum·(1/k + 1/(n−k)) − total/(n−k)), so the sums are compared directly: over
    every split (the observed one among them), as `scipy.stats.permutation_test` counts, with a
    relative tolerance of 100 eps for values equal in theory but not in rounding."""
    pooled = np.atleast_2d(np.asarray(pooled, float))
    rows, n = pooled.shape
    splits, exact = _splits(n, k)
    adjust = 0 if exact else 1
    out = np.empty(rows)
    chunk = max(1, 4_000_000 // len(splits))
    for start in range(0, rows, chunk):
        part = pooled[start:start + chunk]
        sums = part @ splits.T
        observed = sums[:, :1] if exact else part[:, :k].sum(axis=1, keepdims=True)  # exact: row 0 is observed
        gamma = np.finfo(float).eps * 100 * np.abs(observed)
        less = ((sums <= observed + gamma).sum(axis=1) + adjust) / (len(splits) + adjust)
        if alternative == "less":
            out[start:start + chunk] = less
            continue
        greater = ((sums >= observed - gamma).sum(axis=1) + adjust) / (len(splits) + adjust)
        out[start:start + chunk] = greater if alternative == "greater" else 2 * np.minimum(less, greater)
    return np.clip(out, 0.0, 1.0)


def rank_p(a, b, alternative: str = "two-sided") -> np.ndarray:
    """`stats.rank_test(a, b, alternative)["p"]` for each row of a [R, n_a] and b [R, n_b] (1-D: one
    row): the exact Mann–Whitney p of U of a over b, inf ranking last, ties as midranks."""
    if alternative not in ("two-sided", "less", "greater"):
        raise ValueError(f"alternative must be one of ['two-sided', 'less', 'greater'], got {alternative!r}")
    a, b = np.atleast_2d(np.asarray(a, float)), np.atleast_2d(np.asarray(b, float))
    pooled = np.concatenate([a, b], axis=1)
    ranks = sps.rankdata(pooled, axis=1)  # U = rank sum − k(k+1)/2, ties 1/2 as midranks
    p = _split_p(ranks, a.shape[1], alternative)
    return np.where(np.isinf(pooled).all(axis=1), 1.0, p)


def spread_p(a, b) -> np.ndarray:
    """`stats.spread_test(a, b)["p"]` for each row: one-sided (a's spread smaller), exact permutation
    p of the mean absolute deviation from each group's own median, b's minus a's."""
    a, b = np.atleast_2d(np.asarray(a, float)), np.atleast_2d(np.asarray(b, float))
    da = np.abs(a - np.median(a, axis=1, keepdims=True))
    db = np.abs(b - np.median(b, axis=1, keepdims=True))
    deviations = np.concatenate([db, da], axis=1)
    p = _split_p(deviations, b.shape[1], "greater")
    return np.where((deviations == 0).all(axis=1), 1.0, p)


def _a_lower(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """P(a < b) per row (ties 1/2), as `stats.rank_test`'s `p_a_smaller`."""
    ranks = sps.rankdata(np.concatenate([a, b], axis=1), axis=1)
    k, m = a.shape[1], b.shape[1]
    return 1.0 - (ranks[:, :k].sum(axis=1) - k * (k + 1) / 2) / (k * m)


def rank_power(a, b, alternative: str = "two-sided", draws: int = DRAWS, seed: int = SEED,
               alpha: float = ALPHA) -> float:
    """Each arm resampled with replacement (its own n), the exact rank test with `alternative`: the
    fraction of draws with p < alpha and a lower ("greater": higher; two-sided: lower, the claim)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    rng = np.random.default_rng(seed)
    ra = a[rng.integers(0, len(a), (draws, len(a)))]
    rb = b[rng.integers(0, len(b), (draws, len(b)))]
    lower = _a_lower(ra, rb)
    way = lower < 0.5 if alternative == "greater" else lower > 0.5
    return float(np.mean((rank_p(ra, rb, alternative) < alpha) & way))


def spread_power(sd_a: float, sd_b: float, n_a: int, n_b: int, draws: int = DRAWS, seed: int = SEED,
                 alpha: float = ALPHA) -> float:
    """Normal samples with SDs sd_a, sd_b (n_a, n_b each), the one-sided Brown–Forsythe permutation
    test: the fraction of draws with p < alpha and a's mean absolute deviation below b's."""
    rng = np.random.default_rng(seed)
    a, b = rng.normal(0.0, sd_a, (draws, n_a)), rng.normal(0.0, sd_b, (draws, n_b))
    mad_a = np.abs(a - np.median(a, axis=1, keepdims=True)).mean(axis=1)
    mad_b = np.abs(b - np.median(b, axis=1, keepdims=True)).mean(axis=1)
    return float(np.mean((spread_p(a, b) < alpha) & (mad_a < mad_b)))


# ----------------------------------------------------------------------------- per outcome


@dataclass
class Power:
    effect: str
    """The effect seen, as shown ("g = 1.23")."""
    value: float | None = None
    """Its number (g, d_z, d, P(a lower), SD ratio)."""
    power: float | None = None
    reason: str = ""
    """Why there is no power, or what bounds it."""
    against: bool = False
    """The effect seen goes against the claim."""


def _signed(name: str, value: float, against: bool) -> str:
    return f"{name} = {fmt(value, '.2f')}" + (" (against the claim)" if against else "")


def outcome_power(sample: Sample, outcome: Outcome | None = None) -> Power:
    """The power of one outcome's test at its n for the effect seen (module docstring)."""
    kind, arms = sample.kind, sample.arms
    if kind in ("welch", "rank", "spread") and (len(arms[0]) < 2 or len(arms[1]) < 2):
        return Power("–", reason=f"n < 2 ({len(arms[0])}, {len(arms[1])})")
    if kind in ("paired", "above_zero") and len(arms[0]) < 2:
        return Power("–", reason=f"n < 2 ({len(arms[0])})")
    if kind == "welch":
        a, b = arms
        if np.std(a, ddof=1) == 0 and np.std(b, ddof=1) == 0:
            return Power("–", reason="both arms constant")
        g = stats.t_test(a, b)["hedges_g"]
        claimed = g if sample.options.get("higher", True) else -g
        return Power(_signed("g", g, claimed < 0), g, t_power(claimed, len(a), len(b)), against=claimed < 0)
    if kind in ("paired", "above_zero"):
        x = arms[0]
        sd = float(np.std(x, ddof=1))
        if sd == 0:
            return Power("–", reason="the differences are all equal" if kind == "paired" else "all values equal")
        d = float(np.mean(x)) / sd
        name, sided = ("d_z", "two") if kind == "paired" else ("d", "one")
        return Power(_signed(name, d, d < 0), d, t_power(d, len(x), None, sided=sided), against=d < 0)
    if kind == "rank":
        a, b = arms
        alternative = sample.options.get("alternative", "two-sided")
        pooled = np.concatenate([a, b])
        if np.all(pooled == pooled[0]):
            return Power("–", reason="all values equal")
        lower = float(_a_lower(a[None], b[None])[0])
        claimed_way = lower < 0.5 if alternative == "greater" else lower > 0.5
        against = not claimed_way and lower != 0.5
        name = sample.names[0] if sample.names else "a"
        shown = f"P({name} lower) = {fmt(lower, '.2f')}, resampled" + (" (against the claim)" if against else "")
        found = Power(shown, lower, rank_power(a, b, alternative), against=against)
        if outcome is not None and not outcome.decidable:
            found.reason = f"smallest attainable p at n = {outcome.n} is not below α"
        return found
    if kind == "spread":
        a, b = arms
        sd_a, sd_b = float(np.std(a, ddof=1)), float(np.std(b, ddof=1))
        if sd_a == 0 or sd_b == 0:
            return Power("–", reason="an arm has zero SD")
        ratio = sd_a / sd_b
        shown = f"SD ratio {fmt(ratio, '.2f')}" + (" (against the claim)" if ratio > 1 else "")
        return Power(shown, ratio, spread_power(sd_a, sd_b, len(a), len(b)), against=ratio > 1)
    raise ValueError(f"unknown test kind {kind!r}")


def _n_text(sample: Sample) -> str:
    if sample.kind == "paired":
        return f"{len(sample.arms[0])} pairs"
    if sample.kind == "above_zero":
        return str(len(sample.arms[0]))
    return f"{len(sample.arms[0])} vs {len(sample.arms[1])}"


def _reading(status: str, found: Power, p: float) -> str:
    """The row's status, and for a failed one why: against the claim, low power, or Holm."""
    if status != FAILS or found.power is None:
        return status
    if found.against:
        return f"{status} — the effect seen runs against the claim"
    if found.power < LOW_POWER:
        return f"{status} — not detectable here (power < {LOW_POWER:.0%})"
    if math.isfinite(p) and p < ALPHA:
        return f"{status} — after Holm (raw p < {ALPHA:g})"
    return status


# ----------------------------------------------------------------------------- the section


def power_rows(results_dir: str | Path) -> list[dict]:
    """One row per deciding outcome with a p-value, per world whose report exists, in REPRODUCTION.md's
    order: world, claim, test, kind, setup, n, effect, value, power (None: none, see reason), reason,
    p, p_adj, status, reading."""
    results_dir = Path(results_dir)
    out = []
    for world in WORLDS:
        reports = {s: load_report(results_dir, world, s) for s in STUDIES}
        for claim in CLAIMS:
            report = reports.get(claim.text.study)
            if report is None:
                continue
            with recording() as recorder:
                rows = claim.judge(report)
            verdicts.judge(rows)
            for r in rows:
                if not r.deciding:
                    continue
                for o in r.outcomes:
                    sample = recorder.get(o)
                    if o.p is None or not o.known or sample is None:
                        continue
                    found = outcome_power(sample, o)
                    out.append({"world": world, "claim": claim.key, "test": r.rule.id, "kind": sample.kind,
                                "setup": o.setup, "n": o.n, "n_text": _n_text(sample), "effect": found.effect,
                                "value": found.value, "power": found.power, "reason": found.reason,
                                "against": found.against, "p": o.p, "p_adj": o.p_adj, "status": o.status,
                                "reading": _reading(o.status, found, o.p)})
    return out


def _power_text(power: float | None, reason: str) -> str:
    if power is None:
        return f"– ({reason})"
    shown = "> 99%" if 0.995 <= power < 1 else "< 1%" if 0 < power < 0.005 else f"{power:.0%}"
    return shown + (f" ({reason})" if reason else "")


def power_lines(results_dir: str | Path) -> list[str]:
    """REPRODUCTION.md's section on the power of the deciding tests (`power_rows` as a table)."""
    return render_power(power_rows(results_dir))


def render_power(rows: list[dict]) -> list[str]:
    """The section's lines from `power_rows`' rows."""
    lines = ["## Power of the deciding tests at their n", "",
             f"For every deciding test that gives a p-value: the probability that it finds the effect (p < α = "
             f"{ALPHA:g} with the effect the claimed way) if the true effect were the one seen here, at the seeds "
             "it had. It is computed before Holm's correction; Holm lowers each test's level within its claim, so "
             "the power the row faced is lower still. Welch t: Hedges' g of the two arms, noncentral t with df "
             "n_a + n_b − 2; paired t: d_z of the differences, noncentral t with df n − 1 (both two-sided, only "
             "the claimed tail counts: at no effect the power is α/2); one-sample t: d = mean / SD, one-sided; "
             f"rank tests: each arm's values resampled with replacement ({DRAWS} draws, “never” stays never), the "
             f"same exact test; spread tests: normal samples with the arms' observed SDs ({DRAWS} draws), the same "
             "exact Brown–Forsythe permutation test. Simulations are seeded "
             f"(`warp_het.studies.power.SEED`); the samples are exactly those the claims judged. Rule of thumb: a "
             f"failed row whose power is below {LOW_POWER:.0%} reads “not detectable here” at this n rather than "
             "“no effect”; one whose effect runs against the claim is not rescued by more seeds. For the t rows "
             "the power at the observed effect is a function of the p-value (about 50% where p ≈ α): it restates "
             "the evidence as detectability. A row that adds a condition beyond its test (C5.mean: scratch's mean "
             "below a quarter of the curriculum's) is powered for its test alone.", "",
             f"| world | test | setup | n | effect seen | power (α = {ALPHA:g}, before Holm) | row's result |",
             "| --- | --- | --- | ---: | --- | ---: | --- |"]
    for r in rows:
        lines.append(f"| {r['world']} | `{r['test']}` {KIND_NAMES[r['kind']]} | {r['setup']} | {r['n_text']} | "
                     f"{r['effect']} | {_power_text(r['power'], r['reason'])} | {r['reading']} |")
    if not rows:
        lines.append("| – | no deciding test has been run | | | | | |")
    return lines + [""]


__all__ = ["DRAWS", "KINDS", "Power", "Recorder", "SEED", "Sample", "outcome_power", "power_lines", "power_rows",
           "rank_p", "rank_power", "recording", "render_power", "spread_p", "spread_power", "t_power"]
