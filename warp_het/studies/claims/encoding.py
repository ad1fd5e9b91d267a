"""C1, C2, C6, C7 from the encoding study's report: STE against no encoding and one-hot in final
reward and learning speed, task specialization (wrong share) and stability (spread over seeds)."""

from __future__ import annotations

import math

from warp_het.studies.claims import outcomes as oc
from warp_het.studies.claims.verdicts import Row, row
from warp_het.studies.paper_numbers import ENC_NAMES, PAPER_TABLE_III, PAPER_TABLE_IV
from warp_het.studies.reports.groups import ALPHA


def _types(report: dict) -> list[int]:
    return list(report["options"]["types"])


def _seeds(report: dict, t: int, encoding: str) -> dict:
    return report.get("per_seed", {}).get(f"{t}/{encoding}", {})


def _no_data(rows: list[Row], why: str) -> list[Row]:
    for r in rows:
        r.notes.append(why)
    return rows


def _raw_holds(o) -> bool | None:
    if not o.known or o.p is None:
        return None
    return bool(math.isfinite(o.p) and o.p < ALPHA and o.direction)


def claim_encoding(report: dict | None, baseline: str) -> list[Row]:
    """C1 (`baseline` "none") / C2 ("ohe"): final reward, the same on the training-curve end
    (reported), learning speed as curve mean and as steps to 90% of STE's end; C2 adds III.A's
    weaker reading (not slower), reported."""
    claim = "C1" if baseline == "none" else "C2"
    rows = [row(f"{claim}.final"), row(f"{claim}.final_train"), row(f"{claim}.curve"), row(f"{claim}.steps")]
    if claim == "C2":
        rows.append(row("C2.comparable"))
    if report is None or baseline not in report.get("encodings", []) or "ste" not in report.get("encodings", []):
        return _no_data(rows, "the encoding study has not been run with STE and this baseline")
    name = ENC_NAMES[baseline]
    for t in _types(report):
        setup, plan = f"{t}-type", oc.planned(report, t)
        ste, base = _seeds(report, t, "ste"), _seeds(report, t, baseline)
        final = oc.welch(setup, ste.get("final"), base.get("final"), ("STE", name), plan)
        paper = PAPER_TABLE_III.get((t, "ste")), PAPER_TABLE_III.get((t, baseline)), PAPER_TABLE_IV.get((t, baseline))
        if final.known and all(paper):
            final.after = (f"Paper (training, 7 runs): {paper[0][0]} ± {paper[0][1]} vs {paper[1][0]} ± "
                           f"{paper[1][1]}, t = {paper[2][0]}, p = {paper[2][1]}")
        train = oc.welch(setup, ste.get("train_end"), base.get("train_end"), ("STE", name), plan)
        rows[0].outcomes.append(final)
        rows[1].outcomes.append(train)
        if _raw_holds(final) is not None and _raw_holds(train) is not None and _raw_holds(final) != _raw_holds(train):
            rows[1].notes.append(
                f"{setup}: the two metrics disagree — on evaluation STE is {'' if _raw_holds(final) else 'not '}"
                f"significantly above {name} (raw p {final.p:.3g}), on the training-curve end it is "
                f"{'' if _raw_holds(train) else 'not '}(raw p {train.p:.3g}). Evaluation decides: it was fixed first.")
        curve = oc.welch(setup, ste.get("curve_mean"), base.get("curve_mean"), ("STE", name), plan)
        steps = oc.rank(setup, ste.get("reach"), base.get("reach"), ("STE", name), plan)
        rows[2].outcomes.append(curve)
        rows[3].outcomes.append(steps)
        if claim == "C2":
            slower = [o for o in (curve, steps) if o.known and o.p is not None and o.p < ALPHA and not o.direction]
            known = curve.known or steps.known
            rows[4].outcomes.append(oc.criterion(
                setup, (not slower) if known else None,
                f"{setup}: " + ("STE significantly slower in " + ", ".join("curve mean" if o is curve else "steps"
                                                                          for o in slower) if slower else
                                "neither speed test finds STE slower"), min(curve.n, steps.n), plan))
    return rows


def claim_specialization(report: dict | None) -> list[Row]:
    """C6: STE's wrong share of all interactions below one-hot's and no encoding's, per setup."""
    rows = [row("C6.ohe"), row("C6.none")]
    if report is None or "ste" not in report.get("encodings", []) or not report.get("per_seed"):
        return _no_data(rows, "the encoding study has no per-seed interaction counts")
    for r in rows:
        baseline = r.rule.id.split(".")[1]
        if baseline not in report["encodings"]:
            r.notes.append(f"the encoding study has not been run with {baseline}")
            continue
        for t in _types(report):
            ste, base = _seeds(report, t, "ste"), _seeds(report, t, baseline)
            o = oc.rank(f"{t}-type", ste.get("wrong_share"), base.get("wrong_share"), ("STE", ENC_NAMES[baseline]), oc.planned(report, t), alternative="less",
                        steps=False)
            if o.known:
                o.line = o.line.replace("median STE", "median wrong share STE")
            r.outcomes.append(o)
    return rows


def claim_stability(report: dict | None) -> list[Row]:
    """C7: STE's spread over seeds of the final reward and of the curve mean below one-hot's
    (deciding) and no encoding's (reported: the paper sets that one aside)."""
    rows = [row(f"C7.{what}.{base}") for what in ("final", "curve") for base in ("ohe", "none")]
    if report is None or "ste" not in report.get("encodings", []) or not report.get("per_seed"):
        return _no_data(rows, "the encoding study has no per-seed values")
    for r in rows:
        _, what, baseline = r.rule.id.split(".")
        key = "final" if what == "final" else "curve_mean"
        if baseline not in report["encodings"]:
            r.notes.append(f"the encoding study has not been run with {baseline}")
            continue
        for t in _types(report):
            r.outcomes.append(oc.spread(f"{t}-type", _seeds(report, t, "ste").get(key),
                                        _seeds(report, t, baseline).get(key), ("STE", ENC_NAMES[baseline]),
                                        oc.planned(report, t)))
    return rows
