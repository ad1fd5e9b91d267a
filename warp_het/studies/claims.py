"""The paper's claims judged from the studies' report.json files of every world: REPRODUCTION.md.

A claim (`CLAIMS`: C1-C5 of docs/DESIGN.md §2) is a list of rows, each a test over every type
setup studied; the rows marked *defining* make the verdict: reproduced when every defining row
holds in every setup, not reproduced when none holds anywhere, partly otherwise, not yet run when
nothing is known. Other rows are reported beside them (e.g. Table VI's own framing of seq). Every
claim is judged in each world (`presets.WORLDS`) from `results/<world>/<study>/report.json`.

`results/discussion.md` is hand-written prose whose numbers are references into the same report
files, filled in by `warp_het.studies.discussion.render_discussion`.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

from warp_het.sim.presets import DEFAULT_WORLD, WORLDS
from warp_het.studies.paper_numbers import (ENC_NAMES, PAPER_BEFORE_AFTER, PAPER_TABLE_III, PAPER_TABLE_IV,
                                            PAPER_TABLE_VI)
from warp_het.studies.discussion import render_discussion
from warp_het.studies.paper_tables import ALPHA, stats_cell
from warp_het.studies.report import all_seeds_wall_s, fmt, fmt_ci, fmt_p, fmt_steps, hms
from warp_het.studies.summaries import RESULTS_DIR

PAPER_STUDIES = ("compare_encodings", "curriculum_study", "scratch_vs_curriculum")
"""The paper's grid, run in every world; type_scaling goes beyond the paper, in the default world."""
STUDIES = PAPER_STUDIES + ("type_scaling",)
REPRODUCED, PARTLY, NOT, NOT_RUN = "reproduced", "partly reproduced", "not reproduced", "not yet run"
ALL_SEEDS_BUDGET_S = 5 * 3600  # a world's grid runs every seed if that fits in this; else --seeds-for cuts it


def load_report(results_dir: Path, world: str, study: str) -> dict | None:
    """results/<world>/<study>/report.json, or None."""
    path = Path(results_dir) / world / study / "report.json"
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


@dataclass
class Row:
    """One test of a claim: its verdict per type setup (None: not known) and its evidence lines."""

    label: str
    defining: bool = True
    verdicts: list[bool | None] = field(default_factory=list)
    lines: list[str] = field(default_factory=list)

    @property
    def verdict(self) -> str:
        return combine(self.verdicts)


def combine(verdicts: list[bool | None]) -> str:
    """Verdicts per setup (None: not enough runs yet) -> reproduced (every setup holds), partly
    (some hold), not reproduced (none of the known ones holds), not yet run (none known)."""
    known = [v for v in verdicts if v is not None]
    if not known:
        return NOT_RUN
    if len(known) == len(verdicts) and all(known):
        return REPRODUCED
    return PARTLY if any(known) else NOT


def claim_verdict(rows: list[Row]) -> str:
    return combine([v for row in rows if row.defining for v in row.verdicts])


def _better(test: dict | None, key: str = "welch_p", lower: bool = False) -> bool | None:
    """Significant (p < ALPHA) and in the claimed direction; None without a test."""
    if not test:
        return None
    p, diff = test.get(key), test.get("mean_diff", 0.0)
    return bool(p is not None and math.isfinite(p) and p < ALPHA and (diff < 0 if lower else diff > 0))


def _faster(test: dict | None) -> bool | None:
    """STE reaches the threshold in fewer steps: U-test p < ALPHA and P(STE faster) > 1/2."""
    if not test:
        return None
    return bool(test["p"] < ALPHA and test["p_a_smaller"] > 0.5)


def runs_available(report: dict) -> tuple[int, int]:
    """(finished runs, runs) of a study report."""
    return sum(1 for c in report.get("cells", {}).values() if c.get("available")), len(report.get("cells", {}))


def runs_note(report: dict) -> str:
    """"paper's budgets x s, seeds ...; k/n runs available"."""
    o = report["options"]
    available, total = runs_available(report)
    cut = "".join(f" ({t}-type: the first {n})" for t, n in (o.get("seeds_for") or {}).items())
    return (f"paper's budgets × {o['steps_scale']:g}, seeds {','.join(map(str, o['seeds']))}{cut}; "
            f"{available}/{total} runs available")


def qualifiers(report: dict, verdict: str) -> str:
    """" (reduced budget)", " (interim: k/n runs)": what a verdict is not yet, beside it."""
    if verdict == NOT_RUN:
        return ""
    available, total = runs_available(report)
    return ((" (reduced budget)" if report["options"]["steps_scale"] != 1 else "")
            + (f" (interim: {available}/{total} runs)" if available < total else ""))


def _types(report: dict) -> list[int]:
    return list(report["options"]["types"])


# C1, C2 -----------------------------------------------------------------------------------------
def claim_encoding(report: dict | None, baseline: str) -> list[Row]:
    """STE vs `baseline`: final reward (Tables III-IV), then learning speed (Section V.A.3) as the
    curve's mean over the budget and as agent-steps to 90% of STE's final training reward."""
    rows = [Row("final reward (Tables III–IV): STE above, Welch p < 0.05"),
            Row("learning speed: training-curve mean over the budget (area under the curve) above, Welch p < 0.05"),
            Row("learning speed: agent-steps to 90% of STE's final training reward fewer, Mann–Whitney p < 0.05")]
    encodings = (report or {}).get("encodings", [])
    if report is None or baseline not in encodings or "ste" not in encodings:
        for row in rows:
            row.lines.append("the encoding study has not been run with STE and this baseline")
        return rows
    name = ENC_NAMES[baseline]
    for t in _types(report):
        test = report["tests"].get(f"{t}/{baseline}")
        g_ste, g_b = report["groups"][f"{t}/ste"], report["groups"][f"{t}/{baseline}"]
        rows[0].verdicts.append(_better(test))
        if test is None:
            rows[0].lines.append(f"{t}-type: too few seeds (STE n={g_ste['n']}, {baseline} n={g_b['n']})")
        else:
            paper = PAPER_TABLE_III.get((t, "ste")), PAPER_TABLE_III.get((t, baseline)), PAPER_TABLE_IV.get((t, baseline))
            line = (f"{t}-type: STE {fmt(g_ste.get('mean'))} ± {fmt(g_ste.get('std'))} vs {name} "
                    f"{fmt(g_b.get('mean'))} ± {fmt(g_b.get('std'))} (n = {g_ste['n']}, {g_b['n']}); Δ = "
                    f"{fmt(test['mean_diff'])}, Student t = {fmt(test['student_t'], '.2f')}, p = "
                    f"{fmt_p(test['student_p'])}; Welch p = {fmt_p(test['welch_p'])}; d = {fmt(test['cohens_d'], '.2f')}; "
                    f"P(STE > {baseline}) = {fmt(test['poi'], '.2f')}.")
            if all(paper):
                line += (f" Paper: {paper[0][0]} ± {paper[0][1]} vs {paper[1][0]} ± {paper[1][1]}, t = {paper[2][0]}, "
                         f"p = {paper[2][1]}.")
            rows[0].lines.append(line)
        speed = report.get("speed_tests", {}).get(f"{t}/{baseline}", {})
        s_ste, s_b = report.get("speed", {}).get(f"{t}/ste", {}), report.get("speed", {}).get(f"{t}/{baseline}", {})
        auc = speed.get("curve_mean")
        rows[1].verdicts.append(_better(auc))
        rows[1].lines.append(
            f"{t}-type: curve mean STE {fmt(s_ste.get('curve_mean', {}).get('mean'))} vs {name} "
            f"{fmt(s_b.get('curve_mean', {}).get('mean'))}; Δ = {fmt(auc['mean_diff'])}, Welch p = {fmt_p(auc['welch_p'])}."
            if auc else f"{t}-type: too few curves")
        reach = speed.get("reach")
        rows[2].verdicts.append(_faster(reach))
        rows[2].lines.append(
            f"{t}-type: threshold {fmt(s_ste.get('threshold'))}; median agent-steps STE {fmt_steps(reach['median_a'])} "
            f"({reach['reached_a']}/{reach['n_a']} reach it) vs {name} {fmt_steps(reach['median_b'])} "
            f"({reach['reached_b']}/{reach['n_b']}); P(STE faster) = {fmt(reach['p_a_smaller'], '.2f')}, "
            f"Mann–Whitney p = {fmt_p(reach['p'])}." if reach else f"{t}-type: too few curves")
    return rows


# C3, C4 -----------------------------------------------------------------------------------------
def _transfer_rows(report: dict | None, mode: str, defining: tuple[bool, bool, bool]) -> list[Row]:
    """(a) the transferred pi_het performs `mode` above a random policy; (b) fine-tuning raises
    the mode's task completion over the transferred policy; (b') and over the compute-matched
    control (pi_het trained the fine-tuning budget more in het). Paired t-tests over seeds."""
    what = "seq chains" if mode == "seq" else "col tasks"
    rows = [Row(f"(a) the transferred π_het completes {what} above a random policy (full completions, paired p < 0.05)",
                defining[0]),
            Row(f"(b) {mode} fine-tuning raises {mode} task completion over the transferred π_het (paired p < 0.05)",
                defining[1]),
            Row("(b') … and over the compute-matched control, π_het trained as long more in het (paired p < 0.05)",
                defining[2])]
    transfer = (report or {}).get("transfer", {})
    if not any(k.endswith(f"/{mode}") for k in transfer):
        for row in rows:
            row.lines.append(f"the curriculum study has no transfer evaluations for {mode} yet")
        return rows
    for t in _types(report):
        r = transfer.get(f"{t}/{mode}")
        if r is None:
            for row in rows:
                row.verdicts.append(None)
            continue
        groups = r["groups"]
        full, comp = groups[r["metrics"]["a"]], groups[r["metrics"]["b"]]
        for row, test, (first, second), g in ((rows[0], r["a"], ("transferred", "random"), full),
                                              (rows[1], r["b"], ("tuned", "transferred"), comp),
                                              (rows[2], r["b_control"], ("tuned", "control"), comp)):
            row.verdicts.append(_better(test, "p"))
            names = {"transferred": "π_het", "random": "random", "tuned": f"π_{mode}", "control": "control"}
            row.lines.append(f"{t}-type: {names[first]} {fmt(g[first].get('mean'))} vs {names[second]} "
                             f"{fmt(g[second].get('mean'))} per 1000 steps; Δ = {fmt(test['mean_diff'])}, paired p = "
                             f"{fmt_p(test['p'])} (n = {test['n_pairs']})." if test else f"{t}-type: too few seeds")
    return rows


def claim_seq(report: dict | None) -> list[Row]:
    rows = _transfer_rows(report, "seq", (True, True, True))
    framing = Row("(c) Table VI's framing: task completion of seq in seq above het in het (paired p < 0.05)",
                  defining=False)
    if report is None or "seq" not in report.get("stages", []):
        framing.lines.append("the curriculum study has not been run with seq")
        return rows + [framing]
    for t in _types(report):
        c = report["completion"].get(f"{t}/seq")
        paired = c and c["paired"]
        if not c or c["independent"] is None:
            framing.verdicts.append(None)
            framing.lines.append(f"{t}-type: too few seeds")
            continue
        p = paired["p"] if paired and paired["p"] is not None else c["independent"]["welch_p"]
        framing.verdicts.append(bool(c["seq"]["mean"] > c["het"]["mean"] and p is not None and p < ALPHA))
        r = report["groups"][f"{t}/seq"], report["groups"][f"{t}/het"]
        paper = PAPER_TABLE_VI[("het", t)]["task completion"], PAPER_TABLE_VI[("seq", t)]["task completion"]
        pb = PAPER_BEFORE_AFTER[("het", t)][0], PAPER_BEFORE_AFTER[("seq", t)][0]
        framing.lines.append(
            f"{t}-type: task completion het {fmt(c['het']['mean'])} → seq {fmt(c['seq']['mean'])} per 1000 steps "
            f"(n = {c['seq']['n']}; paired p = {fmt_p(paired and paired['p'])}, Welch p = "
            f"{fmt_p(c['independent']['welch_p'])}); cumulative reward {fmt(r[1].get('mean'))} → {fmt(r[0].get('mean'))}. "
            f"Paper (best run): completion {paper[0]} → {paper[1]}; training reward {pb[0]} → {pb[1]}.")
    return rows + [framing]


def claim_col(report: dict | None) -> list[Row]:
    learned = Row("col is learned and the earlier robots wait: 95% CI of col's full completions and cumulative reward "
                  "above 0; every type but the last waits, the last never does")
    transfer = _transfer_rows(report, "col", (False, True, False))
    if report is None or "col" not in report.get("stages", []):
        learned.lines.append("the curriculum study has not been run with col")
        return [learned] + transfer
    units = report.get("col_units", {})
    for t in _types(report):
        full, g = report["full_completions"].get(str(t), {}), report["groups"].get(f"{t}/col", {})
        waits = [report["waiting"].get(f"{t}/{letter}", {}) for letter in "ABC"[:t]]
        if full.get("n", 0) < 2:
            learned.verdicts.append(None)
            learned.lines.append(f"{t}-type: too few seeds")
            continue
        done = full["ci_low"] > 0 and g.get("ci_low", -1) > 0
        wait_ok = all(w.get("n", 0) >= 1 and w.get("mean", 0) > 0 for w in waits[:-1]) and not waits[-1].get("mean")
        learned.verdicts.append(bool(done and wait_ok))
        paper_wait = {2: "A 1.45 s", 3: "A 3.7 s, B 3.2 s"}.get(t, "")
        in_units = units.get(str(t), {}).get("paper_units", {})
        learned.lines.append(
            f"{t}-type: col cumulative reward {fmt(g.get('mean'))} (95% CI {fmt_ci(g.get('ci_low'), g.get('ci_high'))}; "
            f"in the paper's units, 2 · completion − wrong: {fmt(in_units.get('mean'))}), full completions "
            f"{fmt(full.get('mean'))} per 1000 steps (95% CI {fmt_ci(full.get('ci_low'), full.get('ci_high'))}); waiting "
            + ", ".join(f"{letter} {fmt(w.get('mean'), '.2f')} s" for letter, w in zip("ABC", waits))
            + f". Paper: {PAPER_BEFORE_AFTER[('col', t)][0]} ({PAPER_BEFORE_AFTER[('col', t)][1]}); waiting {paper_wait}, "
              "last type none.")
    return [learned] + transfer


# C5 ---------------------------------------------------------------------------------------------
def claim_scratch(report: dict | None) -> list[Row]:
    fails = Row("curriculum col above col from scratch (Welch p < 0.05) and scratch's mean below a quarter of the "
                "curriculum's")
    seeds = Row("every seed: how many scratch runs learn something (full completions ≥ 1 and ≥ 2 × random's)",
                defining=False)
    if report is None:
        fails.lines.append("the scratch-vs-curriculum study has not been run")
        return [fails, seeds]
    for t in _types(report):
        test, s, c = report["tests"].get(str(t)), report["arms"][f"{t}/scratch"], report["arms"][f"{t}/curriculum"]
        if test is None:
            fails.verdicts.append(None)
            fails.lines.append(f"{t}-type: too few seeds (scratch n={s['n']}, curriculum n={c['n']})")
        else:
            fails.verdicts.append(bool(_better(test) and s["mean"] < 0.25 * c["mean"]))
            fails.lines.append(
                f"{t}-type: col from scratch {fmt(s['mean'])} ± {fmt(s['std'])} vs curriculum {fmt(c['mean'])} ± "
                f"{fmt(c['std'])} (n = {s['n']}, {c['n']}); Δ = {fmt(test['mean_diff'])}, Welch t = "
                f"{fmt(test['welch_t'], '.2f')}, p = {fmt_p(test['welch_p'])}; Student p = {fmt_p(test['student_p'])}; "
                f"P(curriculum > scratch) = {fmt(test['poi'], '.2f')}. Paper (3-type): scratch ≈ 0, curriculum ≈ 66.16.")
        per_seed = report.get("per_seed", {}).get(str(t))
        if per_seed:
            seeds.verdicts.append(per_seed["learned"] == 0 if per_seed["known"] else None)
            values = ", ".join(f"seed {r['seed']}: {fmt(r['scratch'])}" for r in per_seed["rows"])
            seeds.lines.append(f"{t}-type: {per_seed['learned']} of {per_seed['known']} scratch runs learn something; "
                               f"cumulative reward per seed {values}.")
    return [fails, seeds]


@dataclass(frozen=True)
class Claim:
    key: str
    title: str
    study: str
    judge: object  # (report of `study` | None) -> list[Row]


CLAIMS = (
    Claim("C1", "STE beats no type encoding, in final reward and in learning speed (Tables III–IV, Section V.A.3)",
          "compare_encodings", lambda rep: claim_encoding(rep, "none")),
    Claim("C2", "STE beats one-hot encoding, in final reward and in learning speed (Tables III–IV, Section V.A.3)",
          "compare_encodings", lambda rep: claim_encoding(rep, "ohe")),
    Claim("C3", "the het policy transfers to seq and seq fine-tuning refines it (Section III.B, V.B, Table VI)",
          "curriculum_study", claim_seq),
    Claim("C4", "col is learned from het with the curriculum and earlier robots wait (Section V.C, Table VI)",
          "curriculum_study", claim_col),
    Claim("C5", "col from scratch fails (Section V.D, Fig. 7)", "scratch_vs_curriculum", claim_scratch),
)


DISCUSSION_FILE = "discussion.md"


def reproduction_markdown(results_dir: str | Path = RESULTS_DIR) -> tuple[str, dict]:
    """REPRODUCTION.md from results/<world>/<study>/report.json: every claim with its verdict in
    each world and the evidence row by row, the type-scaling summary, results/discussion.md (its
    references filled in) and the wall time of every study in every world."""
    results_dir = Path(results_dir)
    worlds = tuple(WORLDS)
    reports = {w: {s: load_report(results_dir, w, s) for s in STUDIES} for w in worlds}
    judged = {w: {c.key: c.judge(reports[w][c.study]) for c in CLAIMS} for w in worlds}
    verdicts = {w: {c.key: claim_verdict(judged[w][c.key]) for c in CLAIMS} for w in worlds}
    lines = ["# Reproduction of the paper's claims", "",
             "Generated by `python -m pipelines.reproduction` from `results/<world>/<study>/report.json` (each study's "
             "`report.md` has the full tables and plots), in both worlds: `default` (16 rays, one decision per 0.1 s "
             "step) and `paper_scale` (Table II's 8,010-input grid observation, 0.02 s physics steps, a decision every "
             "5; README). A claim is a list of tests; those marked *defining* give its verdict: *reproduced* when "
             "each holds in every type setup studied, *not reproduced* when none holds in any, *partly* otherwise, "
             "*not yet run* without results, *interim* while some of a study's runs are still to come. Numbers: "
             "per arena per 1000 steps (paper_scale: per 1000 decisions) in a 1000-step evaluation of each seed's "
             "final policy on fresh arenas (mean ± sample std over seeds); p-values two-sided. Our worlds are "
             "2-D Warp abstractions of the paper's Unity scene (docs/DESIGN.md "
             "§2): absolute numbers are not expected to match the paper's; the comparisons are what is tested.", "",
             "| claim | " + " | ".join(f"`{w}` world" for w in worlds) + " |",
             "| --- | " + " | ".join("---" for _ in worlds) + " |"]
    for c in CLAIMS:
        cells = []
        for w in worlds:
            rep = reports[w][c.study]
            shown = f"**{verdicts[w][c.key]}**"
            if rep is not None:
                shown += (f"{qualifiers(rep, verdicts[w][c.key])} — [{c.study}](results/{w}/{c.study}/report.md), "
                          f"{runs_note(rep)}")
            cells.append(shown)
        lines.append(f"| {c.key}: {c.title} | " + " | ".join(cells) + " |")
    lines += ["", "## Evidence", ""]
    for c in CLAIMS:
        lines += [f"### {c.key}: {c.title}", ""]
        for w in worlds:
            rep = reports[w][c.study]
            budget = "" if rep is None else f"{qualifiers(rep, verdicts[w][c.key])} ({runs_note(rep)})"
            lines += [f"**`{w}` world: {verdicts[w][c.key]}**{budget}", ""]
            if rep is None:
                flag = "" if w == DEFAULT_WORLD else f" --world {w}"
                lines += [f"- not yet run: `python -m pipelines.{c.study}{flag}`", ""]
                continue
            for row in judged[w][c.key]:
                role = "" if row.defining else " *(reported, not part of the verdict)*"
                lines.append(f"- {row.label}: **{row.verdict}**{role}")
                lines += [f"  - {e}" for e in row.lines if e]
            lines.append("")
    lines += _type_scaling_section(reports)
    discussion = results_dir / DISCUSSION_FILE
    if discussion.is_file():
        lines += ["## Discussion", "", render_discussion(discussion.read_text(), results_dir).strip(), ""]
    lines += ["## Wall time on this machine", "",
              "| world | study | runs available | compute wall time of the runs it trained | invocations | their wall "
              "time | failed or missing |", "| --- | --- | ---: | ---: | ---: | ---: | --- |"]
    notes = []
    for w in worlds:
        total = 0.0
        for study in STUDIES:
            rep = reports[w][study]
            if rep is None:
                where = "not yet run" if w == DEFAULT_WORLD or study in PAPER_STUDIES else "default world only"
                lines.append(f"| {w} | {study} | – | – | – | – | {where} |")
                continue
            wall, cells = rep["wall"], rep["cells"]
            available, _ = runs_available(rep)
            missing = [n for n, cell in cells.items() if not cell["available"]]
            total += (wall.get("cells_wall_s") or 0.0) if study in PAPER_STUDIES else 0.0
            shown = ", ".join(missing[:6]) + (f" and {len(missing) - 6} more" if len(missing) > 6 else "")
            lines.append(f"| {w} | {study} | {available}/{len(cells)} | {hms(wall.get('cells_wall_s'))} | "
                         f"{wall.get('invocations')} | {hms(wall.get('invocations_wall_s'))} | {shown or 'none'} |")
        grid = hms(total) if any(reports[w][s] for s in PAPER_STUDIES) else "–"
        lines.append(f"| {w} | **the paper's grid** ({', '.join(PAPER_STUDIES)}) | | **{grid}** | | | |")
        estimates = [(s, e) for s in PAPER_STUDIES if reports[w][s] is not None
                     and (e := all_seeds_wall_s(reports[w][s])) is not None]
        if estimates and (o := reports[w][estimates[0][0]]["options"]):
            cut = ", ".join(f"{t}-type the first {n}" for t, n in o["seeds_for"].items())
            per, total_e = ", ".join(f"{s} {hms(e)}" for s, e in estimates), sum(e for _, e in estimates)
            over = f", over the {hms(ALL_SEEDS_BUDGET_S)} allowed for all seeds" * (total_e > ALL_SEEDS_BUDGET_S)
            notes.append(f"`{w}`: seeds cut by `--seeds-for` ({cut} of {len(o['seeds'])}). At all the seeds (the median "
                         f"measured wall time of each kind of run × the seeds): {per}; together **{hms(total_e)}**{over}.")
    lines += ["", "A run shared by studies (the STE het runs, the curriculum col runs) is counted once, in the study "
              "that trained it first; wall time is measured from the start of a run's pipeline to its end (evaluation, "
              "plots and MLflow logging included; a run resumed after a stop: its last attempt plus the training "
              "iterations of the attempts before it). Invocations: the recorded ones (one killed outright leaves no "
              "record). Runs that shared the two cores with other work (test suites, builds) took longer: "
              "BENCHMARKS.md (\"The default-world paper grid on an idle machine\") times that grid alone."]
    lines += ["", *notes] * bool(notes)
    data = {"verdicts": verdicts, "rows": {w: {k: [{"label": r.label, "defining": r.defining, "verdict": r.verdict}
                                                   for r in rows] for k, rows in judged[w].items()} for w in worlds}}
    return "\n".join(lines) + "\n", data


def _type_scaling_section(reports: dict) -> list[str]:
    """Beyond the paper: STE vs one-hot as the number of types grows (its summary lines)."""
    rep = reports.get(DEFAULT_WORLD, {}).get("type_scaling")
    lines = ["## Beyond the paper: more robot types", ""]
    if rep is None:
        return lines + ["`python -m pipelines.type_scaling` has not been run yet.", ""]
    lines += [f"From [type_scaling](results/{DEFAULT_WORLD}/type_scaling/report.md) (het, STE vs one-hot, seeds "
              f"{','.join(map(str, rep['options']['seeds']))}):", ""]
    lines += ["| N | final: one-hot | final: STE | Welch p | curve mean: one-hot | curve mean: STE | Welch p |",
              "| ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
    for n, r in rep.get("per_n", {}).items():
        t = r["tests"]
        lines.append(f"| {n} | {stats_cell(r['groups']['ohe'])} | {stats_cell(r['groups']['ste'])} | "
                     f"{fmt_p(t['final'] and t['final']['welch_p'])} | {stats_cell(r['curve_mean']['ohe'])} | "
                     f"{stats_cell(r['curve_mean']['ste'])} | {fmt_p(t['curve_mean'] and t['curve_mean']['welch_p'])} |")
    lines += ["", *rep.get("summary_lines", []), "",
              f"![STE vs one-hot against N](results/{DEFAULT_WORLD}/type_scaling/type_scaling.png)"]
    return lines + [""]
