"""Older commits' claim judges replayed on the committed reports (`warp_het.studies.judging_replay`):
the comparison finds a changed status or p, and this checkout's own tree, run in a child process
through git, judges exactly as the working tree does."""

from __future__ import annotations

import copy
import shutil
from pathlib import Path

import pytest

from warp_het.studies.claims.reproduction import reproduction_markdown
from warp_het.studies.judging_replay import differences, replay

ROOT = Path(__file__).resolve().parent.parent


def judged() -> dict:
    _, data = reproduction_markdown(ROOT / "results")
    return {"verdicts": data["verdicts"], "rows": data["rows"]}


def test_differences_find_a_changed_outcome_and_verdict():
    today = judged()
    same = differences(copy.deepcopy(today), today)
    assert same["differing"] == [] and same["outcomes"] > 100 and same["verdicts"] == 22
    old = copy.deepcopy(today)
    outcome = old["rows"]["default"]["C1"][0]["outcomes"][0]
    outcome["p"] *= 1.5
    old["verdicts"]["default"]["C7"] = "reproduced"
    found = differences(old, today)["differing"]
    assert len(found) == 2 and any(line.startswith("default C1.final 2-type:") for line in found)
    assert "default C7: verdict 'reproduced' -> 'not reproduced'" in found
    del old["rows"]["paper_scale"]["C2"][0]
    assert "paper_scale C2.final: new row" in differences(old, today)["differing"]


@pytest.mark.skipif(shutil.which("git") is None, reason="needs git")
def test_head_replayed_through_git_judges_as_the_working_tree():
    found = replay(ROOT, ["HEAD"], ROOT / "results")
    assert found[0]["outcomes"] > 100 and found[0]["verdicts"] == 22 and found[0]["differing"] == []
