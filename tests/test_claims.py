"""The claim tests on fixed numbers: what makes each verdict, independent of any training run.

Reports are built with the report modules' own statistics (`group_stats`, `paired_test`,
`compare_groups`, `stats.rank_test`) from numbers chosen here: a transfer that helps and one that
does not, an encoding that is faster but not better, and the rules that combine rows into a verdict.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from warp_het.studies import claims, stats
from warp_het.studies.report import compare_groups, group_stats, paired_test


def transfer_entry(random, transferred, control, tuned):
    """A report's transfer entry of one setup and mode from per-seed values (both metrics alike)."""
    arms = {"random": random, "transferred": transferred, "control": control, "tuned": tuned}
    groups = {arm: group_stats(v) for arm, v in arms.items()}
    return {"metrics": {"a": "full_completions", "b": "task_completion"},
            "groups": {"full_completions": groups, "task_completion": groups},
            "a": paired_test(transferred, random), "b": paired_test(tuned, transferred),
            "b_control": paired_test(tuned, control)}


def curriculum_report(seq_entry, col_entry=None):
    rep = {"options": {"types": [2], "seeds": [0, 1, 2, 3], "steps_scale": 1.0}, "stages": ["het", "seq"],
           "transfer": {"2/seq": seq_entry}, "completion": {}}
    if col_entry is not None:
        rep["transfer"]["2/col"] = col_entry
    return rep


RANDOM = [40.0, 45.0, 38.0, 50.0]
TRANSFERRED = [300.0, 310.0, 305.0, 290.0]


def test_a_transfer_that_helps_reproduces_c3():
    rows = claims.claim_seq(curriculum_report(transfer_entry(RANDOM, TRANSFERRED, control=[320.0, 326.0, 317.0, 311.0],
                                                             tuned=[350.0, 361.0, 352.0, 344.0])))
    assert [r.verdict for r in rows[:3]] == [claims.REPRODUCED] * 3
    assert claims.claim_verdict(rows) == claims.REPRODUCED
    assert rows[3].defining is False and rows[3].verdict == claims.NOT_RUN  # Table VI framing: no data here
    assert "π_seq 351.8 vs control 318.5" in rows[2].lines[0]


def test_fine_tuning_no_better_than_more_het_is_partly():
    """seq fine-tuning beats the transferred policy but not the compute-matched control."""
    rows = claims.claim_seq(curriculum_report(transfer_entry(RANDOM, TRANSFERRED, control=[352.0, 360.0, 351.0, 346.0],
                                                             tuned=[350.0, 361.0, 352.0, 344.0])))
    assert [r.verdict for r in rows[:3]] == [claims.REPRODUCED, claims.REPRODUCED, claims.NOT]
    assert claims.claim_verdict(rows) == claims.PARTLY


def test_a_transfer_that_does_not_help():
    """The transferred policy is no better than random and fine-tuning lowers completion."""
    rows = claims.claim_seq(curriculum_report(transfer_entry(RANDOM, transferred=[41.0, 44.0, 39.0, 49.5],
                                                             control=[42.0, 47.0, 40.0, 48.0],
                                                             tuned=[30.0, 35.0, 31.0, 38.0])))
    assert [r.verdict for r in rows[:3]] == [claims.NOT] * 3
    assert claims.claim_verdict(rows) == claims.NOT


def test_col_transfer_rows_only_b_defines():
    col = transfer_entry(RANDOM, TRANSFERRED, control=[400.0, 401.0, 399.0, 402.0], tuned=[350.0, 361.0, 352.0, 344.0])
    rep = curriculum_report(transfer_entry(RANDOM, TRANSFERRED, TRANSFERRED, TRANSFERRED), col)
    rep["stages"].append("col")
    rep.update(full_completions={"2": group_stats([10.0, 11.0, 12.0, 9.0])},
               groups={"2/col": group_stats([100.0, 110.0, 104.0, 98.0])},
               waiting={"2/A": group_stats([3.0, 2.5, 3.1, 2.9]), "2/B": group_stats([0.0, 0.0, 0.0, 0.0])},
               col_units={"2": {"paper_units": group_stats([80.0, 82.0, 79.0, 81.0])}})
    rows = claims.claim_col(rep)
    assert [r.defining for r in rows] == [True, False, True, False]
    assert [r.verdict for r in rows] == [claims.REPRODUCED, claims.REPRODUCED, claims.REPRODUCED, claims.NOT]
    assert claims.claim_verdict(rows) == claims.REPRODUCED  # (b') is reported beside it
    assert "paper's units, 2 · completion − wrong: 80.5" in rows[0].lines[0]


def encoding_report(ste_final, ohe_final, ste_curve, ohe_curve, ste_steps, ohe_steps):
    return {"options": {"types": [2]}, "encodings": ["ohe", "ste"],
            "groups": {"2/ste": group_stats(ste_final), "2/ohe": group_stats(ohe_final)},
            "tests": {"2/ohe": compare_groups(ste_final, ohe_final)},
            "speed": {"2/ste": {"curve_mean": group_stats(ste_curve), "threshold": 900.0},
                      "2/ohe": {"curve_mean": group_stats(ohe_curve)}},
            "speed_tests": {"2/ohe": {"curve_mean": compare_groups(ste_curve, ohe_curve),
                                      "reach": stats.rank_test(ste_steps, ohe_steps)}}}


def test_faster_but_not_better_is_partly_c2():
    """Equal final rewards, STE's curve higher and its threshold reached sooner: speed rows hold."""
    rep = encoding_report([1005.0, 1008.0, 1001.0, 1004.0, 1010.0], [1006.0, 1003.0, 1007.0, 1002.0, 1009.0],
                          [700.0, 710.0, 705.0, 695.0, 702.0], [640.0, 650.0, 645.0, 638.0, 648.0],
                          [2e6, 2.2e6, 2.1e6, 1.9e6, 2.05e6], [4e6, 4.5e6, math.inf, 4.2e6, 3.9e6])
    rows = claims.claim_encoding(rep, "ohe")
    assert [r.verdict for r in rows] == [claims.NOT, claims.REPRODUCED, claims.REPRODUCED]
    assert claims.claim_verdict(rows) == claims.PARTLY
    assert "(4/5)" in rows[2].lines[0] and "never" not in rows[2].lines[0]


def test_combine_rules():
    assert claims.combine([]) == claims.NOT_RUN
    assert claims.combine([None, None]) == claims.NOT_RUN
    assert claims.combine([True, True]) == claims.REPRODUCED
    assert claims.combine([False, False]) == claims.NOT
    assert claims.combine([True, False]) == claims.PARTLY
    assert claims.combine([True, None]) == claims.PARTLY  # a setup not known yet: not all of it holds
    assert claims.combine([False, None]) == claims.NOT  # no known setup holds
    assert claims.claim_verdict([claims.Row("x", True, [True]), claims.Row("y", False, [False])]) == claims.REPRODUCED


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
    return {"study": study, "options": {"seeds": list(range(7)), "seeds_for": {"3": 3}, "steps_scale": 1.0},
            "wall": {"cells_wall_s": 1000.0, "invocations": 1, "invocations_wall_s": 1000.0}, "cells": cells}


def test_all_seeds_estimate_is_the_median_run_of_each_kind_times_the_seeds():
    from warp_het.studies.report import all_seeds_wall_s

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
    text, _ = claims.reproduction_markdown(tmp_path)
    assert ("`paper_scale`: seeds cut by `--seeds-for` (3-type the first 3 of 7). At all the seeds (the median measured "
            "wall time of each kind of run × the seeds): compare_encodings 0:20:11; together **0:20:11**.") in text
    assert "(\"The default-world paper grid on an idle machine\") times that grid alone" in text
    assert "`default`: seeds cut" not in text
    slow = cut_report()
    for cell in slow["cells"].values():
        cell["wall_s"] *= 100  # all seeds would take 33.6 h: over the budget that lets a grid run every seed
    path.write_text(json.dumps(slow))
    text, _ = claims.reproduction_markdown(tmp_path)
    assert "compare_encodings 33:38:20; together **33:38:20**, over the 5:00:00 allowed for all seeds." in text


def test_verdicts_from_a_study_still_running_are_marked_interim():
    done = cut_report()
    assert claims.qualifiers(done, claims.REPRODUCED) == ""
    running = cut_report()
    running["cells"]["het-3type-ste-seed2"]["available"] = False
    assert claims.qualifiers(running, claims.PARTLY) == " (interim: 10/11 runs)"
    assert claims.qualifiers(running, claims.NOT_RUN) == ""  # nothing to qualify
    running["options"]["steps_scale"] = 0.1
    assert claims.qualifiers(running, claims.NOT) == " (reduced budget) (interim: 10/11 runs)"
