"""`warp_het.studies.power`: the analytic t power against brute-force Monte Carlo, the Brown–Forsythe
simulation against the earlier audit's figure, the vectorised permutation p against `stats`', the
recording wrappers (restored, also on an exception; the samples they record give the judged p back),
and the section over the committed reports."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from scipy import stats as sps

from warp_het.sim.presets import WORLDS
from warp_het.studies import power, stats
from warp_het.studies.claims import outcomes as oc
from warp_het.studies.claims import verdicts
from warp_het.studies.claims.reproduction import CLAIMS, STUDIES
from warp_het.studies.summaries import load_report

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "results"
ALPHA = 0.05
TRIALS = 20_000
"""Monte Carlo trials of the t tests: SE of a power near 0.5 is 0.35 points."""


# ----------------------------------------------------------------------------- analytic power vs Monte Carlo


def test_two_sample_power_matches_a_monte_carlo_welch_test():
    """Welch's test on normal arms (equal SDs, n = 7 each) at true d = 1.3: the fraction with p < α
    and a above b is the noncentral-t power (Student's df) within 2 points (Welch's df are a little
    smaller, so it is a little lower)."""
    rng = np.random.default_rng(1)
    d, n = 1.3, 7
    a, b = rng.normal(d, 1.0, (TRIALS, n)), rng.normal(0.0, 1.0, (TRIALS, n))
    res = sps.ttest_ind(a, b, axis=1, equal_var=False)
    simulated = float(np.mean((res.pvalue < ALPHA) & (res.statistic > 0)))
    analytic = power.t_power(d, n, n)
    assert 0.5 < analytic < 0.7
    assert abs(simulated - analytic) < 0.02, (simulated, analytic)


def test_unequal_arms_and_the_claimed_tail_only():
    rng = np.random.default_rng(2)
    d, n_a, n_b = 1.0, 9, 6
    a, b = rng.normal(d, 1.0, (TRIALS, n_a)), rng.normal(0.0, 1.0, (TRIALS, n_b))
    res = sps.ttest_ind(a, b, axis=1, equal_var=True)  # Student: the noncentral t is its exact power
    assert abs(float(np.mean((res.pvalue < ALPHA) & (res.statistic > 0))) - power.t_power(d, n_a, n_b)) < 0.015
    assert power.t_power(0.0, 7, 7) == pytest.approx(ALPHA / 2, abs=1e-9)
    assert power.t_power(-1.0, 7, 7) < ALPHA / 2
    assert power.t_power(0.0, 7, None, sided="one") == pytest.approx(ALPHA, abs=1e-9)


def test_paired_power_matches_a_monte_carlo_paired_t():
    """Paired t over 7 pairs at true d_z = 0.9 (two-sided, claimed tail): exact up to Monte Carlo error."""
    rng = np.random.default_rng(3)
    d, n = 0.9, 7
    base = rng.normal(0.0, 3.0, (TRIALS, n))  # the pairs share a seed effect; only the differences matter
    a, b = base + rng.normal(d, 1.0, (TRIALS, n)), base + rng.normal(0.0, 0.0, (TRIALS, n))
    res = sps.ttest_rel(a, b, axis=1)
    simulated = float(np.mean((res.pvalue < ALPHA) & (res.statistic > 0)))
    analytic = power.t_power(d, n)
    assert 0.4 < analytic < 0.7
    assert abs(simulated - analytic) < 0.015, (simulated, analytic)


def test_one_sided_one_sample_power_matches_a_monte_carlo():
    rng = np.random.default_rng(4)
    d, n = 0.7, 7
    x = rng.normal(d, 1.0, (TRIALS, n))
    res = sps.ttest_1samp(x, 0.0, axis=1, alternative="greater")
    simulated = float(np.mean(res.pvalue < ALPHA))
    assert abs(simulated - power.t_power(d, n, sided="one")) < 0.015


def test_huge_effects_give_power_one_not_nan():
    assert power.t_power(80.0, 7, 7) == pytest.approx(1.0)
    assert power.t_power(90.0, 7) == pytest.approx(1.0)
    assert power.t_power(-80.0, 7, 7) == pytest.approx(0.0, abs=1e-12)
    with pytest.raises(ValueError):
        power.t_power(1.0, 1, 7)


# ----------------------------------------------------------------------------- simulated power


def test_brown_forsythe_power_at_sd_ratio_half_is_near_the_audits_26_percent():
    """n = 7 vs 7, SD ratio 0.5, one-sided exact Brown–Forsythe at α = 0.05: an earlier audit put the
    power at about 26%. 4000 draws (SE 0.7 points); tolerance ±4 points around 26%."""
    found = power.spread_power(0.5, 1.0, 7, 7, draws=4000, seed=11)
    assert 0.22 <= found <= 0.30, found
    assert power.spread_power(1.0, 1.0, 7, 7, draws=1000) < 0.09  # no difference: about α
    assert power.spread_power(0.1, 1.0, 7, 7, draws=1000) > 0.9


def test_rank_power_by_resampling():
    fast, slow = np.arange(7.0), np.arange(7.0) + 100.0
    assert power.rank_power(fast, slow, "two-sided", draws=500) == 1.0
    assert power.rank_power(slow, fast, "two-sided", draws=500) == 0.0  # against the claim: never holds
    assert power.rank_power(fast, [math.inf] * 7, "less", draws=500) == 1.0  # "never" ranks last
    same = power.rank_power(fast, fast + 0.5, "less", draws=1000)
    assert same < 0.2
    assert power.rank_power(fast, fast + 0.5, "less", draws=1000) == same  # seeded


@pytest.mark.parametrize("case", range(12))
def test_vectorised_permutation_p_equals_stats(case):
    """`rank_p` / `spread_p` give `stats.rank_test` / `stats.spread_test`'s exact p, with ties (integer
    values), inf (never reached) and unequal n."""
    rng = np.random.default_rng(100 + case)
    n_a, n_b = (7, 7) if case < 6 else tuple(int(v) for v in rng.integers(3, 9, 2))
    if case % 3 == 0:
        a, b = rng.integers(0, 4, n_a).astype(float), rng.integers(0, 4, n_b).astype(float)
    else:
        a, b = rng.normal(0.0, 1.0, n_a), rng.normal(0.7, 2.0, n_b)
    for alternative in ("two-sided", "less", "greater"):
        assert power.rank_p(a, b, alternative)[0] == pytest.approx(stats.rank_test(a, b, alternative)["p"], abs=1e-12)
    assert power.spread_p(a, b)[0] == pytest.approx(stats.spread_test(a, b)["p"], abs=1e-12)
    never = a.copy()
    never[: 1 + case % 2] = math.inf
    assert power.rank_p(never, b, "two-sided")[0] == pytest.approx(stats.rank_test(never, b)["p"], abs=1e-12)


def test_permutation_p_edge_cases():
    inf = [math.inf] * 4
    assert power.rank_p(inf, inf)[0] == stats.rank_test(inf, inf)["p"] == 1.0
    flat = [2.0] * 5
    assert power.spread_p(flat, flat)[0] == stats.spread_test(flat, flat)["p"] == 1.0
    batch = power.rank_p(np.arange(14.0).reshape(2, 7), np.arange(14.0).reshape(2, 7)[::-1] + 20, "less")
    assert batch.shape == (2,) and np.all(batch == 1 / math.comb(14, 7))


def test_degenerate_samples_give_no_power_and_a_reason():
    const = np.full(7, 3.0)
    cases = [power.Sample("welch", (const, const.copy()), ("a", "b"), {"higher": True}),
             power.Sample("paired", (np.full(7, 2.0),), ("a", "b")),
             power.Sample("above_zero", (const,), ("w",)),
             power.Sample("rank", (const, const.copy()), ("a", "b"), {"alternative": "less"}),
             power.Sample("spread", (const, np.arange(7.0)), ("a", "b")),
             power.Sample("welch", (np.array([1.0]), np.arange(7.0)), ("a", "b"), {"higher": True})]
    for sample in cases:
        found = power.outcome_power(sample)
        assert found.power is None and found.reason, sample.kind
    row = power._power_text(None, "all values equal")
    assert row == "– (all values equal)"


# ----------------------------------------------------------------------------- recording


def test_recording_wraps_and_restores_even_on_an_exception():
    originals = {k: getattr(oc, k) for k in power.KINDS}
    with pytest.raises(RuntimeError):
        with power.recording() as recorder:
            assert all(getattr(oc, k) is not originals[k] for k in power.KINDS)
            o = oc.welch("2-type", [1.0, 2.0, 3.0, None], [0.0, 0.5, 1.0], ("A", "B"), 3, higher=False)
            sample = recorder.get(o)
            assert sample.kind == "welch" and sample.options == {"higher": False}
            assert list(sample.arms[0]) == [1.0, 2.0, 3.0] and o.p == stats.t_test([1, 2, 3], [0, 0.5, 1])["welch_p"]
            r = oc.rank("2-type", [1, "never", None], [2, 3], ("A", "B"), 2, alternative="less")
            assert list(recorder.get(r).arms[0]) == [1.0, math.inf] and recorder.get(r).options["alternative"] == "less"
            p = oc.paired("2-type", [3.0, None, 5.0, 4.0], [1.0, 2.0, 2.0, None], ("A", "B"), 2)
            assert list(recorder.get(p).arms[0]) == [2.0, 3.0]
            assert recorder.get(verdicts.Outcome("x", "x")) is None  # not built inside
            raise RuntimeError("a claim failing mid-judging")
    assert all(getattr(oc, k) is originals[k] for k in power.KINDS)
    with power.recording():
        pass
    assert all(getattr(oc, k) is originals[k] for k in power.KINDS)


def _p_from(sample: power.Sample) -> float:
    """The outcome's p, recomputed from the recorded samples alone."""
    if sample.kind == "welch":
        return stats.t_test(*sample.arms)["welch_p"]
    if sample.kind == "paired":
        return stats.paired_t_test(sample.arms[0], np.zeros(len(sample.arms[0])))["p"]
    if sample.kind == "above_zero":
        return stats.one_sample_t_test(sample.arms[0])["p"]
    if sample.kind == "rank":
        return float(power.rank_p(*sample.arms, sample.options["alternative"])[0])
    return float(power.spread_p(*sample.arms)[0])


def _committed_worlds() -> list[str]:
    return [w for w in WORLDS if any(load_report(RESULTS, w, s) for s in STUDIES)]


def test_recorded_samples_give_back_the_judged_p_on_the_committed_reports():
    world = _committed_worlds()[0]
    checked = set()
    for claim in CLAIMS:
        report = load_report(RESULTS, world, claim.text.study)
        if report is None:
            continue
        with power.recording() as recorder:
            rows = claim.judge(report)
        for r in rows:
            for o in r.outcomes:
                sample = recorder.get(o)
                if sample is None or o.p is None:
                    continue
                assert _p_from(sample) == pytest.approx(o.p, rel=1e-6, abs=1e-12), (r.rule.id, o.setup)
                assert min(len(a) for a in sample.arms) == o.n
                checked.add(sample.kind)
    assert checked == set(power.KINDS)


# ----------------------------------------------------------------------------- the section on the committed reports


@pytest.fixture(scope="module")
def committed_rows():
    return power.power_rows(RESULTS)


def test_power_rows_cover_every_deciding_p_valued_outcome_of_both_worlds(committed_rows):
    worlds = _committed_worlds()
    assert set(worlds) == set(WORLDS)  # both worlds have committed reports
    expected = []
    for world in worlds:
        for claim in CLAIMS:
            report = load_report(RESULTS, world, claim.text.study)
            if report is None:
                continue
            rows = claim.judge(report)
            verdicts.judge(rows)
            expected += [(world, r.rule.id, o.setup, o.p, o.status) for r in rows if r.deciding for o in r.outcomes
                         if o.known and o.p is not None]
    got = [(r["world"], r["test"], r["setup"], r["p"], r["status"]) for r in committed_rows]
    assert got == expected
    assert {r["world"] for r in committed_rows} == set(WORLDS)
    for r in committed_rows:
        assert (r["power"] is None and r["reason"]) or 0.0 <= r["power"] <= 1.0, r
        assert r["n"] >= 2


def test_power_lines_render_one_table_line_per_row(committed_rows):
    lines = power.render_power(committed_rows)
    assert lines[0] == "## Power of the deciding tests at their n"
    table = [line for line in lines if line.startswith("| ") and not line.startswith("| world") and "---" not in line]
    assert len(table) == len(committed_rows)
    assert "not detectable here" in lines[2] and "before Holm" in lines[2]
    assert all(line.count("|") == 8 for line in table)


def test_missing_reports_give_an_empty_section(tmp_path):
    assert power.power_rows(tmp_path) == []
    assert any("no deciding test" in line for line in power.power_lines(tmp_path))
