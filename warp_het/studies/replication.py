"""The default world's registered replication beside its original grid, and REPRODUCTION.md as a whole.

The replication (`claims.rules.REPLICATION_SEEDS`, seeds 7–13) runs the default world's paper grid
again on seeds no rule has seen, from a pinned install, into `<results>/replication/default/`
(`summaries.REPLICATION`). It is judged here by the claims' own judges, called as REPRODUCTION.md's
columns call them (`CLAIMS[*].judge`, then `verdicts.judge`): nothing under `claims/` or
`stats.py` changed for it after its first run, so its verdicts are the registered rules' verdicts.

`reproduction_page` is REPRODUCTION.md: `claims.reproduction.reproduction_markdown` (the original
columns) with the replication's section placed before the evidence: each claim's verdict on seeds
0–6 and 7–13 and whether they agree, every test row side by side with the rows that differ marked,
the code each column's runs were trained by (grouped by code hash), the replication's compute per
study, and the power of the deciding tests (`studies.power`).
"""

from __future__ import annotations

from collections import Counter
from pathlib import Path

from warp_het.sim.presets import DEFAULT_WORLD
from warp_het.studies.claims.reproduction import CLAIMS, PAPER_STUDIES, reproduction_markdown, runs_note
from warp_het.studies.claims.rules import REPLICATION_SEEDS
from warp_het.studies.claims.verdicts import INTERIM, NOT_RUN, Row, claim_verdict, judge, p_text
from warp_het.studies.power import power_lines
from warp_het.studies.reports.markdown import hms
from warp_het.studies.summaries import REPLICATION, RESULTS_DIR, describe_provenance, load_report

WORLD = DEFAULT_WORLD
"""The world the replication repeats."""
EVIDENCE = "\n## Evidence\n"
"""Where the replication's section goes in `reproduction_markdown`'s page: before the evidence."""
UNFINISHED = (INTERIM, NOT_RUN)


def replication_dir(results_dir: str | Path) -> Path:
    """The replication's results dir (its <world>/<study>/ folders) under `results_dir`."""
    return Path(results_dir) / REPLICATION


def _reports(results_dir: Path) -> dict[str, dict | None]:
    return {study: load_report(results_dir, WORLD, study) for study in PAPER_STUDIES}


def _judged(reports: dict[str, dict | None]) -> dict[str, list[Row]]:
    out = {}
    for claim in CLAIMS:
        rows = claim.judge(reports[claim.text.study])
        judge(rows)
        out[claim.key] = rows
    return out


def agreement(original: str, replicated: str) -> bool | None:
    """Whether two verdicts agree; None while either is unfinished (interim, not yet run)."""
    if original in UNFINISHED or replicated in UNFINISHED:
        return None
    return original == replicated


def _status(rows: list[Row], rule_id: str, setup: str):
    for r in rows:
        if r.rule.id == rule_id:
            for o in r.outcomes:
                if o.setup == setup:
                    return r, o
    return None, None


def _shown(row: Row | None, outcome) -> str:
    if outcome is None:
        return "–"
    p = p_text(outcome, row.deciding)
    return outcome.status + (f", {p}" if p else "")


def compare(results_dir: str | Path = RESULTS_DIR) -> dict:
    """{"claims": [{claim, original, replicated, agree, rows: [{id, deciding, setup, original, replicated,
    differs}]}], "reports": {"original": {study: report}, "replication": {...}}} for the default world."""
    results_dir = Path(results_dir)
    reports = {"original": _reports(results_dir), "replication": _reports(replication_dir(results_dir))}
    judged = {column: _judged(reps) for column, reps in reports.items()}
    claims = []
    for claim in CLAIMS:
        rows_o, rows_r = judged["original"][claim.key], judged["replication"][claim.key]
        verdicts = (claim_verdict(rows_o), claim_verdict(rows_r))
        rows = []
        for r in rows_o:
            setups = [o.setup for o in r.outcomes]
            setups += [o.setup for rr in rows_r if rr.rule.id == r.rule.id for o in rr.outcomes if o.setup not in setups]
            for setup in setups:
                (ro, oo), (rr, orr) = _status(rows_o, r.rule.id, setup), _status(rows_r, r.rule.id, setup)
                differs = (oo is not None and orr is not None and orr.status not in (INTERIM, "missing")
                           and oo.status != orr.status)
                rows.append({"id": r.rule.id, "label": r.rule.label, "deciding": r.deciding, "setup": setup,
                             "original": _shown(ro, oo), "replicated": _shown(rr, orr), "differs": differs})
        claims.append({"claim": claim.key, "title": claim.text.title, "study": claim.text.study,
                       "original": verdicts[0], "replicated": verdicts[1],
                       "agree": agreement(*verdicts), "rows": rows})
    return {"claims": claims, "reports": reports}


def _agree_text(agree: bool | None) -> str:
    return {True: "yes", False: "**no**", None: "– (not finished)"}[agree]


def _code_groups(report: dict) -> Counter:
    """(commit, code hash, dirty) -> runs, over a report's finished cells (None: not recorded)."""
    groups = Counter()
    for cell in report.get("cells", {}).values():
        if cell.get("available"):
            code = cell.get("code") or {}
            groups[(code.get("commit"), code.get("code_hash"), code.get("dirty"))] += 1
    return groups


def _code_text(key: tuple) -> str:
    commit, code_hash, dirty = key
    if code_hash is None:
        return "code not recorded"
    return (f"code {code_hash}, commit {commit[:7] if commit else 'unknown'}"
            + (", dirty tree" if dirty else ", clean tree" if dirty is False else ""))


def _code_lines(reports: dict) -> list[str]:
    lines = ["| column | study | runs by the code that trained them |", "| --- | --- | --- |"]
    for column, name in (("original", "seeds 0–6"), ("replication", "seeds 7–13")):
        for study in PAPER_STUDIES:
            report = reports[column][study]
            if report is None:
                continue
            groups = _code_groups(report)
            shown = "; ".join(f"{_code_text(k)}: {n}" for k, n in sorted(groups.items(), key=lambda kv: -kv[1]))
            mixed = " — **mixes code**" if len([k for k in groups if k[1] is not None]) > 1 else ""
            lines.append(f"| {name} | {study} | {shown or '–'}{mixed} |")
    return lines


def _wall_lines(reports: dict[str, dict | None]) -> list[str]:
    lines = ["| study | runs | compute wall time of the runs it trained | CPU, matmul dtype: runs |",
             "| --- | ---: | ---: | --- |"]
    total = 0.0
    for study in PAPER_STUDIES:
        report = reports[study]
        if report is None:
            lines.append(f"| {study} | – | – | not yet run |")
            continue
        wall = report["wall"]
        total += wall.get("cells_wall_s") or 0.0
        trained_on = "; ".join(f"{describe_provenance(p['cpu'], p['dtype'], p['source'])}: {p['runs']}"
                               for p in wall.get("provenance") or []) or "–"
        done = sum(1 for c in report["cells"].values() if c.get("available"))
        lines.append(f"| {study} | {done}/{len(report['cells'])} | {hms(wall.get('cells_wall_s'))} | {trained_on} |")
    lines.append(f"| **the grid** | | **{hms(total)}** | |")
    return lines


def replication_lines(found: dict, power_lines: list[str] | None = None) -> list[str]:
    """The replication's section of REPRODUCTION.md from `compare`'s result (see the module docstring)."""
    reports = found["reports"]
    seeds = f"{REPLICATION_SEEDS[0]}–{REPLICATION_SEEDS[-1]}"
    lines = [f"## Replication: the `{WORLD}` world on seeds {seeds}", "",
             f"The `{WORLD}` world's verdicts above rest on runs that were read before the registered tests were "
             f"written. The replication runs the same cells (the same settings but the seed) on seeds {seeds}, which "
             "no rule has seen, from a pinned install of one commit, and judges them by the registered tests as "
             "they stood at that commit (`warp_het/studies/claims/` and `stats.py`; "
             "`claims.rules.REPLICATION_SEEDS`): no rule was changed for it. The commits that touched that code "
             "between the registration (f1a80ab) and the replication's start were display or refactoring: each "
             "one's judges, replayed on the committed reports, give the same outcomes and verdicts "
             "([docs/judging_replay.md](docs/judging_replay.md)). Seeds 0–6 keep their verdicts; where "
             "the two disagree both stay, with the rows that differ. Its results: "
             f"`results/{REPLICATION}/{WORLD}/` (one report per study).", "",
             "| claim | seeds 0–6 | seeds " + seeds + " (replication) | agree |", "| --- | --- | --- | --- |"]
    for c in found["claims"]:
        rep = reports["replication"][c["study"]]
        where = (f" — [{c['study']}](results/{REPLICATION}/{WORLD}/{c['study']}/report.md), {runs_note(rep)}"
                 if rep else "")
        lines.append(f"| {c['claim']}: {c['title']} | **{c['original']}** | **{c['replicated']}**{where} | "
                     f"{_agree_text(c['agree'])} |")
    lines += ["", "### Every test on both seed sets", "",
              "Each test row's outcome per type setup on seeds 0–6 and on the replication's seeds (status, raw p and, "
              "for deciding rows, Holm's p within the claim); ⚠ marks a row whose outcome differs between the two.", ""]
    for c in found["claims"]:
        lines += [f"**{c['claim']}: {c['title']}** — seeds 0–6 {c['original']}, replication {c['replicated']}", "",
                  "| test | deciding | setup | seeds 0–6 | seeds " + seeds + " |", "| --- | --- | --- | --- | --- |"]
        for r in c["rows"]:
            mark = " ⚠" if r["differs"] else ""
            lines.append(f"| `{r['id']}`{mark} | {'yes' if r['deciding'] else 'no'} | {r['setup']} | {r['original']} | "
                         f"{r['replicated']} |")
        lines.append("")
    lines += ["### The code behind each column", "",
              "Runs grouped by the hash of the sources that set their numbers (`warp_het.code_version`: the kernels, "
              "simulator, learner with its C++ first layer and build flags, runners and curriculum), with the commit "
              "and tree state each run recorded. Runs summarised before 2026-12-25 did not record their code.", ""]
    lines += _code_lines(reports) + [""]
    lines += ["### The replication's compute", "", *_wall_lines(reports["replication"]), ""]
    return lines + (power_lines or [])


def reproduction_page(results_dir: str | Path = RESULTS_DIR) -> tuple[str, dict]:
    """REPRODUCTION.md (the original columns, then the replication's section before the evidence) and its
    data: `reproduction_markdown`'s, plus {"replication": {claim: {"original", "replicated", "agree"}}}."""
    text, data = reproduction_markdown(results_dir)
    if EVIDENCE not in text:
        raise ValueError("reproduction_markdown's page has no evidence heading to place the replication before")
    found = compare(results_dir)
    section = replication_lines(found, power_lines(Path(results_dir)))
    text = text.replace(EVIDENCE, "\n" + "\n".join(section) + "\n" + EVIDENCE, 1)
    data["replication"] = {c["claim"]: {k: c[k] for k in ("original", "replicated", "agree")} for c in found["claims"]}
    return text, data
