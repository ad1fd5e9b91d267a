"""C3a–C3c, C4a–C4c from the curriculum study's report and C5 from the scratch study's: transfer,
refinement and Table VI's framing for seq; transfer, refinement and learning above random (with the
earlier robots waiting) for col; col from scratch failing, in the mean and at every seed."""

from __future__ import annotations

from warp_het.studies.claims import outcomes as oc
from warp_het.studies.claims.verdicts import Row, row
from warp_het.studies.paper_numbers import PAPER_BEFORE_AFTER, PAPER_TABLE_VI
from warp_het.studies.reports.markdown import fmt
from warp_het.studies.reports.scratch import LEARNED_MIN, LEARNED_TIMES_RANDOM


def _types(report: dict) -> list[int]:
    return list(report["options"]["types"])


def _no_data(rows: list[Row], why: str) -> list[Row]:
    for r in rows:
        r.notes.append(why)
    return rows


def _arms(report: dict, t: int, mode: str) -> dict | None:
    entry = report.get("transfer", {}).get(f"{t}/{mode}")
    return entry.get("by_seed") if entry else None


def claim_transfer(report: dict | None, mode: str) -> list[Row]:
    """C3a / C4a: the transferred pi_het completes `mode`'s whole chains / tasks above a uniform-random
    policy on the same evaluation arenas."""
    rows = [row("C3a.a" if mode == "seq" else "C4a.a")]
    if report is None or not any(_arms(report, t, mode) for t in _types(report)):
        return _no_data(rows, f"the curriculum study has no transfer evaluations in {mode} yet")
    for t in _types(report):
        arms = _arms(report, t, mode)
        full = (arms or {}).get("full_completions", {})
        rows[0].outcomes.append(oc.paired(f"{t}-type", full.get("transferred"), full.get("random"), ("π_het", "random"),
                                          oc.planned(report, t)))
    return rows


def claim_refinement(report: dict | None, mode: str) -> list[Row]:
    """C3b / C4b: fine-tuning in `mode` raises its task completion over the transferred pi_het and
    over the compute-matched control."""
    claim = "C3b" if mode == "seq" else "C4b"
    rows = [row(f"{claim}.b"), row(f"{claim}.control")]
    if report is None or mode not in report.get("stages", []):
        return _no_data(rows, f"the curriculum study has not been run with {mode}")
    for t in _types(report):
        comp = (_arms(report, t, mode) or {}).get("task_completion", {})
        plan = oc.planned(report, t)
        rows[0].outcomes.append(oc.paired(f"{t}-type", comp.get("tuned"), comp.get("transferred"),
                                          (f"π_{mode}", "π_het"), plan))
        rows[1].outcomes.append(oc.paired(f"{t}-type", comp.get("tuned"), comp.get("control"),
                                          (f"π_{mode}", "control"), plan))
    return rows


def claim_table_vi(report: dict | None) -> list[Row]:
    """C3c: Table VI's framing, seq's task completion in seq above het's in het (paired over seeds)."""
    rows = [row("C3c.c")]
    if report is None or "seq" not in report.get("stages", []):
        return _no_data(rows, "the curriculum study has not been run with seq")
    for t in _types(report):
        c = report.get("completion", {}).get(f"{t}/seq", {}).get("by_seed", {})
        o = oc.paired(f"{t}-type", c.get("seq"), c.get("het"), ("seq in seq", "het in het"), oc.planned(report, t))
        paper = PAPER_TABLE_VI[("het", t)]["task completion"], PAPER_TABLE_VI[("seq", t)]["task completion"]
        if o.known:
            o.after = (f"Paper (best run): {paper[0]} → {paper[1]} (+{100 * (paper[1] / paper[0] - 1):.1f}%); "
                       f"training reward {PAPER_BEFORE_AFTER[('het', t)][0]} → {PAPER_BEFORE_AFTER[('seq', t)][0]}")
        rows[0].outcomes.append(o)
    return rows


def claim_col_learned(report: dict | None) -> list[Row]:
    """C4c: col's full completions and cumulative reward above the uniform-random policy's on the same
    evaluation arenas (paired over seeds), and every earlier type's waiting above zero."""
    rows = [row("C4c.full"), row("C4c.reward"), row("C4c.wait")]
    if report is None or "col" not in report.get("stages", []):
        return _no_data(rows, "the curriculum study has not been run with col")
    units = report.get("col_units", {})
    for t in _types(report):
        arms, plan, setup = _arms(report, t, "col") or {}, oc.planned(report, t), f"{t}-type"
        for r, key in ((rows[0], "full_completions"), (rows[1], "cum_reward")):
            by_arm = arms.get(key, {})
            o = oc.paired(setup, by_arm.get("tuned"), by_arm.get("random"), ("π_col", "random"), plan)
            if key == "cum_reward" and o.known:
                paper = PAPER_BEFORE_AFTER[("col", t)]
                o.after = (f"In the paper's units (2 · completion − wrong) π_col "
                           f"{fmt(units.get(str(t), {}).get('paper_units', {}).get('mean'))}; paper: "
                           f"{paper[0]} ({paper[1]})")
            r.outcomes.append(o)
        letters = "ABC"[:t]
        for letter in letters[:-1]:
            w = report.get("waiting", {}).get(f"{t}/{letter}", {})
            rows[2].outcomes.append(oc.above_zero(f"{setup} {letter}", w.get("by_seed"), f"waiting {letter}", plan))
        last = report.get("waiting", {}).get(f"{t}/{letters[-1]}", {})
        rows[2].notes.append(f"{setup}: the last type ({letters[-1]}) waits {fmt(last.get('mean'), '.2f')} s — zero by "
                             "the task rule (the last type's arrival completes the task), a property of the rule, not "
                             "evidence.")
    paper = {2: "A 1.45 s", 3: "A 3.7 s, B 3.2 s"}
    rows[2].notes.append("Paper (best run): waiting " + "; ".join(f"{t}-type {paper[t]}" for t in _types(report)
                                                                  if t in paper) + ", last type none.")
    return rows


def claim_scratch(report: dict | None) -> list[Row]:
    """C5: curriculum col above col from scratch in the mean (scratch below a quarter of it), the
    same on the training-curve end (reported), and no scratch run learning something."""
    rows = [row("C5.mean"), row("C5.mean_train"), row("C5.seeds")]
    if report is None:
        return _no_data(rows, "the scratch-vs-curriculum study has not been run")
    for t in _types(report):
        setup, plan = f"{t}-type", oc.planned(report, t)
        for r, source in ((rows[0], "arms"), (rows[1], "train_arms")):
            s, c = report[source][f"{t}/scratch"], report[source][f"{t}/curriculum"]
            o = oc.welch(setup, c.get("values"), s.get("values"), ("curriculum", "scratch"), plan)
            if o.p is not None:  # tested (an arm without runs yet is a missing outcome, with no means)
                quarter = s["mean"] < 0.25 * c["mean"]
                o.direction = o.direction and quarter
                o.line += f"; scratch's mean {'below' if quarter else 'not below'} a quarter of the curriculum's"
                if source == "arms":
                    o.after = "Paper (3-type): scratch ≈ 0, curriculum ≈ 66.16"
            r.outcomes.append(o)
        per_seed = report.get("per_seed", {}).get(str(t))
        if per_seed:
            values = ", ".join(f"seed {x['seed']}: {fmt(x['scratch'])}" for x in per_seed["rows"])
            rows[2].outcomes.append(oc.criterion(
                setup, per_seed["learned"] == 0 if per_seed["known"] else None,
                f"{setup}: {per_seed['learned']} of {per_seed['known']} scratch runs learn something (full completions "
                f"≥ {LEARNED_MIN:g} and ≥ {LEARNED_TIMES_RANDOM:g} × random's); cumulative reward per seed {values}",
                per_seed["known"], plan))
    return rows
