"""The paper's studies end to end at a tiny budget in a temp dir (2 seeds, 2-type, smoke preset).

Studies run in-process (one import of torch/warp/mlflow for all of them) with the inline runner
and one torch thread; together they train 12 runs of ~10k agent-steps. The chain: the encoding
study trains; the curriculum study adopts its STE het runs; scratch-vs-curriculum reuses the
curriculum's col runs. Statistics themselves are tested in test_stats.py.
"""

from __future__ import annotations

import io
import json
import math
import os
import re
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import holds
import numpy as np
import pytest

from pipelines import compare_encodings, curriculum_study, evaluate, reproduction, scratch_vs_curriculum, type_scaling
from warp_het.cpus import cpu_model
from warp_het.faults import FAIL_ENV
from warp_het.sim.config import ENCODINGS
from warp_het.studies import summaries as study_summaries
from warp_het.studies.options import StudyOptions
from warp_het.studies.reports import groups as report_groups, markdown as report_markdown
from warp_het.studies.reports import plots as report_plots, sections as report_sections

ROOT = Path(__file__).resolve().parent.parent
RUN_FLAGS = ["--types", "2", "--seeds", "2", "--preset", "smoke", "--steps-scale", "0.001", "--arenas", "8",
             "--eval-arenas", "2", "--gif-frames", "0", "--backend", "inline", "--runners", "1", "--no-progress"]


@pytest.fixture(scope="module")
def env(tmp_path_factory):
    import torch

    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # tiny matmuls: more threads only contend on a busy 2-core machine
    tmp = tmp_path_factory.mktemp("studies")
    flags = RUN_FLAGS + ["--results-dir", str(tmp / "results"), "--tracking-uri", f"sqlite:///{tmp}/mlruns/mlflow.db",
                         "--checkpoint-dir", str(tmp / "mlruns" / "checkpoints")]
    yield {"tmp": tmp, "flags": flags, "results": tmp / "results", "uri": f"sqlite:///{tmp}/mlruns/mlflow.db"}
    torch.set_num_threads(threads)


def run(module, argv):
    out = io.StringIO()
    code = module.main(list(argv), out=out)
    return code, out.getvalue()


def client(uri):
    from mlflow.tracking import MlflowClient

    return MlflowClient(tracking_uri=uri)


def all_runs(uri):
    c = client(uri)
    return c.search_runs([e.experiment_id for e in c.search_experiments()], max_results=1000)


def summaries(results: Path, study: str) -> dict[str, dict]:
    return {json.loads(p.read_text())["cell"]: json.loads(p.read_text()) for p in (results / "default" / study / "runs").glob("*.json")}


def table_rows(markdown: str, heading: str) -> list[list[str]]:
    """The body rows (cells) of the first markdown table after `heading` (header and rule dropped)."""
    lines = markdown.split(heading, 1)[1].splitlines()[1:]
    start = next(i for i, line in enumerate(lines) if line.startswith("|"))
    table = []
    for line in lines[start:]:
        if not line.startswith("|"):
            break
        table.append(line)
    return [[c.strip() for c in line.strip().strip("|").split("|")] for line in table[2:]]


def finite(text: str) -> bool:
    try:
        return math.isfinite(float(text.split()[0].replace(",", "")))
    except ValueError:
        return False


@pytest.fixture(scope="module")
def encoding_done(env):
    code, out = run(compare_encodings, env["flags"])
    assert code == 0, out[-3000:]
    return out


@pytest.fixture(scope="module")
def curriculum_done(env, encoding_done):
    code, out = run(curriculum_study, env["flags"])
    assert code == 0, out[-3000:]
    return out


@pytest.fixture(scope="module")
def scratch_done(env, curriculum_done):
    code, out = run(scratch_vs_curriculum, env["flags"])
    assert code == 0, out[-3000:]
    return out


# ------------------------------------------------------------------------------- encoding study
def test_encoding_study_report_has_every_table(env, encoding_done):
    study_dir = env["results"] / "default" / "compare_encodings"
    report = (study_dir / "report.md").read_text()
    for heading in ("## Table III", "## Table IV", "## Learning speed", "### Where STE's advantage comes from",
                    "## Table V", "## Fig. 3", "## Runs"):
        assert heading in report, heading
    rows = {r[0]: r[1:] for r in table_rows(report, "## Table III")}
    for label in ("Cum. Reward — ours", "Std. Dev. — ours"):
        assert len(rows[label]) == 5 and all(finite(v) for v in rows[label]), (label, rows[label])
    assert rows["Cum. Reward — paper"] == ["41.8", "77.2", "182.9", "–", "–"]  # no paper numbers for the ablations
    assert all(v.startswith("(") for v in rows["95% CI — ours"])
    tests = {r[0]: r[1:] for r in table_rows(report, "## Table IV")}
    assert list(tests["p-value — paper"]) == ["0.0007", "0.003", "–", "–"]
    for label in ("T-Statistic (Student) — ours", "Welch p", "p-value (Student) — ours"):
        assert all(finite(v) for v in tests[label]), (label, tests[label])
    speed = table_rows(report, "## Learning speed")
    assert [r[1] for r in speed] == ["No Type", "One Hot", "Signed Type", "Centred One Hot", "Scaled One Hot"]
    assert all(finite(r[2]) for r in speed) and all(r[3] == "–" or "reach)" in r[3] for r in speed)
    ablation = table_rows(report, "### Where STE's advantage comes from")
    assert [(r[1], r[2]) for r in ablation] == [(a, b) for a in ("Centred One Hot", "Scaled One Hot")
                                                for b in ("Signed Type", "One Hot")]
    table_v = table_rows(report, "## Table V")
    ours = [r for r in table_v if r[2].startswith("ours")]
    assert len(ours) == 5 and all(finite(v) for r in ours for v in (r[3], r[4], r[-2], r[-1]))
    assert (study_dir / "fig3_2type.png").stat().st_size > 1000
    assert "](fig3_2type.png)" in report

    runs = summaries(env["results"], "compare_encodings")
    assert sorted(runs) == sorted(f"het-2type-{e}-seed{s}" for e in ENCODINGS for s in (0, 1))
    for s in runs.values():
        het = s["stages"]["het"]
        assert s["source"] == "trained" and s["wall_s"] > 0
        assert 2 <= len(het["curve"]) <= study_summaries.CURVE_POINTS
        assert all(math.isfinite(p["cum_reward_per_1000"]) for p in het["curve"])
        assert math.isfinite(het["summary"]["cum_reward"]) and het["rows"]
        assert s["settings"]["steps"] == {"het": 10_000}

    data = json.loads((study_dir / "report.json").read_text())
    assert set(data["tests"]) == {f"2/{e}" for e in ENCODINGS if e != "ste"} and data["groups"]["2/ste"]["n"] == 2
    assert set(data["speed_tests"]) == set(data["tests"]) and data["speed"]["2/ste"]["threshold"] is not None
    # The STE runs evaluated their policy in seq and col, and the random policy in every mode.
    ste = runs["het-2type-ste-seed0"]["stages"]["het"]["also"]
    assert set(ste["policy"]) == {"seq", "col"} and set(ste["random"]) == {"het", "seq", "col"}
    assert runs["het-2type-ohe-seed0"]["stages"]["het"]["also"] == {}
    # The best run of Table V is the seed with the highest training-curve end.
    for e in ENCODINGS:
        ends = {s: runs[f"het-2type-{e}-seed{s}"]["stages"]["het"]["final_train"]["cum_reward_per_1000"] for s in (0, 1)}
        assert data["best"][f"2/{e}"]["cell"] == f"het-2type-{e}-seed{max(ends, key=ends.get)}"


def test_encoding_study_mlflow_layout(env, encoding_done):
    """One experiment per study (opened on its runs), one top-level run per cell named by the cell,
    with a tag per axis and the training curve and final metrics on the run itself."""
    c = client(env["uri"])
    experiment = c.get_experiment_by_name("compare_encodings (default world)")
    tags = experiment.tags
    assert tags["mlflow.experimentKind"] == "custom_model_development" and tags["study"] == "compare_encodings"
    assert tags["world"] == "default" and tags["warp_het.study_status"] == "FINISHED" and tags["warp_het.cells_done"] == "10/10"
    runs = c.search_runs([experiment.experiment_id], max_results=1000)
    assert not [r for r in runs if "mlflow.parentRunId" in r.data.tags]  # nothing nested: one run per cell
    top = runs
    assert sorted(r.info.run_name for r in top) == sorted(summaries(env["results"], "compare_encodings"))
    by_name = summaries(env["results"], "compare_encodings")
    for run in top:
        t, s = run.data.tags, by_name[run.info.run_name]
        assert run.info.status == "FINISHED"
        assert {k: t[k] for k in ("world", "types", "encoding", "seed", "stage", "arm", "study")} == {
            "world": "default", "types": "2", "encoding": s["labels"]["encoding"], "seed": str(s["labels"]["seed"]),
            "stage": "het", "arm": "main", "study": "compare_encodings"}
        curve = c.get_metric_history(run.info.run_id, "cum_reward_per_1000")
        assert len(curve) >= 2 and [m.step for m in curve] == sorted(m.step for m in curve)
        assert run.data.metrics["eval_cum_reward"] == pytest.approx(s["stages"]["het"]["summary"]["cum_reward"])
        assert s["stages"]["het"]["run_id"] == run.info.run_id and json.loads(t["warp_het.result.het"])["checkpoint"]
        assert {a.path for a in c.list_artifacts(run.info.run_id, "het")} >= {"het/evaluation.json", "het/checkpoint"}
    assert not [r for r in runs if r.info.run_name.startswith("study-")]  # the study is the experiment


def test_second_invocation_reuses_everything(env, encoding_done):
    before = {r.info.run_id for r in all_runs(env["uri"])}
    old = {k: v["stages"]["het"]["run_id"] for k, v in summaries(env["results"], "compare_encodings").items()}
    code, out = run(compare_encodings, env["flags"])
    assert code == 0
    assert "(0 trained now, 10 reused)" in out
    assert {k: v["stages"]["het"]["run_id"] for k, v in summaries(env["results"], "compare_encodings").items()} == old
    assert {r.info.run_id for r in all_runs(env["uri"])} == before  # nothing new in the store
    invocations = json.loads((env["results"] / "default" / "compare_encodings" / "invocations.json").read_text())
    assert len(invocations) >= 2 and invocations[-1]["trained"] == [] and len(invocations[-1]["reused"]) == 10


def test_reuse_from_the_store_when_summaries_are_gone(env, encoding_done, tmp_path):
    """A finished run in the MLflow store is reused (and its summary written) without the JSON."""
    flags = [f if f != str(env["results"]) else str(tmp_path / "results") for f in env["flags"]]
    code, out = run(compare_encodings, flags + ["--encodings", "ste"])
    assert code == 0, out[-2000:]
    assert "(0 trained now, 2 reused)" in out and "] store" in out
    fresh = summaries(tmp_path / "results", "compare_encodings")
    old = summaries(env["results"], "compare_encodings")
    for name, s in fresh.items():
        assert s["source"] == "store" and s["stages"]["het"]["run_id"] == old[name]["stages"]["het"]["run_id"]
        assert s["stages"]["het"]["curve"] == old[name]["stages"]["het"]["curve"]


def test_failing_cell_is_isolated(env, encoding_done, tmp_path, monkeypatch):
    results = tmp_path / "results"
    shutil.copytree(env["results"], results)
    monkeypatch.setenv(FAIL_ENV, "het-2type-ohe-seed1")
    flags = [f if f != str(env["results"]) else str(results) for f in env["flags"]]
    code, out = run(compare_encodings, flags)
    assert code == 1
    assert "het-2type-ohe-seed1: failed: RuntimeError: injected failure" in out
    report = (results / "default" / "compare_encodings" / "report.md").read_text()
    assert "## Failed or missing runs" in report
    failed = {r[0]: r[1] for r in table_rows(report, "## Failed or missing runs")}
    assert list(failed) == ["het-2type-ohe-seed1"] and "injected failure" in failed["het-2type-ohe-seed1"]
    rows = {r[0]: r[1:] for r in table_rows(report, "## Table III")}
    assert rows["seeds (n) — ours"] == ["2", "1", "2", "2", "2"]  # the others finished; ohe has one seed left
    tests = {r[0]: r[1:] for r in table_rows(report, "## Table IV")}
    assert tests["Stat. significance — ours"][1].startswith("n/a")
    experiment = client(env["uri"]).get_experiment_by_name("compare_encodings (default world)")
    assert experiment.tags["warp_het.study_status"] == "FAILED" and experiment.tags["warp_het.cells_failed"] == "1"
    monkeypatch.delenv(FAIL_ENV)


@pytest.mark.parametrize("module, argv, flag", [
    (compare_encodings, ["--encodings", "foo"], "--encodings"),
    (compare_encodings, ["--seeds", "1"], "--seeds"),
    (compare_encodings, ["--seed-list", "3"], "--seed-list"),
    (compare_encodings, ["--seed-list", "1,1"], "--seed-list"),
    (compare_encodings, ["--types", "1"], "--types"),
    (compare_encodings, ["--steps-scale", "0"], "--steps-scale"),
    (compare_encodings, ["--runners", "0"], "--runners"),
    (compare_encodings, ["--tracking-uri", "mlruns/x.db"], "--tracking-uri"),
    (curriculum_study, ["--fine-tune", "het"], "--fine-tune"),
    (curriculum_study, ["--seeds", "1"], "--seeds"),
    (scratch_vs_curriculum, ["--arenas", "1", "--runners", "2"], "--arenas"),
    (evaluate, ["no-such-checkpoint"], "source"),
])
def test_bad_input_exits_2_naming_the_flag(module, argv, flag, capsys):
    with pytest.raises(SystemExit) as exit_info:
        module.main(argv)
    assert exit_info.value.code == 2
    assert flag in capsys.readouterr().err


def test_a_dead_tracking_server_exits_2_naming_the_flag(tmp_path, capsys):
    """Checked before any cell trains; the library's error names the field, the study CLI its flag."""
    code, _ = run(compare_encodings, ["--tracking-uri", "http://127.0.0.1:9", "--results-dir", str(tmp_path / "r")])
    err = capsys.readouterr().err
    assert code == 2 and "does not answer" in err and "pass another --tracking-uri" in err, err
    assert "Traceback" not in err and not (tmp_path / "r").exists()


def test_failed_dependency_skips_its_dependants(env, encoding_done, tmp_path, monkeypatch):
    """het fails -> the fine-tuning cells that need it are skipped (named), nothing is trained."""
    monkeypatch.setenv(FAIL_ENV, "het-2type-ste-seed*")
    flags = [f if f != str(env["results"]) else str(tmp_path / "results") for f in env["flags"]]
    code, out = run(curriculum_study, flags + ["--fine-tune", "seq", "--no-reuse"])
    assert code == 1
    assert "seq-2type-ste-seed0: skipped: CellSkipped: needs het-2type-ste-seed0, which failed" in out
    assert "(0 trained now" in out
    failed = {r[0]: r[1] for r in table_rows((tmp_path / "results" / "default" / "curriculum_study" / "report.md").read_text(),
                                             "## Failed or missing runs")}
    assert set(failed) == {f"{stage}-2type-ste-seed{s}" for stage in ("het", "seq", "hetcontrol") for s in (0, 1)}
    assert "hetcontrol-2type-ste-seed0: skipped: CellSkipped: needs het-2type-ste-seed0, which failed" in out


# ------------------------------------------------------------------------------- curriculum and scratch
def test_curriculum_study_adopts_het_runs(env, curriculum_done):
    report = (env["results"] / "default" / "curriculum_study" / "report.md").read_text()
    for heading in ("## Before and after fine-tuning", "### Task completion before and after seq",
                    "### Collaboration: waiting", "## Transfer, then refinement", "### col in the paper's units",
                    "## Table VI", "## Fig. 4"):
        assert heading in report, heading
    assert "(6 trained now, 2 reused)" in curriculum_done and "adopted from run" in curriculum_done
    het = summaries(env["results"], "compare_encodings")
    runs = summaries(env["results"], "curriculum_study")
    assert sorted(runs) == [f"{stage}-2type-ste-seed{s}" for stage in ("col", "hetcontrol", "seq") for s in (0, 1)]
    for name, s in runs.items():
        stage, seed = name.split("-")[0], name[-1]
        source = het[f"het-2type-ste-seed{seed}"]["stages"]["het"]
        if stage == "hetcontrol":  # pi_het trained the fine-tuning budget more in het, from its checkpoint
            assert list(s["stages"]) == ["het"] and s["settings"]["start_from"] == het[f"het-2type-ste-seed{seed}"]["key"]
            assert s["stages"]["het"]["steps"] == 10_000 and set(s["stages"]["het"]["also"]["policy"]) == {"seq", "col"}
            assert client(env["uri"]).get_run(s["stages"]["het"]["run_id"]).data.tags["init_from"] == source["run_id"]
            continue
        assert s["stages"]["het"]["adopted"] and s["stages"]["het"]["run_id"] == source["run_id"]
        assert s["stages"][stage]["init_from"] == "het" and s["stages"][stage]["curve"]
    transfer = table_rows(report, "## Transfer, then refinement")
    assert [(r[1], r[2]) for r in transfer] == [(m, k) for m in ("seq", "col") for k in ("cum reward", "full completions",
                                                                                         "task completion")]
    assert all(finite(v) for r in transfer for v in r[3:])
    # The random policy (same arenas) is the same whichever run evaluated it: the het run or its control.
    control = runs["hetcontrol-2type-ste-seed0"]["stages"]["het"]["also"]["random"]
    assert control == het["het-2type-ste-seed0"]["stages"]["het"]["also"]["random"]
    units = table_rows(report, "### col in the paper's units")
    col = runs["col-2type-ste-seed0"]["stages"]["col"]["summary"], runs["col-2type-ste-seed1"]["stages"]["col"]["summary"]
    expected = np.mean([2 * s["task_completion"] - s["wrong"] for s in col])
    assert units[0][2].startswith(f"{expected:.1f} ±")
    c = client(env["uri"])
    col = c.get_run(runs["col-2type-ste-seed0"]["stages"]["col"]["run_id"])
    assert col.data.tags["init_from"] == het["het-2type-ste-seed0"]["stages"]["het"]["run_id"]
    before_after = table_rows(report, "## Before and after fine-tuning")
    assert [r[1] for r in before_after[:3]] == ["het (before)", "seq (after)", "col (after)"]
    assert all(finite(r[3]) for r in before_after[:3]) and before_after[1][-1] == "206.1 (14.7)"
    table_vi = table_rows(report, "## Table VI")
    assert {r[0] for r in table_vi} == {"Heterogeneous", "Sequential", "Collaborative"}
    col_ours = next(r for r in table_vi if r[0] == "Collaborative" and r[2].startswith("ours"))
    assert finite(col_ours[12])  # waiting A [s]
    assert (env["results"] / "default" / "curriculum_study" / "fig4_2type.png").exists()


def test_scratch_vs_curriculum(env, scratch_done):
    assert "(2 trained now, 4 reused)" in scratch_done
    seeds = table_rows(report := (env["results"] / "default" / "scratch_vs_curriculum" / "report.md").read_text(),
                       "### Every seed")
    assert [r[1] for r in seeds] == ["0", "1"] and all(r[5] in ("yes", "no") for r in seeds)
    assert re.search(r"Scratch runs that learn something: 2-type \d of 2\.", report)
    report = (env["results"] / "default" / "scratch_vs_curriculum" / "report.md").read_text()
    assert "## Fig. 7" in report and (env["results"] / "default" / "scratch_vs_curriculum" / "fig7_2type.png").exists()
    arms = table_rows(report, "# Scratch vs curriculum")
    assert [r[1] for r in arms[:2]] == ["scratch", "curriculum"] and all(finite(r[3]) for r in arms[:2])
    test = table_rows(report, "Test of curriculum vs scratch")
    assert len(test) == 1 and finite(test[0][1])
    scratch = summaries(env["results"], "scratch_vs_curriculum")
    assert sorted(scratch) == ["colscratch-2type-ste-seed0", "colscratch-2type-ste-seed1"]
    s = scratch["colscratch-2type-ste-seed0"]
    assert list(s["stages"]) == ["col"] and s["stages"]["col"]["init_from"] is None
    assert s["settings"]["steps"] == {"col": 20_000}  # het's + col's budget


def test_report_only_rebuilds_from_json(env, scratch_done):
    for study, module in (("compare_encodings", compare_encodings), ("curriculum_study", curriculum_study),
                          ("scratch_vs_curriculum", scratch_vs_curriculum)):
        study_dir = env["results"] / "default" / study
        before = (study_dir / "report.md").read_text().split("## Runs")[0]
        for png in study_dir.glob("*.png"):
            png.unlink()
        (study_dir / "report.md").unlink()
        flags = [f for f in env["flags"]]
        flags[flags.index("--tracking-uri") + 1] = f"sqlite:///{env['tmp']}/never/mlflow.db"
        code, out = run(module, flags + ["--report-only"])
        assert code == 0
        assert (study_dir / "report.md").read_text().split("## Runs")[0] == before
        assert list(study_dir.glob("*.png"))
    assert not (env["tmp"] / "never").exists()  # no MLflow store was opened


@pytest.fixture(scope="module")
def paper_scale_done(env, encoding_done):
    """The encoding study of one-hot vs STE in the paper_scale world (grid sensor, decision period 5)."""
    code, out = run(compare_encodings, env["flags"] + ["--world", "paper_scale", "--encodings", "ohe,ste"])
    assert code == 0, out[-3000:]
    return out


@pytest.fixture(scope="module")
def scaling_done(env, encoding_done):
    code, out = run(type_scaling, env["flags"] + ["--types", "2,4"])
    assert code == 0, out[-3000:]
    return out


def test_type_scaling_reuses_the_encoding_runs(env, scaling_done):
    assert "(4 trained now, 4 reused)" in scaling_done  # 2-type: the encoding study's runs
    study_dir = env["results"] / "default" / "type_scaling"
    report = (study_dir / "report.md").read_text()
    rows = table_rows(report, "## STE vs one-hot per number of types")
    assert [r[0] for r in rows] == ["2", "4"] and [r[1] for r in rows] == ["0.01M", "0.03M"]  # 10M x (N - 1) x 0.001
    assert all(finite(v) for r in rows for v in (r[2], r[3], r[5], r[6]))
    assert "## How the STE − one-hot gap changes with N: one regression over every run" in report
    assert (study_dir / "type_scaling.png").stat().st_size > 1000
    data = json.loads((study_dir / "report.json").read_text())
    for key in ("final", "curve_mean"):  # 2 types x 2 encodings x 2 seeds, 4 coefficients
        fit = data["regression"][key]
        assert (fit["n"], fit["df"], fit["ns"]) == (8, 4, [2, 4]) and math.isfinite(fit["coefficients"]["ste:n"]["p"])
    assert data["summary_lines"][0].startswith("- Final evaluation reward: the STE − one-hot gap changes by ")
    seeds = table_rows(report, "## Every seed")
    assert [r[0] for r in seeds] == ["2", "4"] and all(finite(v) for v in seeds[1][1].split(", "))
    assert seeds[1][1] == ", ".join(report_markdown.fmt(v) for v in data["per_n"]["4"]["per_seed"]["final"]["ohe"])
    assert [(c["robots"], c["tasks"]) for c in data["confounds"].values()] == [(12, 50), (16, 80)]
    runs = summaries(env["results"], "type_scaling")
    assert sorted(runs) == [f"het-4type-{e}-seed{s}" for e in ("ohe", "ste") for s in (0, 1)]
    assert all(r["stages"]["het"]["also"] == {} for r in runs.values())  # no transfer evaluations beyond 3 types


@pytest.mark.slow
def test_reproduction_markdown(env, scratch_done, paper_scale_done, scaling_done, tmp_path):
    out_file = tmp_path / "REPRODUCTION.md"
    code, out = run(reproduction, ["--results-dir", str(env["results"]), "--out", str(out_file)])
    assert code == 0
    text = out_file.read_text()
    rows = table_rows(text, "# Reproduction")
    assert [r[0].split(":")[0] for r in rows] == ["C1", "C2", "C3a", "C3b", "C3c", "C4a", "C4b", "C4c", "C5", "C6",
                                                 "C7"]
    verdict = (r"\*\*(reproduced|partly reproduced|not reproduced|cannot be decided at n = 2)\*\*( \(\d tests? cannot "
               r"be decided at n = 2, left out\))? \(reduced budget\) — \[")
    for row in rows:
        assert re.match(verdict, row[1]), row  # default world: every study ran
    for r in (rows[1], rows[9], rows[10]):  # paper_scale ran one-hot and STE only: C2, C6, C7 (its one-hot rows)
        assert re.match(verdict, r[2]) and "results/paper_scale/compare_encodings/report.md" in r[2], r
    assert all(r[2].startswith("**not yet run**") and "reduced" not in r[2] for r in [rows[0], *rows[2:9]])
    assert "- not yet run: `python -m pipelines.curriculum_study --world paper_scale`" in text
    assert all(len(r) == 3 for r in rows)  # a column per world
    for line in ("learning speed: training-curve mean over the budget", "(a) the transferred π_het completes seq",
                 "(b′) … and over the compute-matched control", "(c) seq-in-seq task completion above het-in-het",
                 "every seed: no scratch run learns something", "wrong share of all interactions",
                 "spread over seeds of the final evaluation reward", "> V.D: “The results show that robots failed"):
        assert line in text, line
    assert "*reported, not part of the verdict*" in text and "p = " in text and "(Holm " in text
    assert "## Registered tests" in text and "## How the tests changed" in text
    assert "first grid (7104634, 2026-12-14): C1 reproduced, C2 not reproduced, C3 not reproduced" in text
    assert "## Beyond the paper: more robot types" in text
    assert "- Final evaluation reward: the STE − one-hot gap changes by " in text
    scaling = table_rows(text, "## Beyond the paper: more robot types")
    assert [r[0] for r in scaling] == ["2", "4"] and all(finite(v) for r in scaling for v in (r[1], r[2], r[4], r[5]))
    assert "(results/default/type_scaling/type_scaling.png)" in text
    walls = table_rows(text, "## Wall time on this machine")
    assert {r[0] for r in walls} == {"default", "paper_scale"}
    assert "**the paper's grid**" in walls[-1][1]
    grid = re.fullmatch(r"\*\*(\d+):(\d\d):(\d\d)\*\* \((\d+\.\d)× the 6:00:00 goal\)", walls[-1][3])
    assert grid, walls[-1][3]
    h, m, sec, ratio = grid.groups()
    assert abs(float(ratio) - (int(h) * 3600 + int(m) * 60 + int(sec)) / (6 * 3600)) <= 0.05 + 1e-4
    assert ["paper_scale", "type_scaling", "–", "–", "–", "–", "–", "default world only"] in walls
    trained = [r for r in walls if r[0] == "default" and r[1] == "compare_encodings"][0]
    assert re.fullmatch(r"(.+, .+: \d+)(; .+, .+: \d+)*", trained[4]), trained  # "CPU, dtype: runs" per provenance
    assert "## Discussion" not in text
    # The discussion's numbers are references into the report files, filled in here.
    results = tmp_path / "results"
    shutil.copytree(env["results"], results)
    (results / "discussion.md").write_text(
        "STE ends at {{default:compare_encodings:groups.2/ste.mean|.2f}}; {{default:compare_encodings:nope.x}}; "
        "p {{default:compare_encodings:tests.2/ohe.welch_p|p}}.\n")
    code, _ = run(reproduction, ["--results-dir", str(results), "--out", str(out_file)])
    data = json.loads((results / "default" / "compare_encodings" / "report.json").read_text())
    text = out_file.read_text()
    assert code == 0 and f"STE ends at {data['groups']['2/ste']['mean']:.2f}; " in text
    assert "; n/a; " in text and "*Not (yet) in the reports: `default:compare_encodings:nope.x`.*" in text
    assert f"p {report_markdown.fmt_p(data['tests']['2/ohe']['welch_p'])}." in text
    assert text.index("## Discussion") < text.index("## Wall time on this machine")
    empty = tmp_path / "empty"
    empty.mkdir()
    code, _ = run(reproduction, ["--results-dir", str(empty), "--out", str(out_file)])
    # every claim not yet run: in the two worlds' columns, and in the replication's table (seeds 0-6, seeds 7-13)
    assert code == 0 and out_file.read_text().count("**not yet run**") == 2 * 11 + 2 * 11


def test_evaluate_checkpoint_and_run_id(env, curriculum_done, tmp_path):
    s = summaries(env["results"], "curriculum_study")["col-2type-ste-seed0"]
    code, out = run(evaluate, [s["stages"]["col"]["result"]["checkpoint"], "--arenas", "2", "--steps", "200",
                               "--json", str(tmp_path / "t.json")])
    assert code == 0 and "2-type col (ste)" in out and "| waiting A |" in out
    assert json.loads((tmp_path / "t.json").read_text())["summary"]["steps_per_arena"] == 200
    code, out = run(evaluate, [s["pipeline_run_id"], "--stage", "het", "--arenas", "2", "--steps", "200",
                               "--tracking-uri", env["uri"]])
    assert code == 0 and "2-type het (ste)" in out and s["stages"]["het"]["run_id"] in out


def ctrl_c_at_first_het_iteration(study: str, flags: list[str], tmp_path: Path) -> str:
    """`python -m pipelines.<study> flags` in a subprocess whose first het run holds after its first
    iteration (warp_het.faults) and gets Ctrl-C there, so the test never races the budget; its
    output once it has exited 130."""
    proc_env = {**os.environ, "PYTHONPATH": str(ROOT), "OMP_NUM_THREADS": "1", "WARP_HET_HOLD": "het@1",
                "WARP_HET_HOLD_DIR": str(tmp_path / "holds")}
    proc = subprocess.Popen([sys.executable, "-m", f"pipelines.{study}", *flags], env=proc_env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=tmp_path)
    holds.wait_hold(proc, tmp_path / "holds", "het", 1)
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, (out[-2000:], err[-2000:])
    return out


@pytest.mark.slow
def test_interrupted_study_resumes(env, tmp_path):
    """Ctrl-C mid-run: exit 130, study run KILLED; the stop-time report counts the finished cell it
    did not reach; the same command resumes the run from its checkpoint."""
    flags = [f if f != "0.001" else "0.01" for f in RUN_FLAGS] + [
        "--encodings", "ste", "--seed-list", "5,6", "--checkpoint-every", "0.5", "--results-dir",
        str(tmp_path / "results"), "--tracking-uri", f"sqlite:///{tmp_path}/mlflow.db",
        "--checkpoint-dir", str(tmp_path / "ckpt")]
    code, out = run(compare_encodings, [f if f != "5,6" else "6,7" for f in flags])  # seed 6 finished beforehand
    assert code == 0, out[-3000:]
    out = ctrl_c_at_first_het_iteration("compare_encodings", flags, tmp_path)
    assert "rerun the same command" in out and "1/2 cells done (0 trained now, 1 reused)" in out
    report = json.loads((tmp_path / "results" / "default" / "compare_encodings" / "report.json").read_text())
    assert {n: c["available"] for n, c in report["cells"].items()} == {"het-2type-ste-seed5": False,
                                                                        "het-2type-ste-seed6": True}
    code, out = run(compare_encodings, flags)
    assert code == 0, out[-3000:]
    assert "[het-2type-ste-seed5] resuming its unfinished pipeline" in out
    runs = summaries(tmp_path / "results", "compare_encodings")
    assert runs["het-2type-ste-seed5"]["source"] == "resumed" and runs["het-2type-ste-seed6"]["source"] == "trained"
    assert runs["het-2type-ste-seed5"]["provenance"]["cpu"] == cpu_model() != ""  # wall times on different CPUs do not compare
    # the resumed cell's wall time adds what its interrupted attempt trained (its iteration(s) before the hold)
    earlier = runs["het-2type-ste-seed5"]["wall_s_earlier"]
    assert 0 < earlier < runs["het-2type-ste-seed5"]["wall_s"] and "wall_s_earlier" not in runs["het-2type-ste-seed6"]
    invocations = json.loads((tmp_path / "results" / "default" / "compare_encodings" / "invocations.json").read_text())
    assert [i["status"] for i in invocations] == ["finished", "interrupted", "finished"]
    assert invocations[1]["reused"] == [] and invocations[1]["trained"] == []  # the stop reached seed 5 only


@pytest.mark.slow
def test_fresh_machine_trains_the_adopted_het_run_again_and_resumes_that(env, encoding_done, tmp_path):
    """A clone with the encoding study's summaries but not its checkpoints (a fresh machine): the
    curriculum study trains the STE het run it starts from again; stopped during that, the same
    command resumes it; its report lists the run as trained again, and the encoding study keeps its own."""
    results = tmp_path / "results"
    shutil.copytree(env["results"] / "default" / "compare_encodings", results / "default" / "compare_encodings")
    for path in (results / "default" / "compare_encodings" / "runs").glob("*.json"):  # the other machine's paths
        summary = json.loads(path.read_text())
        for stage in summary["stages"].values():
            stage["result"]["checkpoint"] = str(tmp_path / "elsewhere" / Path(stage["result"]["checkpoint"]).name)
        path.write_text(json.dumps(summary))
    flags = RUN_FLAGS + ["--results-dir", str(results), "--tracking-uri", f"sqlite:///{tmp_path}/mlflow.db",
                         "--checkpoint-dir", str(tmp_path / "ckpt")]
    out = ctrl_c_at_first_het_iteration("curriculum_study", flags, tmp_path)
    assert "[seq-2type-ste-seed0] checkpoint of het-2type-ste-seed0 cannot be used" in out, out[-3000:]
    code, out = run(curriculum_study, flags)
    assert code == 0, out[-3000:]
    assert "[het-2type-ste-seed0] resuming its unfinished pipeline" in out
    report = (results / "default" / "curriculum_study" / "report.md").read_text()
    for seed, source in ((0, "resumed"), (1, "trained")):
        assert f"| het-2type-ste-seed{seed} | {source}, again (first trained in compare_encodings) |" in report
    assert "2 run(s) trained here again, which another study had trained first" in report
    data = json.loads((results / "default" / "curriculum_study" / "report.json").read_text())
    assert data["wall"]["again_cells"] == 2 and data["cells"]["het-2type-ste-seed0"]["trained_first_in"] == "compare_encodings"
    code, out = run(compare_encodings, flags + ["--report-only", "--encodings", "ste"])
    cells = json.loads((results / "default" / "compare_encodings" / "report.json").read_text())["cells"]
    assert code == 0 and {c["trained_in"] for c in cells.values()} == {"compare_encodings"}


def test_transfer_pairs_the_fine_tuned_run_with_the_het_run_it_started_from(tmp_path):
    """(a)/(b) read pi_het's zero-shot evaluation from the fine-tuned cell's adopted het stage (the
    run it started from), not from a het cell trained again since (a fresh machine)."""
    from types import SimpleNamespace
    from warp_het.studies.cell import Cell
    from warp_het.studies.context import StudyContext
    from warp_het.studies.reports.curriculum import _transfer_section

    def evals(value):  # a het stage's evaluations in seq of pi_het and of the random policy
        return {"also": {who: {"seq": {"summary": {"task_completion": v, "full_completions": v}}}
                         for who, v in (("policy", value), ("random", 1.0))}}

    cells, summaries = [], {}
    for seed in (0, 1):
        het, seq = f"het-2type-ste-seed{seed}", f"seq-2type-ste-seed{seed}"
        cells += [Cell(het, None, {"types": 2, "encoding": "ste", "seed": seed, "stage": "het"}),
                  Cell(seq, None, {"types": 2, "encoding": "ste", "seed": seed, "stage": "seq"})]
        summaries[het] = {"stages": {"het": evals(50.0 if seed == 0 else 20.0)}}  # seed 0: trained again
        summaries[seq] = {"stages": {"het": evals(10.0 + seed * 10.0),  # the pi_het seq started from
                                     "seq": {"summary": {"task_completion": 40.0}, "rows": []}}}
    ctx = StudyContext("curriculum_study", cells, summaries, {}, SimpleNamespace(seeds=(0, 1)), tmp_path, [], {}, {})
    out = _transfer_section(ctx, [], (2,), ("seq",))
    assert out["2/seq"]["groups"]["task_completion"]["transferred"]["values"] == [10.0, 20.0]
    del summaries["seq-2type-ste-seed0"]["stages"]["het"]["also"]  # not recorded: the het cell's own
    out = _transfer_section(ctx, [], (2,), ("seq",))
    assert out["2/seq"]["groups"]["task_completion"]["transferred"]["values"] == [50.0, 20.0]


# ------------------------------------------------------------------------------- helpers
def test_earlier_training_counts_the_iterations_logged_before_the_attempt():
    from types import SimpleNamespace

    points = [SimpleNamespace(value=v, timestamp=t) for v, t in ((2.0, 1_000), (3.0, 1_999), (4.0, 2_000), (5.0, 9_000))]
    client = SimpleNamespace(get_metric_history=lambda run_id, key: points if key == "time_iteration_s" else [])
    assert study_summaries.earlier_training_s(client, "r", since=2.0) == 5.0  # timestamps in ms, `since` in s
    assert study_summaries.earlier_training_s(client, "r", since=0.5) == 0.0


def test_subsample_and_ci_band():
    points = [{"agent_steps": i} for i in range(1000)]
    sub = study_summaries.subsample(points, 200)
    assert len(sub) <= 200 and sub[0] == points[0] and sub[-1] == points[-1]
    assert study_summaries.subsample(points[:5], 200) == points[:5]
    x = np.array([0.0, 10.0])
    grid, mean, low, high = report_plots.mean_ci_band([(x, np.array([0.0, 10.0])), (x, np.array([2.0, 14.0]))], points=3)
    assert grid.tolist() == [0.0, 5.0, 10.0] and mean.tolist() == [1.0, 6.5, 12.0]
    # n = 2: half width = t_{0.975, 1} * std / sqrt(2) = 12.7062 * |a - b| / 2
    assert high[0] - mean[0] == pytest.approx(12.706205 * 2 / 2, rel=1e-5)
    assert high[2] - mean[2] == pytest.approx(12.706205 * 4 / 2, rel=1e-5)
    # curves over different ranges: only the steps all of them cover
    grid, *_ = report_plots.mean_ci_band([(np.array([0.0, 10.0]), np.zeros(2)), (np.array([2.0, 8.0]), np.ones(2))], points=4)
    assert grid[0] == 2.0 and grid[-1] == 8.0


def test_paired_test_against_scipy():
    from scipy import stats as sps

    a, b = [3.0, 5.0, 4.0, 8.0], [1.0, 4.0, 4.5, 5.0]
    ref = sps.ttest_rel(a, b)
    got = report_groups.paired_test(a + [None], b + [2.0])  # the unpaired fifth value is dropped
    assert got["n_pairs"] == 4 and got["t"] == pytest.approx(ref.statistic) and got["p"] == pytest.approx(ref.pvalue)
    assert report_groups.paired_test([2.0, 3.0], [1.0, 2.0])["p"] == 0.0  # constant non-zero difference
    assert math.isnan(report_groups.paired_test([2.0, 3.0], [2.0, 3.0])["p"])
    assert report_groups.paired_test([1.0], [2.0]) is None


def test_cells_share_keys_across_studies():
    from warp_het.studies.cells import curriculum_cells, encoding_cells, scratch_cells

    opts = StudyOptions(seeds=(0, 1), types=(3,), steps_scale=0.5)
    enc = {c.name: c.key for c in encoding_cells(opts, ("none", "ohe", "ste"))}
    cur = {c.name: c.key for c in curriculum_cells(opts)}
    scr = {c.name: c for c in scratch_cells(opts)}
    for seed in (0, 1):
        assert cur[f"het-3type-ste-seed{seed}"] == enc[f"het-3type-ste-seed{seed}"]
        assert scr[f"col-3type-ste-seed{seed}"].key == cur[f"col-3type-ste-seed{seed}"]
    scratch = scr["colscratch-3type-ste-seed0"].settings
    assert scratch.stages == ("col",) and dict(scratch.steps) == {"col": 15_000_000}
    full = StudyOptions()
    assert [dict(c.settings.steps) for c in encoding_cells(full, ("ste",))][:2] == [{"het": 10_000_000}, {"het": 20_000_000}]


def test_summary_index_own_first_then_latest(tmp_path):
    index = study_summaries.SummaryIndex(tmp_path)
    base = {"format": study_summaries.SUMMARY_FORMAT, "key": "k1", "cell": "c"}
    index.add(tmp_path / "a" / "runs" / "c-k1.json", {**base, "finished_at": "2026-01-01T00:00:00+00:00", "v": 1})
    index.add(tmp_path / "b" / "runs" / "c-k1.json", {**base, "finished_at": "2026-01-02T00:00:00+00:00", "v": 2})
    (tmp_path / "a" / "runs" / "broken.json").write_text("{")
    again = study_summaries.SummaryIndex(tmp_path)
    assert again.get("k1")["v"] == 2 and again.get("nope") is None
    # a study's own summary comes first: "a" keeps its run when "b" trained the cell again later
    own = study_summaries.SummaryIndex(tmp_path, study="a")
    assert own.get("k1")["v"] == 1 and own.path("k1") == tmp_path / "a" / "runs" / "c-k1.json"
    assert study_summaries.SummaryIndex(tmp_path, study="b").get("k1")["v"] == 2
    own.add(tmp_path / "a" / "runs" / "c-k1.json", {**base, "finished_at": "2026-01-03T00:00:00+00:00", "v": 3})
    assert own.get("k1")["v"] == 3 and again.get("k1")["v"] == 2
    assert again.first_elsewhere("k1", "b") == "a" and again.first_elsewhere("k1", "a") is None
    assert own.first_elsewhere("k1", "b") == "a" and own.first_elsewhere("nope", "b") is None


def test_runs_trained_again_are_counted_apart(tmp_path):
    """A run a study trained again (another study trained it first) is listed as such and its wall
    time is not added to the study's own compute (the grid counts each run once)."""
    from warp_het.studies.cell import Cell
    from warp_het.studies.context import StudyContext

    cells = [Cell(n, None, {}) for n in ("het-a", "seq-a", "col-a")]
    stage = {"het": {"run_id": "r" * 32, "steps": 10}}
    summaries = {"het-a": {"study": "s", "wall_s": 100.0, "stages": stage, "cpu": "AMD EPYC"},
                 "seq-a": {"study": "s", "wall_s": 30.0, "stages": stage},
                 "col-a": {"study": "t", "wall_s": 7.0, "stages": stage}}
    ctx = StudyContext("s", cells, summaries, {}, None, tmp_path, [{"wall_s": 140.0}], {}, {}, {"het-a": "enc"})
    w = report_sections.wall_times(ctx)
    assert (w["cells_wall_s"], w["again_wall_s"], w["again_cells"], w["shared_wall_s"]) == (30.0, 100.0, 1, 7.0)
    text = report_sections.runs_section(ctx)
    assert "1 run(s) trained here again, which another study had trained first" in text and "0:01:40" in text
    assert "| het-a | results, again (first trained in enc) |" in text and "| seq-a | results |" in text
    assert ("Runs this study trained, by CPU and matmul dtype: AMD EPYC, float32 (inferred) 1, CPU not recorded, "
            "dtype unknown 1 (wall times on different CPUs or dtypes do not compare)") in text
    ctx.trained_again.clear()
    assert report_sections.wall_times(ctx)["cells_wall_s"] == 130.0 and "again" not in report_sections.runs_section(ctx)
