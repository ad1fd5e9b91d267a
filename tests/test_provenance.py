"""Provenance per run: what a new summary records, what `provenance()` tells of old ones, and the
notes and counts the reports build from it."""

from __future__ import annotations

import importlib.metadata
import json
import sys

import pytest
import torch

from warp_het.cpus import cpu_model, usable_cpus
from warp_het.curriculum.settings import PipelineSettings
from warp_het.rl import policy as policy_module
from warp_het.studies import summaries
from warp_het.studies.cell import Cell
from warp_het.studies.context import StudyContext
from warp_het.studies.engine import Study
from warp_het.studies.options import StudyOptions
from warp_het.studies.reports import sections as report_sections


def finished_cell(tmp_path, **training) -> tuple[Cell, dict]:
    """A one-stage smoke cell and its stage results as a finished pipeline returns them (history and
    evaluation table on disk, so no MLflow client is needed)."""
    settings = PipelineSettings.smoke(stages=("het",), training=tuple(training.items()))
    history, table = tmp_path / "history.json", tmp_path / "evaluation.json"
    history.write_text(json.dumps([{"agent_steps": 98_304.0, "cum_reward_per_1000": 1.0}]))
    table.write_text(json.dumps({"rows": [], "types": ["A", "B", "C"], "mode": "het"}))
    results = {"het": {"run_id": "r" * 32, "summary": {}, "final_train": {}, "history": str(history),
                       "table": str(table)}}
    return Cell("het-3type-ste-seed0", settings, {"types": 3}), results


def test_make_summary_records_provenance(tmp_path):
    cell, results = finished_cell(tmp_path)
    s = summaries.make_summary("study", cell, results, None, None, None, "trained", 12.0)
    p = s["provenance"]
    assert "cpu" not in s and p["cpu"] == cpu_model() != ""
    assert p["dtype"] == str(policy_module.PolicyConfig().resolved_dtype()).removeprefix("torch.")
    assert p["compute_dtype"] == "auto"
    assert p["learner_threads"] == min(torch.get_num_threads(), usable_cpus())
    assert p["torch"] == torch.__version__ and p["warp"] == importlib.metadata.version("warp-lang") != ""
    assert "provenance" not in s["settings"]  # never part of the pipeline key
    assert summaries.provenance(s) == {"cpu": p["cpu"], "dtype": p["dtype"], "source": "recorded",
                                       "why": "recorded by the process that trained it"}


def test_summary_dtype_is_resolved_like_the_learner(tmp_path, monkeypatch):
    """"auto" follows `bfloat16_matmul_is_fast` on the machine; the settings can fix the dtype."""
    cell, results = finished_cell(tmp_path)
    monkeypatch.setattr(policy_module, "bfloat16_matmul_is_fast", lambda: True)
    assert summaries.make_summary("s", cell, results, None, None, None, "trained", 1.0)["provenance"]["dtype"] == "bfloat16"
    monkeypatch.setattr(policy_module, "bfloat16_matmul_is_fast", lambda: False)
    assert summaries.make_summary("s", cell, results, None, None, None, "trained", 1.0)["provenance"]["dtype"] == "float32"
    fixed, results = finished_cell(tmp_path, compute_dtype="bfloat16")
    p = summaries.make_summary("s", fixed, results, None, None, None, "trained", 1.0)["provenance"]
    assert (p["dtype"], p["compute_dtype"]) == ("bfloat16", "bfloat16")


def old_summary(world: str = "default", steps: int = 10_000_000, wall_s: float = 60.0, **top) -> dict:
    """A summary as committed before provenance was recorded: one trained het stage."""
    stage = {"run_id": "r" * 32, "steps": steps, "adopted": False, "wall_s": wall_s,
             "curve": [{"agent_steps": 98_304.0}, {"agent_steps": float(steps)}]}
    return {"source": "trained", "settings": {"world": world, "training": {}}, "stages": {"het": stage}, **top}


def test_provenance_of_old_summaries():
    fast = summaries.provenance(old_summary(wall_s=60.0))  # 166,667 agent-steps/s > 1.3 x 92,522
    assert (fast["dtype"], fast["source"], fast["cpu"]) == ("bfloat16", "inferred", None)
    assert fast["why"].startswith("inferred: AMX bfloat16 (from its iteration times") and "166,667" in fast["why"]
    assert "92,522" in fast["why"] and "default world" in fast["why"]
    slow = summaries.provenance(old_summary(wall_s=100.0))  # 100,000: a float32 machine could do that
    assert (slow["dtype"], slow["source"]) == (None, "unknown") and "100,000" in slow["why"]
    # per world: 10M decisions in 500 s is AMX speed in paper_scale (> 1.3 x 4,670), 2,000 s is not
    assert summaries.provenance(old_summary("paper_scale", wall_s=500.0))["dtype"] == "bfloat16"
    assert summaries.provenance(old_summary("paper_scale", wall_s=2_000.0))["source"] == "unknown"
    # the threshold itself: just below 1.3 x the float32 peak is unknown
    edge = 10_000_000 / (1.3 * 92_522)
    assert summaries.provenance(old_summary(wall_s=edge * 1.001))["source"] == "unknown"
    assert summaries.provenance(old_summary(wall_s=edge * 0.999))["source"] == "inferred"
    assert summaries.provenance(old_summary(wall_s=60.0, source="resumed"))["source"] == "unknown"
    assert summaries.provenance(old_summary(wall_s=None))["why"] == "unknown: no stage wall time to judge by"


def test_provenance_counts_trained_stages_only():
    s = old_summary(wall_s=60.0)
    s["stages"] = {"het": {**s["stages"]["het"], "adopted": True, "wall_s": None},
                   "seq": {**s["stages"]["het"], "wall_s": 200.0}}  # 50,000 agent-steps/s of its own
    assert summaries.provenance(s)["source"] == "unknown" and "its seq stage" in summaries.provenance(s)["why"]
    s["stages"]["seq"]["wall_s"] = 50.0
    assert summaries.provenance(s)["dtype"] == "bfloat16"


def test_provenance_of_recorded_cpu_without_amx():
    epyc = summaries.provenance(old_summary(wall_s=150.0, cpu="AMD EPYC"))
    assert (epyc["cpu"], epyc["dtype"], epyc["source"]) == ("AMD EPYC", "float32", "inferred")
    assert epyc["why"].startswith("inferred: float32 (recorded CPU has no AMX")
    # faster than float32 ever ran there: the record and the evidence disagree
    assert summaries.provenance(old_summary(wall_s=50.0, cpu="AMD EPYC"))["source"] == "unknown"
    xeon = summaries.provenance(old_summary(wall_s=60.0, cpu="Intel(R) Xeon(R) Processor"))
    assert (xeon["cpu"], xeon["dtype"]) == ("Intel(R) Xeon(R) Processor", "bfloat16")
    fixed = old_summary(wall_s=1e6)
    fixed["settings"]["training"] = {"compute_dtype": "float32"}
    assert summaries.provenance(fixed)["dtype"] == "float32"


def report_of(*provenances) -> dict:
    cells = {f"c{i}": {"available": True, "provenance": p} for i, p in enumerate(provenances)}
    cells["gone"] = {"available": False}
    return {"cells": cells}


BF16 = {"cpu": None, "dtype": "bfloat16", "source": "inferred", "why": "..."}
EPYC = {"cpu": "AMD EPYC", "dtype": "float32", "source": "recorded", "why": "..."}
XEON = {"cpu": "Intel(R) Xeon(R) Processor", "dtype": "bfloat16", "source": "recorded", "why": "..."}
UNKNOWN = {"cpu": None, "dtype": None, "source": "unknown", "why": "..."}


def test_mixed_provenance():
    report = report_of(*[BF16] * 10, *[EPYC] * 4)
    assert summaries.mixed_provenance(report, list(report["cells"])) == \
        "arms mix CPUs and dtypes: bfloat16 (inferred) on an unrecorded CPU 10, float32 on AMD EPYC 4"
    assert summaries.mixed_provenance(report, ["c0", "c1", "gone"]) is None
    report = report_of(BF16, BF16, UNKNOWN)
    assert summaries.mixed_provenance(report, ["c0", "c1", "c2"]) == \
        "dtypes not known for every run (they may or may not differ): bfloat16 (inferred) 2, unknown 1"
    report = report_of(BF16, XEON)
    assert summaries.mixed_provenance(report, ["c0", "c1"]) == (
        "CPUs not known for every run (they may or may not differ): bfloat16 on Intel(R) Xeon(R) Processor 1, "
        "bfloat16 (inferred) on an unrecorded CPU 1")
    report = {"cells": {"old": {"available": True}, "new": {"available": True, "provenance": EPYC}}}
    assert summaries.mixed_provenance(report, ["old", "new"]) == (
        "CPUs and dtypes not known for every run (they may or may not differ): float32 on AMD EPYC 1, unknown on an "
        "unrecorded CPU 1")
    with pytest.raises(KeyError):
        summaries.mixed_provenance(report, ["typo"])


def test_runs_section_counts_provenance(tmp_path):
    cells = [Cell(n, None, {}) for n in ("a", "b", "c")]
    recorded = {**old_summary(), "study": "s", "wall_s": 60.0, "provenance": {"cpu": "AMD EPYC", "dtype": "float32"}}
    found = {"a": recorded, "b": {**old_summary(wall_s=60.0), "study": "s", "wall_s": 60.0},
             "c": {**old_summary(wall_s=60.0), "study": "s", "wall_s": 61.0}}
    ctx = StudyContext("s", cells, found, {}, None, tmp_path, [], {}, {})
    assert report_sections.wall_times(ctx)["provenance"] == [
        {"cpu": None, "dtype": "bfloat16", "source": "inferred", "runs": 2},
        {"cpu": "AMD EPYC", "dtype": "float32", "source": "recorded", "runs": 1}]
    text = report_sections.runs_section(ctx)
    assert ("Runs this study trained, by CPU and matmul dtype: CPU not recorded, bfloat16 (inferred) 2, AMD EPYC, "
            "float32 1 (wall times on different CPUs or dtypes do not compare); runs summarised before provenance") in text


def test_report_json_cells_carry_provenance(tmp_path):
    """--report-only over a committed old summary: its cell in report.json holds `provenance()`."""
    opts = StudyOptions(results_dir=str(tmp_path / "results"), preset="smoke")
    cell, _ = finished_cell(tmp_path)
    summary = {**old_summary(wall_s=60.0), "format": summaries.SUMMARY_FORMAT, "study": "s", "cell": cell.name,
               "key": cell.key, "wall_s": 60.0, "finished_at": "2026-12-16T00:00:00+00:00"}
    runs = opts.study_root / "s" / "runs"
    runs.mkdir(parents=True)
    (runs / f"{cell.name}-{cell.key}.json").write_text(json.dumps(summary))
    study = Study("s", [cell], opts, lambda ctx: ("", {}), out=sys.stderr)
    assert study.run(report_only=True) == 0
    data = json.loads((opts.study_root / "s" / "report.json").read_text())
    assert data["cells"][cell.name]["provenance"] == summaries.provenance(summary)
    assert data["cells"][cell.name]["provenance"]["dtype"] == "bfloat16"
    assert data["wall"]["provenance"] == [{"cpu": None, "dtype": "bfloat16", "source": "inferred", "runs": 1}]
