"""REPRODUCTION.md from the studies' report.json files of every world: each claim's verdict side
by side per world, its quoted sentences, its tests with raw and Holm-adjusted p, effect sizes and
intervals; why each setup has the seeds it has; the registered tests and how they changed; the type-scaling
section; results/discussion.md with its references filled in; the wall time."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from warp_het.sim.presets import DEFAULT_WORLD, WORLDS
from warp_het.studies import stats
from warp_het.studies.claims import curriculum, encoding
from warp_het.studies.claims.rules import CLAIM_TEXTS, FIRST_RULES, HISTORY, REGISTERED, RULES, ClaimText
from warp_het.studies.claims.verdicts import (MISSING, NOT_RUN, UNDECIDABLE, WAITING, Row, claim_verdict, judge,
                                              p_text, undecided_note)
from warp_het.studies.discussion import render_discussion
from warp_het.studies.reports.groups import ALPHA
from warp_het.studies.reports.markdown import fmt, hms
from warp_het.studies.reports.scaling import scaling_markdown
from warp_het.studies.reports.sections import all_seeds_wall_s
from warp_het.studies.summaries import RESULTS_DIR, describe_provenance, load_report, mixed_provenance

PAPER_STUDIES = ("compare_encodings", "curriculum_study", "scratch_vs_curriculum")
"""The paper's grid, run in every world; type_scaling goes beyond the paper, in the default world."""
STUDIES = PAPER_STUDIES + ("type_scaling",)
ALL_SEEDS_BUDGET_S = 17 * 3600
"""A world's grid runs every seed if that fits in this much compute, else `--seeds-for` cuts it: 17 h,
so the paper_scale grid runs the paper's 7 seeds for both setups (its 91 runs took 16:40:48 of compute
on the 2-core AMD EPYC of family 26, float32, the wall-time table's figure; the default world's grid
needs far less)."""
GRID_GOAL_S = 6 * 3600
"""The goal for the compute of a world's paper grid on this 2-core machine (issue 28): 6 h; the wall-time
table says how far each world's measured grid is from it."""
DISCUSSION_FILE = "discussion.md"
@dataclass(frozen=True)
class Claim:
    text: ClaimText
    judge: Callable[[dict | None], list[Row]]

    @property
    def key(self) -> str:
        return self.text.key


_JUDGES = {
    "C1": lambda rep: encoding.claim_encoding(rep, "none"),
    "C2": lambda rep: encoding.claim_encoding(rep, "ohe"),
    "C3a": lambda rep: curriculum.claim_transfer(rep, "seq"),
    "C3b": lambda rep: curriculum.claim_refinement(rep, "seq"),
    "C3c": curriculum.claim_table_vi,
    "C4a": lambda rep: curriculum.claim_transfer(rep, "col"),
    "C4b": lambda rep: curriculum.claim_refinement(rep, "col"),
    "C4c": curriculum.claim_col_learned,
    "C5": curriculum.claim_scratch,
    "C6": encoding.claim_specialization,
    "C7": encoding.claim_stability,
}
CLAIMS = tuple(Claim(text, _JUDGES[text.key]) for text in CLAIM_TEXTS)


def runs_available(report: dict) -> tuple[int, int]:
    """(finished runs, runs) of a study report."""
    return sum(1 for c in report.get("cells", {}).values() if c.get("available")), len(report.get("cells", {}))


def runs_count(report: dict) -> str:
    """"k/n runs" — or, where the study reuses runs of another, "new runs a/b, reused c" (a reused run
    was trained by the study named in its summary; a run still to come counts as new)."""
    cells = report.get("cells", {}).values()
    reused = sum(1 for c in cells if c.get("available") and c.get("trained_in") not in (None, report["study"]))
    available, total = runs_available(report)
    if not reused:
        return f"{available}/{total} runs"
    return f"new runs {available - reused}/{total - reused}, reused {reused}"


def runs_note(report: dict) -> str:
    o = report["options"]
    cut = "".join(f" ({t}-type: the first {n})" for t, n in (o.get("seeds_for") or {}).items())
    return (f"paper's budgets × {o['steps_scale']:g}, seeds {','.join(map(str, o['seeds']))}{cut}; "
            f"{runs_count(report)}")


ARMS = {"C1": ("ste", "none"), "C2": ("ste", "ohe"), "C6": ("ste", "ohe", "none"), "C7": ("ste", "ohe", "none")}
"""The encodings a claim's comparisons use; the curriculum and scratch claims use every cell of a setup."""


def _judged(claim: Claim, report: dict | None) -> list[Row]:
    rows = claim.judge(report)
    judge(rows)
    return rows


def _provenance_lines(claim: Claim, report: dict) -> list[str]:
    """Per setup, where the cells a claim compares mix CPUs or compute dtypes: one line saying so."""
    out = []
    for t in report["options"].get("types", []):
        names = [n for n, c in report.get("cells", {}).items() if c.get("available")
                 and c.get("labels", {}).get("types") == t
                 and (claim.key not in ARMS or c.get("labels", {}).get("encoding") in ARMS[claim.key])]
        note = mixed_provenance(report, names)
        if note:
            out.append(f"- {t}-type runs compared here: {note}.")
    return out


def _verdict_cell(claim: Claim, rows: list[Row], report: dict | None, world: str) -> str:
    verdict = claim_verdict(rows)
    shown = f"**{verdict}**{undecided_note(rows)}"
    if report is not None and report["options"]["steps_scale"] != 1 and verdict != NOT_RUN:
        shown += " (reduced budget)"
    if report is None:
        return shown
    return (f"{shown} — [{claim.text.study}](results/{world}/{claim.text.study}/report.md), "
            f"{runs_note(report)}")


def _row_lines(r: Row) -> list[str]:
    role = "deciding" if r.deciding else "reported, not part of the verdict"
    reads = f" — reads {r.rule.reads}" if r.rule.reads else ""
    out = [f"- `{r.rule.id}` {r.rule.label} ({r.rule.statistic}; *{role}*{reads}): **{r.verdict}**"]
    for o in r.outcomes:
        status = {UNDECIDABLE: "cannot be decided", WAITING: "interim", MISSING: "not run"}.get(o.status, o.status)
        p = p_text(o, r.deciding)
        out.append(f"  - {o.line}{'; ' + p if p else ''} → {status}.{' ' + o.after + '.' if o.after else ''}")
    out += [f"  - {n}" for n in r.notes]
    return out


def _seed_lines(reports: dict) -> list[str]:
    """Per world and setup: its seed count, why, and what a two-sided
    Welch test at α detects there."""
    lines = ["## Seeds: why each setup has the count it has, and what it can detect", "",
             "Seven seeds per setup is the paper's count (Section V: “seven independent training runs”). A world "
             "whose whole grid at every seed would exceed the seed allowance "
             f"({hms(ALL_SEEDS_BUDGET_S)} of compute, measured per kind of run) is cut with `--seeds-for`; the cut is "
             "stated beside every verdict. Detectable difference: the standardised difference (Cohen's d) that a "
             f"two-sided Welch test at α = {ALPHA:g} finds with 80% power (noncentral t), and in reward units at "
             "the pooled SD of STE and one-hot's final rewards; Holm lowers α further for a claim's smaller p-values. "
             "Permutation tests need n ≥ 4 a side to reach p < 0.05 at all.", "",
             "| world | setup | seeds | why | detectable d (80% power) | ≈ final reward / 1000 steps |",
             "| --- | --- | ---: | --- | ---: | ---: |"]
    for world in WORLDS:
        rep = reports[world].get("compare_encodings")
        if rep is None:
            continue
        cut = rep["options"].get("seeds_for") or {}
        for t in rep["options"]["types"]:
            n = int(cut.get(str(t), len(rep["options"]["seeds"])))
            why = ("the paper's count" if str(t) not in cut else
                   f"cut from {len(rep['options']['seeds'])}: the grid at every seed was over the allowance")
            d = stats.detectable_effect(n, n) if n >= 2 else None
            sds = [rep.get("groups", {}).get(f"{t}/{e}", {}).get("std") for e in ("ste", "ohe")]
            pooled = (sum(s * s for s in sds) / 2) ** 0.5 if all(s is not None for s in sds) else None
            lines.append(f"| {world} | {t}-type | {n} | {why} | {fmt(d, '.2f')} | "
                         f"{fmt(d * pooled) if d is not None and pooled is not None else '–'} |")
    return lines + [""]


def _rules_lines() -> list[str]:
    lines = ["## Registered tests", "",
             f"Every test, as fixed in `warp_het/studies/claims/rules.py` on {REGISTERED[0]} ({REGISTERED[1]}); "
             "“first fixed” is when the test's quantity and comparison were first fixed, “had seen” the results that "
             f"existed then; Holm's correction, exact permutation p, the decidability rule and the deciding roles "
             f"are all of {REGISTERED[0]}. Nothing here was fixed before its data except the rows first fixed on "
             f"{FIRST_RULES[0]} (before any run); the rules of {REGISTERED[0]} are registered for every run after that "
             "date.", "",
             "| test | claim | deciding | statistic | first fixed | had seen |", "| --- | --- | --- | --- | --- | --- |"]
    for r in RULES:
        lines.append(f"| `{r.id}` {r.label} | {r.claim} | {'yes' if r.deciding else 'no'} | {r.statistic} | "
                     f"{r.since[0]} ({r.since[1]}) | {r.seen} |")
    lines += ["", "## How the tests changed", ""]
    for c in HISTORY:
        lines.append(f"- **{c.when[0]} ({c.when[1]})**, after {c.after}: {c.what}"
                     + (f" Verdicts under these rules: {c.verdicts}." if c.verdicts else ""))
    return lines + [""]


def _intro() -> list[str]:
    return ["# Reproduction of the paper's claims", "",
            "Generated by `python -m pipelines.reproduction` from `results/<world>/<study>/report.json` (each study's "
            "`report.md` has the full tables and plots), in both worlds: `default` (16 rays, one decision per 0.1 s "
            "step) and `paper_scale` (Table II's 8,010-input grid observation, 0.02 s physics steps, a decision every "
            "5; README). Each claim quotes the paper's sentences and lists its tests; the *deciding* ones give the "
            f"verdict, after Holm's correction within the claim in that world (α = {ALPHA:g}): *reproduced* when "
            "every deciding test holds, *not reproduced* when none does, *partly* otherwise; a test whose smallest "
            "attainable p at its n is not below α *cannot be decided* and is left out; *interim* while runs are "
            "still to come; *not yet run* without results. The tests and when they were fixed: “Registered tests” and “How the tests "
            "changed” below. Numbers: per arena per 1000 steps (paper_scale: per 1000 decisions) "
            "in a 1000-step evaluation of each seed's final policy on fresh arenas; mean ± sample SD over seeds; "
            "Δ with its 95% CI. Our worlds are 2-D Warp abstractions of the paper's Unity scene (docs/DESIGN.md §2): "
            "absolute numbers are not expected to match the paper's; the comparisons are what is tested. The "
            "`paper_scale` world's grid sensor follows ML-Agents' GridSensor wall rule since 2026-12-19 (commit "
            "c93f0e4); its results under the rule before it are retired (results/README.md).", "",
            "| claim | " + " | ".join(f"`{w}` world" for w in WORLDS) + " |",
            "| --- | " + " | ".join("---" for _ in WORLDS) + " |"]


def reproduction_markdown(results_dir: str | Path = RESULTS_DIR) -> tuple[str, dict]:
    """REPRODUCTION.md and its verdicts ({"verdicts": {world: {claim: verdict}}, "rows": ...})."""
    results_dir = Path(results_dir)
    reports = {w: {s: load_report(results_dir, w, s) for s in STUDIES} for w in WORLDS}
    judged = {w: {c.key: _judged(c, reports[w][c.text.study]) for c in CLAIMS} for w in WORLDS}
    verdicts = {w: {c.key: claim_verdict(judged[w][c.key]) for c in CLAIMS} for w in WORLDS}
    lines = _intro()
    for c in CLAIMS:
        cells = [_verdict_cell(c, judged[w][c.key], reports[w][c.text.study], w) for w in WORLDS]
        lines.append(f"| {c.key}: {c.text.title} | " + " | ".join(cells) + " |")
    lines += ["", "## Evidence", ""]
    for c in CLAIMS:
        lines += [f"### {c.key}: {c.text.title}", ""]
        lines += [f"> {where}: “{sentence}”" for where, sentence in c.text.quotes] + [""]
        for w in WORLDS:
            rep, rows = reports[w][c.text.study], judged[w][c.key]
            lines += [f"**`{w}` world: {verdicts[w][c.key]}**{undecided_note(rows)}"
                      + (f" ({runs_note(rep)})" if rep else ""), ""]
            if rep is None:
                flag = "" if w == DEFAULT_WORLD else f" --world {w}"
                lines += [f"- not yet run: `python -m pipelines.{c.text.study}{flag}`", ""]
                continue
            for r in rows:
                lines += _row_lines(r)
            lines += _provenance_lines(c, rep)
            lines.append("")
    lines += _seed_lines(reports)
    scaling = reports.get(DEFAULT_WORLD, {}).get("type_scaling")
    lines += scaling_markdown(scaling, f"results/{DEFAULT_WORLD}/type_scaling/report.md")
    discussion = results_dir / DISCUSSION_FILE
    if discussion.is_file():
        lines += ["## Discussion", "", render_discussion(discussion.read_text(), results_dir).strip(), ""]
    lines += _rules_lines()
    lines += _wall_lines(reports)
    data = {"verdicts": verdicts,
            "rows": {w: {k: [{"id": r.rule.id, "deciding": r.deciding, "verdict": r.verdict,
                              "outcomes": [{"setup": o.setup, "p": o.p, "p_adj": o.p_adj, "status": o.status}
                                           for o in r.outcomes]}
                             for r in rows] for k, rows in judged[w].items()} for w in WORLDS}}
    return "\n".join(lines) + "\n", data


def _wall_lines(reports: dict) -> list[str]:
    lines = ["## Wall time on this machine", "",
             "| world | study | runs | compute wall time of the runs it trained | CPU, matmul dtype: runs | "
             "invocations | their wall time | failed or missing |", "| --- | --- | ---: | ---: | --- | ---: | ---: | --- |"]
    notes = []
    for world in WORLDS:
        total, got = 0.0, reports[world]
        for study in STUDIES:
            rep = got[study]
            if rep is None:
                where = ("default world only" if study not in PAPER_STUDIES and world != DEFAULT_WORLD
                         else "not yet run")
                lines.append(f"| {world} | {study} | – | – | – | – | – | {where} |")
                continue
            wall, cells = rep["wall"], rep["cells"]
            missing = [n for n, cell in cells.items() if not cell["available"]]
            total += (wall.get("cells_wall_s") or 0.0) if study in PAPER_STUDIES else 0.0
            shown = ", ".join(missing[:6]) + (f" and {len(missing) - 6} more" if len(missing) > 6 else "")
            trained_on = "; ".join(f"{describe_provenance(p['cpu'], p['dtype'], p['source'])}: {p['runs']}"
                                   for p in wall.get("provenance") or []) or "–"
            lines.append(f"| {world} | {study} | {runs_count(rep)} | {hms(wall.get('cells_wall_s'))} | {trained_on} | "
                         f"{wall.get('invocations')} | {hms(wall.get('invocations_wall_s'))} | {shown or 'none'} |")
        grid = (f"**{hms(total)}** ({total / GRID_GOAL_S:.1f}× the {hms(GRID_GOAL_S)} goal)"
                if any(got[s] for s in PAPER_STUDIES) else "–")
        lines.append(f"| {world} | **the paper's grid** ({', '.join(PAPER_STUDIES)}) | | {grid} | | | | |")
        estimates = [(s, e) for s in PAPER_STUDIES
                     if got[s] is not None and (e := all_seeds_wall_s(got[s])) is not None]
        if estimates and (o := got[estimates[0][0]]["options"]):
            cut = ", ".join(f"{t}-type the first {n}" for t, n in o["seeds_for"].items())
            per, total_e = ", ".join(f"{s} {hms(e)}" for s, e in estimates), sum(e for _, e in estimates)
            over = f", over the {hms(ALL_SEEDS_BUDGET_S)} allowed for all seeds" * (total_e > ALL_SEEDS_BUDGET_S)
            notes.append(f"`{world}`: seeds cut by `--seeds-for` ({cut} of {len(o['seeds'])}). At all the seeds (the "
                         f"median measured wall time of each kind of run × the seeds): {per}; together "
                         f"**{hms(total_e)}**{over}.")
    lines += ["", "A run shared by studies (the STE het runs, the curriculum col runs) is counted once, in the study "
              "that trained it first; wall time is measured from the start of a run's pipeline to its end (evaluation, "
              "plots and MLflow logging included; a run resumed after a stop: its last attempt plus the training "
              "iterations of the attempts before it). Invocations: the recorded ones (one killed outright leaves no "
              "record). Runs that shared the two cores with other work (test suites, builds) took longer: "
              "BENCHMARKS.md (\"The default-world paper grid on an idle machine\") times that grid alone."]
    return lines + (["", *notes] if notes else [])


__all__ = ["CLAIMS", "PAPER_STUDIES", "STUDIES", "ALL_SEEDS_BUDGET_S", "GRID_GOAL_S", "reproduction_markdown", "runs_available",
           "NOT_RUN"]
