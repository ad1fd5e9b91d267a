"""The claim tests on fixed numbers: what makes each verdict, independent of any training run.

Reports are built from per-seed numbers chosen here, in the shape the study reports write them
(`per_seed`, transfer `by_seed`, ...): a transfer that helps and one that does not, Table VI's framing
failing, a scratch seed that learns, col at the random policy's level, Holm at the margin, a 3-vs-3
rank test that cannot be decided, a study still running, and runs of mixed dtypes.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
from scipy import stats as sps

from warp_het.studies import stats
from warp_het.studies.claims import curriculum, encoding, reproduction, rules, verdicts
from warp_het.studies.claims.verdicts import INTERIM, NOT, NOT_RUN, PARTLY, REPRODUCED, combine, judge
from warp_het.studies.reports.groups import group_stats
from warp_het.studies.reports.values import wrong_share


def judged(rows):
    judge(rows)
    return rows


def options(types=(2,), seeds=4, **extra):
    return {"types": list(types), "seeds": list(range(seeds)), "steps_scale": 1.0, **extra}


def transfer(random, transferred, control, tuned, reward=None):
    """A transfer entry's per-seed arms (both metrics alike; cum_reward = `reward` or the same)."""
    arms = {"random": random, "transferred": transferred, "control": control, "tuned": tuned}
    return {"by_seed": {"full_completions": arms, "task_completion": arms, "cum_reward": reward or arms}}


def curriculum_report(seq=None, col=None, seeds=4, **extra):
    rep = {"study": "curriculum_study", "options": options(seeds=seeds), "stages": ["het", "seq", "col"],
           "transfer": {}, "completion": {}, "waiting": {}, "col_units": {}, "cells": {}}
    if seq is not None:
        rep["transfer"]["2/seq"] = seq
    if col is not None:
        rep["transfer"]["2/col"] = col
    rep.update(extra)
    return rep


RANDOM = [40.0, 45.0, 38.0, 50.0]
TRANSFERRED = [300.0, 310.0, 305.0, 290.0]
TUNED = [350.0, 361.0, 352.0, 344.0]


def test_a_transfer_that_helps_reproduces_c3a_and_c3b():
    rep = curriculum_report(transfer(RANDOM, TRANSFERRED, [320.0, 326.0, 317.0, 311.0], TUNED))
    a, b = judged(curriculum.claim_transfer(rep, "seq")), judged(curriculum.claim_refinement(rep, "seq"))
    assert verdicts.claim_verdict(a) == REPRODUCED and [r.verdict for r in b] == [REPRODUCED, REPRODUCED]
    line = b[1].outcomes[0].line
    assert "π_seq 351.8 vs control 318.5" in line and "95% CI" in line and "d_z" in line


def test_fine_tuning_no_better_than_more_het_is_partly_c3b():
    rep = curriculum_report(transfer(RANDOM, TRANSFERRED, [352.0, 360.0, 351.0, 346.0], TUNED))
    rows = judged(curriculum.claim_refinement(rep, "seq"))
    assert [r.verdict for r in rows] == [REPRODUCED, NOT] and verdicts.claim_verdict(rows) == PARTLY


def test_a_transfer_that_does_not_help():
    rep = curriculum_report(transfer(RANDOM, [41.0, 44.0, 39.0, 49.5], [42.0, 47.0, 40.0, 48.0],
                                     [30.0, 35.0, 31.0, 38.0]))
    assert verdicts.claim_verdict(judged(curriculum.claim_transfer(rep, "seq"))) == NOT
    assert verdicts.claim_verdict(judged(curriculum.claim_refinement(rep, "seq"))) == NOT


def test_a_failing_table_vi_framing_makes_c3c_not_reproduced():
    """seq completes fewer tasks in seq than het in het at every seed (as in our default world)."""
    rep = curriculum_report(completion={"2/seq": {"by_seed": {"het": [512.0, 508.0, 515.0, 511.0],
                                                              "seq": [470.0, 466.0, 472.0, 469.0]}}})
    rows = judged(curriculum.claim_table_vi(rep))
    assert rows[0].deciding and verdicts.claim_verdict(rows) == NOT
    rep["completion"]["2/seq"]["by_seed"]["seq"] = [530.0, 529.0, 540.0, 531.0]
    assert verdicts.claim_verdict(judged(curriculum.claim_table_vi(rep))) == REPRODUCED


def col_report(tuned_full, random_full, tuned_reward, random_reward, waits_a):
    col = {"by_seed": {"full_completions": {"tuned": tuned_full, "random": random_full},
                       "cum_reward": {"tuned": tuned_reward, "random": random_reward}}}
    return curriculum_report(col=col, waiting={"2/A": {"by_seed": waits_a}, "2/B": group_stats([0.0] * 4)},
                             col_units={"2": {"paper_units": group_stats([80.0, 82.0, 79.0, 81.0])}})


def test_col_above_random_and_waiting_reproduces_c4c():
    rep = col_report([10.0, 11.0, 12.0, 9.0], [3.0, 3.4, 2.9, 3.2], [110.0, 115.0, 108.0, 112.0],
                     [14.0, 13.0, 15.5, 12.0], [3.0, 2.5, 3.1, 2.9])
    rows = judged(curriculum.claim_col_learned(rep))
    assert [r.verdict for r in rows] == [REPRODUCED] * 3
    assert any("a property of the rule, not evidence" in n for n in rows[2].notes)  # the last type is no test
    assert len(rows[2].outcomes) == 1  # one test per earlier type: A of 2


def test_random_level_col_fails_c4c_although_its_ci_is_above_zero():
    """A policy no better than random passes "95% CI above 0" (the old rule) but not the paired test."""
    rep = col_report([3.1, 3.3, 3.0, 3.3], [3.0, 3.4, 2.9, 3.2], [14.2, 12.8, 15.6, 12.3], [14.0, 13.0, 15.5, 12.0],
                     [3.0, 2.5, 3.1, 2.9])
    assert group_stats([3.1, 3.3, 3.0, 3.3])["ci_low"] > 0
    rows = judged(curriculum.claim_col_learned(rep))
    assert [r.verdict for r in rows[:2]] == [NOT, NOT] and verdicts.claim_verdict(rows) == PARTLY


def scratch_report(learned_seeds):
    rows = [{"seed": s, "scratch": 40.0 if s in learned_seeds else 0.0, "learned": s in learned_seeds}
            for s in range(7)]
    scratch = [r["scratch"] for r in rows]
    curr = [110.0, 118.0, 121.0, 109.0, 125.0, 116.0, 119.0]
    arms = {"3/scratch": group_stats(scratch), "3/curriculum": group_stats(curr)}
    return {"study": "scratch_vs_curriculum", "options": options(types=(3,), seeds=7), "arms": arms,
            "train_arms": arms, "per_seed": {"3": {"rows": rows, "learned": len(learned_seeds), "known": 7}},
            "cells": {}}


def test_a_scratch_seed_that_learns_makes_c5_partly():
    assert verdicts.claim_verdict(judged(curriculum.claim_scratch(scratch_report([])))) == REPRODUCED
    rows = judged(curriculum.claim_scratch(scratch_report([3])))
    assert rows[0].verdict == REPRODUCED and rows[2].deciding and rows[2].verdict == NOT
    assert verdicts.claim_verdict(rows) == PARTLY


def test_c5_waits_while_an_arm_has_no_runs():
    """The grid's first group has curriculum col runs and no scratch run yet: interim, no error."""
    report = scratch_report([])
    report["arms"] = report["train_arms"] = {**report["arms"], "3/scratch": group_stats([])}
    report["per_seed"]["3"] = {"rows": [], "learned": 0, "known": 0}
    rows = judged(curriculum.claim_scratch(report))
    assert rows[0].outcomes[0].p is None and verdicts.claim_verdict(rows) == INTERIM


def encoding_report(per_seed, types=(2,), seeds=7, encodings=("none", "ohe", "ste"), seeds_for=None):
    extra = {"seeds_for": seeds_for} if seeds_for else {}
    return {"study": "compare_encodings", "options": options(types, seeds, **extra), "encodings": list(encodings),
            "per_seed": per_seed, "cells": {}}


STE_FINAL = [1005.0, 1008.0, 1001.0, 1004.0, 1010.0, 1006.0, 1003.0]
OHE_FINAL = [1006.0, 1003.0, 1007.0, 1002.0, 1009.0, 1004.0, 1005.0]


def faster_not_better() -> dict:
    """Per-seed numbers of a 2-type STE vs one-hot study: equal final rewards, STE's curve higher
    and its threshold reached sooner."""
    return {"2/ste": {"final": STE_FINAL, "train_end": STE_FINAL,
                      "curve_mean": [700.0, 710.0, 705.0, 695.0, 702.0, 708.0, 699.0],
                      "reach": [2e6, 2.2e6, 2.1e6, 1.9e6, 2.05e6, 2.0e6, 2.1e6]},
            "2/ohe": {"final": OHE_FINAL, "train_end": OHE_FINAL,
                      "curve_mean": [640.0, 650.0, 645.0, 638.0, 648.0, 642.0, 644.0],
                      "reach": [4e6, 4.5e6, "never", 4.2e6, 3.9e6, 4.1e6, 4.4e6]}}


def test_faster_but_not_better_is_partly_c2():
    """Equal final rewards, STE's curve higher and its threshold reached sooner: the speed rows hold."""
    per_seed = faster_not_better()
    rows = judged(encoding.claim_encoding(encoding_report(per_seed), "ohe"))
    by_id = {r.rule.id: r for r in rows}
    assert [by_id[k].verdict for k in ("C2.final", "C2.curve", "C2.steps")] == [NOT, REPRODUCED, REPRODUCED]
    assert not by_id["C2.final_train"].deciding and verdicts.claim_verdict(rows) == PARTLY
    assert "(6/7)" in by_id["C2.steps"].outcomes[0].line
    # exact permutation p of 7 vs 7 completely separated runs: 2 of the C(14, 7) = 3432 splits
    assert by_id["C2.steps"].outcomes[0].p == pytest.approx(2 / math.comb(14, 7))


def test_holm_changes_a_verdict_at_the_margin():
    """Two deciding tests with raw p 0.03 and 0.04: each holds alone at 0.05, Holm keeps neither
    (0.03 · 2 = 0.06), so a claim that the raw p-values would call reproduced is not."""
    rows = [verdicts.row("C3b.b"), verdicts.row("C3b.control")]
    for r, p in zip(rows, (0.03, 0.04)):
        r.outcomes.append(verdicts.Outcome("2-type", "x", p=p, n=7))
    judge(rows)
    assert [o.p_adj for r in rows for o in r.outcomes] == pytest.approx([0.06, 0.06])
    assert verdicts.claim_verdict(rows) == NOT
    rows[1].outcomes[0].p = 0.02  # Holm: 0.02 · 2 = 0.04, then max(0.04, 0.03 · 1) = 0.04: both hold
    judge(rows)
    assert verdicts.claim_verdict(rows) == REPRODUCED


def test_a_three_vs_three_rank_test_cannot_be_decided():
    """Completely separated 3 vs 3: exact two-sided p = 2 / C(6, 3) = 0.1, the smallest there is; the
    row reads "cannot be decided at n = 3" and drops out; scipy's normal approximation would say
    0.0636 there (with ties), the reason the approximation is not used."""
    per_seed = {"3/ste": {"reach": [1e6, 2e6, 3e6], "final": [800.0, 805.0, 799.0], "curve_mean": [700.0, 702.0,
                                                                                                  698.0]},
                "3/none": {"reach": ["never"] * 3, "final": [1.0, -2.0, 0.5], "curve_mean": [0.0, 1.0, -1.0]}}
    rows = judged(encoding.claim_encoding(encoding_report(per_seed, types=(3,), seeds=7, seeds_for={"3": 3}), "none"))
    steps = next(r for r in rows if r.rule.id == "C1.steps")
    assert steps.outcomes[0].p == pytest.approx(0.1) and steps.verdict == "cannot be decided at n = 3"
    assert verdicts.claim_verdict(rows) == REPRODUCED  # final and curve decide; steps is left out
    assert "1 test cannot be decided at n = 3, left out" in verdicts.undecided_note(rows)
    approx = sps.mannwhitneyu([1e6, 2e6, 3e6], [9e9] * 3, method="asymptotic").pvalue
    assert approx == pytest.approx(0.0636, abs=1e-3)
    only = [steps]
    assert verdicts.claim_verdict(only) == "cannot be decided at n = 3"


def test_interim_is_not_a_verdict():
    """A row whose runs are not all in reads interim, never partly, even when its tests hold so far."""
    rep = curriculum_report(transfer(RANDOM, TRANSFERRED, TRANSFERRED, TUNED), seeds=7)
    rows = judged(curriculum.claim_refinement(rep, "seq"))
    assert rows[0].outcomes[0].p < 0.05 and rows[0].verdict == INTERIM and verdicts.claim_verdict(rows) == INTERIM
    one = curriculum_report(transfer([1.0, None, None, None], [2.0, None, None, None], [2.0] + [None] * 3,
                                     [3.0] + [None] * 3))
    assert verdicts.claim_verdict(judged(curriculum.claim_refinement(one, "seq"))) == INTERIM


def test_specialization_uses_the_wrong_share_and_an_idle_seed_ranks_last():
    """No encoding that barely interacts keeps raw wrong counts near zero; its share of wrong
    interactions is what C6 compares, and a seed without interactions shows no specialization."""
    per_seed = {"2/ste": {"right": [500.0, 510.0, 505.0, 498.0, 502.0, 507.0, 503.0],
                          "wrong": [19.0, 20.0, 18.0, 21.0, 19.5, 20.5, 18.5]},
                "2/none": {"right": [2.0, 0.0, 1.0, 3.0, 0.0, 1.0, 2.0], "wrong": [1.0, 0.0, 1.0, 2.0, 0.0, 0.0, 2.0]}}
    assert wrong_share([2.0, 0.0, None], [1.0, 0.0, 3.0]) == [pytest.approx(1 / 3), "never", None]
    for p in per_seed.values():
        p["wrong_share"] = wrong_share(p["right"], p["wrong"])
    rep = encoding_report(per_seed, encodings=("none", "ste"))
    rows = judged(encoding.claim_specialization(rep))
    none = next(r for r in rows if r.rule.id == "C6.none")
    assert none.verdict == REPRODUCED and none.outcomes[0].p < 0.05
    idle_as_perfect = {**per_seed, "2/none": {"wrong_share": wrong_share([2.0, 1.0, 1.0, 3.0, 1.0, 1.0, 2.0],
                                                                         [1.0, 0.0, 1.0, 2.0, 0.0, 0.0, 2.0])}}
    worse = judged(encoding.claim_specialization(encoding_report(idle_as_perfect, encodings=("none", "ste"))))
    assert worse[1].outcomes[0].p > none.outcomes[0].p  # an idle seed counted as specialised would weaken it


def test_stability_compares_spread_not_level():
    rng = np.random.default_rng(0)
    tight, wide = list(1000 + rng.normal(0, 2, 7)), list(600 + rng.normal(0, 60, 7))
    per_seed = {"2/ste": {"final": tight, "curve_mean": tight}, "2/ohe": {"final": wide, "curve_mean": wide},
                "2/none": {"final": tight, "curve_mean": tight}}
    rows = judged(encoding.claim_stability(encoding_report(per_seed)))
    by_id = {r.rule.id: r for r in rows}
    assert by_id["C7.final.ohe"].verdict == REPRODUCED and by_id["C7.final.none"].verdict == NOT
    assert not by_id["C7.final.none"].deciding  # the paper sets no encoding's spread aside
    assert verdicts.claim_verdict(rows) == REPRODUCED


def test_combine_rules():
    H, F, U, W, M = verdicts.HOLDS, verdicts.FAILS, verdicts.UNDECIDABLE, verdicts.WAITING, verdicts.MISSING
    assert combine([]) == NOT_RUN and combine([M, M]) == NOT_RUN
    assert combine([H, H]) == REPRODUCED and combine([F, F]) == NOT and combine([H, F]) == PARTLY
    assert combine([H, W]) == INTERIM and combine([H, U], [7, 3]) == REPRODUCED
    assert combine([U, U], [3, 3]) == "cannot be decided at n = 3"


def test_every_rule_is_registered_with_its_date_and_every_claim_quotes_the_paper():
    assert {r.claim for r in rules.RULES} == {c.key for c in rules.CLAIM_TEXTS}
    assert all(r.since[0].startswith("2026-12-") and r.seen for r in rules.RULES)
    assert all(c.quotes and all(len(q) > 40 for _, q in c.quotes) for c in rules.CLAIM_TEXTS)
    assert [c.key for c in reproduction.CLAIMS] == [c.key for c in rules.CLAIM_TEXTS]
    assert rules.REGISTERED in [c.when for c in rules.HISTORY]
    assert [c.when[0] for c in rules.HISTORY] == sorted(c.when[0] for c in rules.HISTORY)  # in date order


def test_a_dtype_mix_is_flagged(tmp_path):
    per_seed = {"2/ste": {"final": STE_FINAL, "curve_mean": STE_FINAL, "train_end": STE_FINAL, "reach": [1.0] * 7},
                "2/ohe": {"final": OHE_FINAL, "curve_mean": OHE_FINAL, "train_end": OHE_FINAL, "reach": [1.0] * 7}}
    rep = encoding_report(per_seed, encodings=("ohe", "ste"))
    rep["wall"] = {"cells_wall_s": 1.0, "invocations": 1, "invocations_wall_s": 1.0}
    for e in ("ste", "ohe"):
        for s in range(7):
            dtype = "bfloat16" if (e, s) != ("ohe", 6) else "float32"
            rep["cells"][f"het-2type-{e}-seed{s}"] = {
                "available": True, "labels": {"types": 2, "encoding": e, "seed": s, "stage": "het"},
                "trained_in": "compare_encodings",
                "provenance": {"cpu": "Xeon", "dtype": dtype, "source": "recorded", "why": "recorded"}}
    path = tmp_path / "default" / "compare_encodings" / "report.json"
    path.parent.mkdir(parents=True)
    path.write_text(json.dumps(rep))
    text, _ = reproduction.reproduction_markdown(tmp_path)
    section = text[text.index("### C2"):text.index("### C3a")]
    assert "2-type runs compared here: arms mix dtypes: bfloat16 13, float32 1." in section


def test_each_world_is_a_column_judged_by_the_same_rules(tmp_path):
    """The same report in results/default/ and results/paper_scale/ gives the same verdicts and rows
    in both columns; a study a world lacks reads not yet run, with the command that runs it."""
    per_seed = faster_not_better()
    rep = encoding_report(per_seed, encodings=("ohe", "ste"))
    rep["wall"] = {"cells_wall_s": 1.0, "invocations": 1, "invocations_wall_s": 1.0}
    for world in ("default", "paper_scale"):
        path = tmp_path / world / "compare_encodings" / "report.json"
        path.parent.mkdir(parents=True)
        path.write_text(json.dumps(rep))
    text, data = reproduction.reproduction_markdown(tmp_path)
    assert set(data["verdicts"]) == {"default", "paper_scale"}
    for claim in reproduction.CLAIMS:
        verdicts = [data["verdicts"][w][claim.key] for w in ("default", "paper_scale")]
        if claim.text.study == "compare_encodings":
            assert verdicts[0] == verdicts[1]
            assert data["rows"]["default"][claim.key] == data["rows"]["paper_scale"][claim.key]
        else:
            assert verdicts == [NOT_RUN, NOT_RUN]
    assert data["verdicts"]["paper_scale"]["C2"] == PARTLY
    assert "| claim | `default` world | `paper_scale` world |\n" in text
    assert "[compare_encodings](results/paper_scale/compare_encodings/report.md)" in text
    assert "**`paper_scale` world: partly reproduced**" in text
    assert "- not yet run: `python -m pipelines.scratch_vs_curriculum --world paper_scale`" in text
    walls = text[text.index("## Wall time on this machine"):]
    assert "| paper_scale | curriculum_study | – | – | – | – | – | not yet run |" in walls


def test_statistics_against_scipy_and_textbook_values():
    assert stats.holm([0.01, 0.04, 0.03, 0.2]) == pytest.approx([0.04, 0.09, 0.09, 0.2])
    a, b = [1.2, 2.3, 3.1, 4.8, 5.0], [3.3, 4.1, 6.0, 7.2, 8.4, 9.9]
    exact = sps.mannwhitneyu(a, b, method="exact")  # no ties: scipy's exact distribution
    assert stats.rank_test(a, b)["p"] == pytest.approx(exact.pvalue)
    t = stats.paired_t_test(a, b[:5])
    ci = sps.ttest_rel(a, b[:5]).confidence_interval()
    assert (t["ci_low"], t["ci_high"]) == pytest.approx((ci.low, ci.high))
    w = stats.t_test(a, b)
    ci = sps.ttest_ind(a, b, equal_var=False).confidence_interval()
    assert (w["ci_low"], w["ci_high"]) == pytest.approx((ci.low, ci.high))
    assert stats.detectable_effect(26, 26) == pytest.approx(0.79, abs=0.01)  # the textbook n = 26 for d = 0.8
    assert stats.smallest_p("rank", 3, 3) == pytest.approx(0.1) and stats.smallest_p("spread", 3, 3, "less") == 0.05
    assert stats.smallest_p("welch", 3, 3) == 0.0


@settings(max_examples=40, deadline=None)
@given(st.lists(st.floats(0.01, 1.0), min_size=1, max_size=12))
def test_holm_properties(ps):
    adj = stats.holm(ps)
    assert all(p <= q <= 1.0 for p, q in zip(ps, adj))
    order = np.argsort(ps, kind="stable")
    assert all(adj[i] <= adj[j] + 1e-12 for i, j in zip(order, order[1:]))


@settings(max_examples=30, deadline=None)
@given(st.lists(st.floats(-100, 100), min_size=3, max_size=6), st.floats(0.1, 10), st.floats(-50, 50))
def test_spread_test_ignores_location_and_scale_changes_both_alike(values, scale, shift):
    other = [v * 3 + 1 for v in values]
    base = stats.spread_test(values, other)
    moved = stats.spread_test([v * scale + shift for v in values], [v * scale - shift for v in other])
    assert moved["p"] == pytest.approx(base["p"]) and base["p_min"] == moved["p_min"]


# Speed measures -------------------------------------------------------------------------------
def test_curve_mean_and_steps_to_reach_on_fixed_curves():
    steps = [1e5, 2e5, 3e5, 4e5, 5e5]
    assert stats.curve_mean(steps, [10.0] * 5, 5e5) == pytest.approx(10.0)
    assert stats.curve_mean(steps, [0.0, 1.0, 2.0, 3.0, 4.0], 5e5) == pytest.approx(2.0)
    assert stats.curve_mean(steps, [0.0, 1.0, 2.0, 3.0, 4.0], 3e5) == pytest.approx(1.0)  # cut at the budget
    assert stats.curve_mean(steps, [0.0, 1.0, 2.0, 3.0, 4.0], 3.5e5) == pytest.approx(1.25)  # interpolated end
    values = [0.0, 100.0, 0.0, 100.0, 100.0]
    assert stats.steps_to_reach(steps, values, 90.0, window=1) == 2e5  # one noisy point is enough at window 1
    assert stats.steps_to_reach(steps, values, 90.0, window=2) == 5e5  # the trailing mean must get there
    assert stats.steps_to_reach(steps, values, 101.0, window=2) == math.inf
    with pytest.raises(ValueError, match="increase"):
        stats.curve_mean([2.0, 1.0], [0.0, 0.0], 2.0)


def test_rank_test_counts_never_as_slowest():
    r = stats.rank_test([1.0, 2.0, 3.0], [4.0, 5.0, math.inf])
    assert r["p_a_smaller"] == 1.0 and r["reached_b"] == 2 and r["median_b"] == 5.0
    same = stats.rank_test([math.inf, math.inf], [math.inf, math.inf])
    assert same["p"] == 1.0 and same["p_a_smaller"] == 0.5
    flipped = stats.rank_test([4.0, 5.0, math.inf], [1.0, 2.0, 3.0])
    assert flipped["p_a_smaller"] == 0.0 and flipped["p"] == pytest.approx(r["p"])


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(-1e3, 1e3), min_size=2, max_size=30), st.floats(-1e3, 1e3), st.floats(0.0, 100.0))
def test_speed_measure_properties(values, threshold, delta):
    steps = np.arange(1, len(values) + 1) * 1000.0
    budget = steps[-1]
    mean = stats.curve_mean(steps, values, budget)
    assert min(values) - 1e-9 <= mean <= max(values) + 1e-9
    assert stats.curve_mean(steps, np.asarray(values) + delta, budget) == pytest.approx(mean + delta, abs=1e-6)
    # A higher threshold is never reached sooner.
    assert stats.steps_to_reach(steps, values, threshold + delta) >= stats.steps_to_reach(steps, values, threshold)


def cut_report(study="compare_encodings"):
    """A study report of 7 seeds whose 3-type setup was cut to the first 3 (--seeds-for 3:3)."""
    cells = {f"het-2type-ste-seed{s}": {"labels": {"types": 2, "encoding": "ste", "seed": s, "stage": "het"},
                                        "wall_s": 60.0 + s, "trained_in": study, "available": True} for s in range(7)}
    cells |= {f"het-3type-ste-seed{s}": {"labels": {"types": 3, "encoding": "ste", "seed": s, "stage": "het"},
                                         "wall_s": w, "trained_in": study, "available": True}
              for s, w in enumerate([100.0, 130.0, 110.0])}
    cells["seq-3type-ste-seed0"] = {"labels": {"types": 3, "encoding": "ste", "seed": 0, "stage": "seq"},
                                    "wall_s": 999.0, "trained_in": "curriculum_study", "available": True}  # counted there
    return {"study": study, "options": {"types": [2, 3], "seeds": list(range(7)), "seeds_for": {"3": 3},
                                         "steps_scale": 1.0},
            "wall": {"cells_wall_s": 1000.0, "invocations": 1, "invocations_wall_s": 1000.0}, "cells": cells}


def test_all_seeds_estimate_is_the_median_run_of_each_kind_times_the_seeds():
    from warp_het.studies.reports.sections import all_seeds_wall_s

    assert all_seeds_wall_s(cut_report()) == pytest.approx((63.0 + 110.0) * 7)
    again = cut_report()  # a 2-type run this study trained again (its checkpoint was gone) is not a kind of its own
    again["cells"]["het-2type-ste-seed0"] |= {"labels": {"types": 2, "encoding": "ste", "seed": 0, "stage": "again"},
                                             "wall_s": 5000.0, "trained_first_in": "other_study"}
    assert all_seeds_wall_s(again) == pytest.approx((63.5 + 110.0) * 7)
    uncut = cut_report()
    uncut["options"].pop("seeds_for")
    assert all_seeds_wall_s(uncut) is None


def test_reproduction_states_the_cut_seeds_and_the_full_grid_estimate(tmp_path):
    import json

    path = tmp_path / "paper_scale" / "compare_encodings" / "report.json"
    path.parent.mkdir(parents=True)
    path.write_text(json.dumps(cut_report()))
    text, _ = reproduction.reproduction_markdown(tmp_path)
    assert ("`paper_scale`: seeds cut by `--seeds-for` (3-type the first 3 of 7). At all the seeds (the median measured "
            "wall time of each kind of run × the seeds): compare_encodings 0:20:11; together **0:20:11**.") in text
    assert "(\"The default-world paper grid on an idle machine\") times that grid alone" in text
    assert "`default`: seeds cut" not in text
    slow = cut_report()
    for cell in slow["cells"].values():
        cell["wall_s"] *= 100  # all seeds would take 33.6 h: over the budget that lets a grid run every seed
    path.write_text(json.dumps(slow))
    text, _ = reproduction.reproduction_markdown(tmp_path)
    assert "compare_encodings 33:38:20; together **33:38:20**, over the 17:00:00 allowed for all seeds." in text




def test_reproduction_md_is_what_the_committed_reports_give(tmp_path):
    """The reproduction CLI end to end on the committed results/: it regenerates REPRODUCTION.md byte
    for byte (a report or the discussion changed without rebuilding it fails here), trains nothing."""
    import shutil

    from pipelines import reproduction as cli

    root = Path(__file__).resolve().parent.parent
    results = tmp_path / "results"
    shutil.copytree(root / "results", results, ignore=shutil.ignore_patterns("runs", "*.png"))
    out = tmp_path / "REPRODUCTION.md"
    assert cli.main(["--results-dir", str(results), "--out", str(out)], out=open(tmp_path / "log", "w")) == 0
    assert out.read_text() == (root / "REPRODUCTION.md").read_text()
