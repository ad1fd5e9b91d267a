"""The paper's claims judged from the studies' report.json files: REPRODUCTION.md.

Each claim has a test over every type setup studied (`CLAIMS`): reproduced when it holds in
all, partly in some, not reproduced in none, not yet run when its study has no results.
"""

from __future__ import annotations

import json
from pathlib import Path

from warp_het.studies.paper_numbers import ENC_NAMES, PAPER_BEFORE_AFTER, PAPER_TABLE_III, PAPER_TABLE_IV, PAPER_TABLE_VI
from warp_het.studies.paper_tables import ALPHA
from warp_het.studies.report import fmt, fmt_ci, fmt_p, hms
from warp_het.studies.summaries import RESULTS_DIR

STUDIES = ("compare_encodings", "curriculum_study", "scratch_vs_curriculum")


REPRODUCED, PARTLY, NOT, NOT_RUN = "reproduced", "partly reproduced", "not reproduced", "not yet run"


def _load_report(results_dir: Path, study: str) -> dict | None:
    path = Path(results_dir) / study / "report.json"
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


def _combine(verdicts: list[bool | None]) -> str:
    """One verdict per type setup (None: not enough runs yet) -> the claim's verdict."""
    known = [v for v in verdicts if v is not None]
    if not known:
        return NOT_RUN
    if len(known) == len(verdicts) and all(known):
        return REPRODUCED
    if len(known) == len(verdicts) and not any(known):
        return NOT
    return PARTLY


def _sig_better(test: dict | None) -> bool | None:
    if not test:
        return None
    p = test.get("welch_p")
    return bool(p is not None and p < ALPHA and test["mean_diff"] > 0)


def _claim_encoding(report: dict | None, baseline: str) -> tuple[str, list[str]]:
    if report is None or baseline not in report.get("encodings", []) or "ste" not in report.get("encodings", []):
        return NOT_RUN, ["the encoding study has not been run with STE and this baseline"]
    verdicts, lines = [], []
    for t in report["options"]["types"]:
        test = report["tests"].get(f"{t}/{baseline}")
        g_ste, g_b = report["groups"][f"{t}/ste"], report["groups"][f"{t}/{baseline}"]
        verdicts.append(_sig_better(test))
        paper = PAPER_TABLE_III.get((t, "ste")), PAPER_TABLE_III.get((t, baseline)), PAPER_TABLE_IV.get((t, baseline))
        if test is None:
            lines.append(f"{t}-type: too few seeds (STE n={g_ste['n']}, {baseline} n={g_b['n']})")
            continue
        ours = (f"{t}-type: STE {fmt(g_ste.get('mean'))} ± {fmt(g_ste.get('std'))} vs {ENC_NAMES[baseline]} "
                f"{fmt(g_b.get('mean'))} ± {fmt(g_b.get('std'))} (n = {g_ste['n']}, {g_b['n']}); Δ = "
                f"{fmt(test['mean_diff'])}, Student t = {fmt(test['student_t'], '.2f')}, p = {fmt_p(test['student_p'])}; "
                f"Welch p = {fmt_p(test['welch_p'])}; d = {fmt(test['cohens_d'], '.2f')}; P(STE > {baseline}) = "
                f"{fmt(test['poi'], '.2f')}.")
        if all(paper):
            ours += (f" Paper: {paper[0][0]} ± {paper[0][1]} vs {paper[1][0]} ± {paper[1][1]}, t = {paper[2][0]}, "
                     f"p = {paper[2][1]}.")
        lines.append(ours)
    return _combine(verdicts), lines


def _claim_seq(report: dict | None) -> tuple[str, list[str]]:
    if report is None or "seq" not in report.get("stages", []):
        return NOT_RUN, ["the curriculum study has not been run with seq"]
    verdicts, lines = [], []
    for t in report["options"]["types"]:
        c = report["completion"].get(f"{t}/seq")
        paired = c and c["paired"]
        if not c or c["independent"] is None:
            verdicts.append(None)
            lines.append(f"{t}-type: too few seeds")
            continue
        p = paired["p"] if paired and paired["p"] is not None else c["independent"]["welch_p"]
        ok = c["seq"]["mean"] > c["het"]["mean"] and p is not None and p < ALPHA
        verdicts.append(bool(ok))
        r = report["groups"][f"{t}/seq"], report["groups"][f"{t}/het"]
        paper = PAPER_TABLE_VI[("het", t)]["task completion"], PAPER_TABLE_VI[("seq", t)]["task completion"]
        pb = PAPER_BEFORE_AFTER[("het", t)][0], PAPER_BEFORE_AFTER[("seq", t)][0]
        lines.append(f"{t}-type: task completion het {fmt(c['het']['mean'])} → seq {fmt(c['seq']['mean'])} per 1000 "
                     f"steps (n = {c['seq']['n']}; paired p = {fmt_p(paired and paired['p'])}, Welch p = "
                     f"{fmt_p(c['independent']['welch_p'])}); cumulative reward {fmt(r[1].get('mean'))} → "
                     f"{fmt(r[0].get('mean'))}. Paper (best run): completion {paper[0]} → {paper[1]}; training reward "
                     f"{pb[0]} → {pb[1]}.")
    return _combine(verdicts), lines


def _claim_col(report: dict | None) -> tuple[str, list[str]]:
    if report is None or "col" not in report.get("stages", []):
        return NOT_RUN, ["the curriculum study has not been run with col"]
    verdicts, lines = [], []
    for t in report["options"]["types"]:
        full, g = report["full_completions"].get(str(t), {}), report["groups"].get(f"{t}/col", {})
        waits = [report["waiting"].get(f"{t}/{l}", {}) for l in "ABC"[:t]]
        if full.get("n", 0) < 2:
            verdicts.append(None)
            lines.append(f"{t}-type: too few seeds")
            continue
        learned = full["ci_low"] > 0 and g.get("ci_low", -1) > 0
        earlier = [w for w in waits[:-1]]
        wait_ok = all(w.get("n", 0) >= 1 and w.get("mean", 0) > 0 for w in earlier) and not waits[-1].get("mean")
        verdicts.append(bool(learned and wait_ok))
        paper_wait = {2: "A 1.45 s", 3: "A 3.7 s, B 3.2 s"}.get(t, "")
        lines.append(f"{t}-type: col cumulative reward {fmt(g.get('mean'))} (95% CI {fmt_ci(g.get('ci_low'), g.get('ci_high'))}), "
                     f"full completions {fmt(full.get('mean'))} per 1000 steps (95% CI {fmt_ci(full.get('ci_low'), full.get('ci_high'))}); "
                     "waiting " + ", ".join(f"{l} {fmt(w.get('mean'), '.2f')} s" for l, w in zip("ABC", waits))
                     + f". Paper: {PAPER_BEFORE_AFTER[('col', t)][0]} ({PAPER_BEFORE_AFTER[('col', t)][1]}); waiting {paper_wait}, last type none.")
    return _combine(verdicts), lines


def _claim_scratch(report: dict | None) -> tuple[str, list[str]]:
    if report is None:
        return NOT_RUN, ["the scratch-vs-curriculum study has not been run"]
    verdicts, lines = [], []
    for t in report["options"]["types"]:
        test, s, c = report["tests"].get(str(t)), report["arms"][f"{t}/scratch"], report["arms"][f"{t}/curriculum"]
        if test is None:
            verdicts.append(None)
            lines.append(f"{t}-type: too few seeds (scratch n={s['n']}, curriculum n={c['n']})")
            continue
        fails = _sig_better(test) and s["mean"] < 0.25 * c["mean"]
        verdicts.append(bool(fails))
        lines.append(f"{t}-type: col from scratch {fmt(s['mean'])} ± {fmt(s['std'])} vs curriculum {fmt(c['mean'])} ± "
                     f"{fmt(c['std'])} (n = {s['n']}, {c['n']}); Δ = {fmt(test['mean_diff'])}, Welch t = "
                     f"{fmt(test['welch_t'], '.2f')}, p = {fmt_p(test['welch_p'])}; Student p = {fmt_p(test['student_p'])}; "
                     f"P(curriculum > scratch) = {fmt(test['poi'], '.2f')}. Paper (3-type): scratch ≈ 0, curriculum ≈ 66.16.")
    return _combine(verdicts), lines


CLAIMS = (
    ("STE beats no type encoding (Tables III–IV)", "compare_encodings",
     "for every type setup: mean final cumulative reward of STE above no encoding, Welch p < 0.05",
     lambda reps: _claim_encoding(reps["compare_encodings"], "none")),
    ("STE beats one-hot encoding (Tables III–IV)", "compare_encodings",
     "for every type setup: mean final cumulative reward of STE above one-hot, Welch p < 0.05",
     lambda reps: _claim_encoding(reps["compare_encodings"], "ohe")),
    ("seq fine-tuning raises task completion (Section V.B, Table VI)", "curriculum_study",
     "for every type setup: mean evaluation task completion after seq above het's, paired t-test over seeds "
     "p < 0.05 (Welch's if the paired test is undefined)",
     lambda reps: _claim_seq(reps["curriculum_study"])),
    ("col is learned with the curriculum and earlier robots wait (Section V.C, Table VI)", "curriculum_study",
     "for every type setup: 95% CI of col's full completions and of its cumulative reward above 0; every type but "
     "the last waits (mean > 0), the last never does", lambda reps: _claim_col(reps["curriculum_study"])),
    ("col from scratch fails (Section V.D, Fig. 7)", "scratch_vs_curriculum",
     "for every type setup: curriculum col above col from scratch with Welch p < 0.05 and scratch's mean below a "
     "quarter of the curriculum's", lambda reps: _claim_scratch(reps["scratch_vs_curriculum"])),
)


DISCUSSION_FILE = "discussion.md"


def reproduction_markdown(results_dir: str | Path = RESULTS_DIR) -> tuple[str, dict]:
    """REPRODUCTION.md from results/<study>/report.json: every claim with its verdict and evidence,
    then results/discussion.md (hand-written reasons, if present) and the wall times."""
    results_dir = Path(results_dir)
    reports = {s: _load_report(results_dir, s) for s in STUDIES}
    lines = ["# Reproduction of the paper's claims", "",
             "Generated by `python -m pipelines.reproduction` from `results/<study>/report.json` (each study's "
             "`report.md` has the full tables and plots). A claim is *reproduced* when its test below holds in every "
             "type setup studied, *partly* when in some, *not reproduced* when in none, *not yet run* when its study "
             "has no results. Numbers: final cumulative reward per arena per 1000 steps in a 1000-step evaluation "
             "of each seed's final policy (mean ± sample std over seeds); p-values two-sided. Our world is a 2-D "
             "Warp abstraction of the paper's Unity scene (DESIGN.md §2), so absolute numbers are not expected to "
             "match the paper's; the claims are comparisons, and those are what is tested.", ""]
    verdicts = {}
    lines += ["| claim | verdict | study | budget |", "| --- | --- | --- | --- |"]
    details = []
    for title, study, rule, fn in CLAIMS:
        verdict, evidence = fn(reports)
        verdicts[title] = verdict
        rep = reports[study]
        budget = "–" if rep is None else (f"paper × {rep['options']['steps_scale']:g}, seeds "
                                          f"{','.join(map(str, rep['options']['seeds']))}")
        reduced = rep is not None and rep["options"]["steps_scale"] != 1 and verdict != NOT_RUN
        shown = f"**{verdict}**" + (" (reduced budget)" if reduced else "")
        lines.append(f"| {title} | {shown} | [{study}](results/{study}/report.md) | {budget} |")
        details += [f"### {title}: {verdict}", "", f"Test: {rule}.", ""] + [f"- {e}" for e in evidence if e] + [""]
        if rep is not None and rep["options"]["steps_scale"] != 1:
            details += [f"*Reduced budget (× {rep['options']['steps_scale']:g} of the paper's): not the paper's "
                        "experiment yet.*", ""]
    lines += ["", "## Evidence", ""] + details
    discussion = results_dir / DISCUSSION_FILE
    if discussion.is_file():  # hand-written: why a claim does or does not hold here
        lines += ["## Discussion", "", discussion.read_text().strip(), ""]
    lines += ["## Wall time on this machine", "",
              "| study | runs available | compute wall time of the runs it trained | invocations | their wall time | failed or missing |",
              "| --- | ---: | ---: | ---: | ---: | --- |"]
    total = 0.0
    for study in STUDIES:
        rep = reports[study]
        if rep is None:
            lines.append(f"| {study} | – | – | – | – | not yet run |")
            continue
        w = rep["wall"]
        cells = rep["cells"]
        available = sum(1 for c in cells.values() if c["available"])
        missing = [n for n, c in cells.items() if not c["available"]]
        total += w.get("cells_wall_s") or 0.0
        lines.append(f"| {study} | {available}/{len(cells)} | {hms(w.get('cells_wall_s'))} | {w.get('invocations')} | "
                     f"{hms(w.get('invocations_wall_s'))} | {', '.join(missing) if missing else 'none'} |")
    lines += [f"| **all studies** | | **{hms(total)}** | | | |", "",
              "A run shared by studies (the STE het runs, the curriculum col runs) is counted once, in the study "
              "that trained it; wall time is measured from the start of a run's pipeline to its end (evaluation, "
              "plots and MLflow logging included)."]
    return "\n".join(lines) + "\n", {"verdicts": verdicts}

