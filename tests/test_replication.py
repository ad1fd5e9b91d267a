"""The default world's registered replication beside its original (`warp_het.studies.replication`):
verdicts side by side and their agreement, the rows that differ, the code behind each column, and
REPRODUCTION.md with the replication's section before the evidence."""

from __future__ import annotations

import json
import shutil
from collections import Counter
from pathlib import Path

from warp_het.studies import replication
from warp_het.studies.claims.reproduction import PAPER_STUDIES
from warp_het.studies.summaries import mixed_code, mixed_provenance

ROOT = Path(__file__).resolve().parent.parent


def results_with_replication(tmp_path: Path, change=None) -> Path:
    """A results dir holding the committed default-world reports as the original and, as the
    replication, the same reports (`change(study, report)` may alter them first)."""
    results = tmp_path / "results"
    for study in PAPER_STUDIES:
        report = json.loads((ROOT / "results" / "default" / study / "report.json").read_text())
        for where in (results / "default" / study, results / "replication" / "default" / study):
            where.mkdir(parents=True, exist_ok=True)
            (where / "report.json").write_text(json.dumps(report))
        if change is not None:
            change(study, report)
            (results / "replication" / "default" / study / "report.json").write_text(json.dumps(report))
    return results


def test_agreement():
    assert replication.agreement("reproduced", "reproduced") is True
    assert replication.agreement("reproduced", "partly reproduced") is False
    assert replication.agreement("not reproduced", "interim") is None
    assert replication.agreement("not yet run", "reproduced") is None


def test_the_same_data_agrees_on_every_claim_and_row(tmp_path):
    found = replication.compare(results_with_replication(tmp_path))
    assert len(found["claims"]) == 11 and all(c["agree"] is True for c in found["claims"])
    assert all(not r["differs"] and r["original"] == r["replicated"] for c in found["claims"] for r in c["rows"])


def test_a_changed_row_is_marked_and_the_claim_disagrees(tmp_path):
    def no_better_than_none(study, report):
        if study == "compare_encodings":  # STE's final rewards become no encoding's: C1.final fails in both setups
            for t in (2, 3):
                report["per_seed"][f"{t}/ste"]["final"] = list(report["per_seed"][f"{t}/none"]["final"])

    found = replication.compare(results_with_replication(tmp_path, no_better_than_none))
    c1 = next(c for c in found["claims"] if c["claim"] == "C1")
    assert (c1["original"], c1["replicated"], c1["agree"]) == ("reproduced", "partly reproduced", False)
    differing = {(r["id"], r["setup"]) for r in c1["rows"] if r["differs"]}
    assert differing == {("C1.final", "2-type"), ("C1.final", "3-type")}
    assert all(c["agree"] for c in found["claims"] if c["study"] != "compare_encodings")
    lines = replication.replication_lines(found)
    assert any(line.startswith("| `C1.final` ⚠ | yes | 2-type | holds") and "| fails" in line for line in lines)
    assert "| C1: STE beats no type encoding, in final reward and in learning speed | **reproduced** | " \
           "**partly reproduced**" in "\n".join(lines)


def test_an_unfinished_replication_reads_not_finished(tmp_path):
    results = results_with_replication(tmp_path)
    shutil.rmtree(results / "replication")
    found = replication.compare(results)
    assert {c["replicated"] for c in found["claims"]} == {"not yet run"}
    assert all(c["agree"] is None for c in found["claims"])
    assert "– (not finished)" in "\n".join(replication.replication_lines(found))


def test_the_page_places_the_section_before_the_evidence_once(tmp_path):
    text, data = replication.reproduction_page(results_with_replication(tmp_path))
    head, evidence = text.split("\n## Evidence\n")
    assert "## Replication: the `default` world on seeds 7–13" in head and "## Replication" not in evidence
    assert text.count("\n## Evidence\n") == 1
    assert set(data["replication"]) == set(data["verdicts"]["default"])
    assert all(v["agree"] for v in data["replication"].values())


def code_report(*codes) -> dict:
    return {"cells": {f"c{i}": {"available": True, **({"code": code} if code else {})} for i, code in enumerate(codes)}}


def test_a_comparison_that_mixes_code_says_so():
    a = {"commit": "af19f18" + "0" * 33, "dirty": False, "code_hash": "c53147ba6ee7719c"}
    b = {"commit": "83233ca" + "0" * 33, "dirty": True, "code_hash": "14b4cc1717fc1e3d"}
    names = ["c0", "c1", "c2"]
    assert mixed_code(code_report(a, a, a), names) is None
    assert mixed_code(code_report(None, None, None), names) is None  # nothing recorded: nothing to tell
    assert mixed_code(code_report(a, a, b), names) == \
        "arms mix code: c53147ba6ee7719c (af19f18) 2, 14b4cc1717fc1e3d (83233ca, dirty) 1"
    assert mixed_code(code_report(a, None, None), names) == "arms mix code: not recorded 2, c53147ba6ee7719c (af19f18) 1"
    assert mixed_provenance(code_report(a, a, b), names) == mixed_code(code_report(a, a, b), names)
    groups = replication._code_groups(code_report(a, a, b))
    assert groups == {(a["commit"], a["code_hash"], False): 2, (b["commit"], b["code_hash"], True): 1}


def test_committed_replication_reports_have_one_clean_code():
    """Every finished cell of the committed replication's reports (written after each group; its run
    summaries are held by tests/test_keys.py from the first): one code hash, a clean tree."""
    groups = Counter()
    for path in sorted((ROOT / "results" / "replication" / "default").glob("*/report.json")):
        groups.update(replication._code_groups(json.loads(path.read_text())))
    assert len(groups) <= 1 and all(h is not None and dirty is False for _, h, dirty in groups), groups
