"""`python -m pipelines.paper_grid`: the three studies' cells in one depth-first order per (setup,
seed) (`warp_het.studies.grid.grid_order`, planned without training), its command line, and one
grid end to end at a tiny budget in a temp dir (each report and REPRODUCTION.md written; a
second invocation reuses everything)."""

from __future__ import annotations

import dataclasses
import io
import json

import pytest

from pipelines import paper_grid
from warp_het import code_version
from warp_het.faults import FAIL_ENV
from warp_het.studies.grid import grid_order, grid_plans
from warp_het.studies.options import StudyOptions, options_from_args

ENCODINGS = ("none", "ohe", "ste")
RUN_FLAGS = ["--types", "2,3", "--scratch-types", "3", "--seeds", "2", "--encodings", "ohe,ste", "--preset", "smoke",
             "--steps-scale", "0.001", "--arenas", "8", "--eval-arenas", "2", "--gif-frames", "0", "--backend",
             "inline", "--runners", "1", "--no-progress"]
STUDIES = ("compare_encodings", "curriculum_study", "scratch_vs_curriculum")


def run_in(tmp_path) -> tuple[int, str]:
    """(exit status, output) of the grid at RUN_FLAGS writing under tmp_path."""
    out = io.StringIO()
    code = paper_grid.main(RUN_FLAGS + ["--results-dir", str(tmp_path / "results"), "--tracking-uri",
                                        f"sqlite:///{tmp_path}/mlflow.db", "--reproduction-out", str(tmp_path / "R.md")],
                           out=out)
    return code, out.getvalue()


def plans(opts: StudyOptions) -> dict:
    return {name: cells for name, (cells, _, _) in grid_plans(opts, ENCODINGS, (3,)).items()}


def test_grid_order_is_depth_first_per_setup_and_seed():
    """2 setups x 2 seeds: the STE het cell, the cells started from it, the seed's other encodings and
    (3-type) the scratch run; each (setup, seed) in turn, seed-major as the studies; every key once,
    owned by the first study listing it; every dependency before its dependants."""
    groups = grid_order(plans(StudyOptions(seeds=(0, 1), types=(2, 3))))
    assert [(g[0][1].settings.types, g[0][1].settings.seed) for g in groups] == [(2, 0), (3, 0), (2, 1), (3, 1)]
    for group in groups:
        t, s = group[0][1].settings.types, group[0][1].settings.seed
        expected = [("compare_encodings", f"het-{t}type-ste-seed{s}"), ("curriculum_study", f"seq-{t}type-ste-seed{s}"),
                    ("curriculum_study", f"col-{t}type-ste-seed{s}"),
                    ("curriculum_study", f"hetcontrol-{t}type-ste-seed{s}"),
                    ("compare_encodings", f"het-{t}type-none-seed{s}"), ("compare_encodings", f"het-{t}type-ohe-seed{s}")]
        expected += [("scratch_vs_curriculum", f"colscratch-3type-ste-seed{s}")] if t == 3 else []
        assert [(study, cell.name) for study, cell in group] == expected
    order = [cell for group in groups for _, cell in group]
    keys = [c.key for c in order]
    assert len(keys) == len(set(keys)) == 2 * 6 + 2 * 7
    position = {c.name: i for i, c in enumerate(order)}
    for cell in order:
        for needed in [name for _, name in cell.given] + ([cell.start] if cell.start else []):
            assert position[needed] < position[cell.name], (needed, cell.name)


def test_grid_order_needs_each_dependency_in_the_plans():
    opts = StudyOptions(seeds=(0, 1), types=(2,))
    curriculum = [c for c in plans(opts)["curriculum_study"] if c.labels["stage"] != "het"]
    with pytest.raises(ValueError, match=r"cells: curriculum_study's seq-2type-ste-seed0 needs \['het-2type-ste-seed0'\]"):
        grid_order({"curriculum_study": curriculum})


def test_paper_scale_cells_pin_float32_and_default_cells_keep_auto():
    """paper_scale's cells (so their keys) hold compute_dtype float32, from the grid and the study
    commands alike (a grid resumed on another CPU cannot mix dtypes); the default world's settings,
    and so its committed keys, are unchanged, as are options recorded before the pin (retired
    results)."""
    from pipelines import compare_encodings
    from warp_het.studies.grid import _plan

    for world, training in (("default", ()), ("paper_scale", (("compute_dtype", "float32"),))):
        argv = ["--world", world, "--seeds", "2"]
        opts = _plan(paper_grid.build_parser().parse_args(argv))[0]
        assert opts == options_from_args(compare_encodings.build_parser().parse_args(argv))
        cells = [c for cells in plans(opts).values() for c in cells]
        assert {c.settings.training for c in cells} == {training}
        assert ("compute_dtype" in opts.grid_dict()) == bool(training)
        auto = dataclasses.replace(opts, compute_dtype="auto")
        assert [c.key for c in plans(auto)["compare_encodings"]] == [
            c.key for c in plans(StudyOptions(seeds=(0, 1), world=world))["compare_encodings"]]
    assert StudyOptions().compute_dtype == "auto"


def test_paper_scale_defaults():
    """`--world paper_scale`: encodings none, one-hot and STE, 7 seeds for both setups, scratch 3-type."""
    from warp_het.studies.grid import _plan

    opts, encodings, scratch = _plan(paper_grid.build_parser().parse_args(["--world", "paper_scale"]))
    assert (opts.seeds, opts.types, opts.seeds_for, opts.compute_dtype, encodings, scratch) == (
        tuple(range(7)), (2, 3), (), "float32", ENCODINGS, (3,))
    assert len(grid_plans(opts, encodings, scratch)["compare_encodings"][0]) == 2 * 3 * 7


def test_help(capsys):
    with pytest.raises(SystemExit) as exit_info:
        paper_grid.main(["--help"])
    assert exit_info.value.code == 0 and "depth-first per (setup, seed)" in capsys.readouterr().out


@pytest.mark.parametrize("argv, flag", [
    (["--encodings", "foo"], "--encodings"),
    (["--scratch-types", "4"], "--scratch-types"),
    (["--seeds", "1"], "--seeds"),
    (["--ray-address", "auto", "--tracking-uri", "http://127.0.0.1:9"], "--ray-address"),
    (["--no-such-flag"], "--no-such-flag"),
])
def test_bad_input_exits_2_naming_the_flag(argv, flag, capsys):
    with pytest.raises(SystemExit) as exit_info:
        paper_grid.main(argv)
    assert exit_info.value.code == 2 and flag in capsys.readouterr().err


@pytest.mark.parametrize("fast_bfloat16", [True, False])
def test_require_dtype_refuses_a_machine_that_resolves_another(fast_bfloat16, tmp_path, monkeypatch, capsys):
    """A grid spanning sittings must not mix dtypes: --require-dtype stops before anything trains
    when this machine resolves "auto" to the other dtype (exit 2, naming the flag and both dtypes)."""
    from warp_het.rl import policy as policy_module

    monkeypatch.setattr(policy_module, "bfloat16_matmul_is_fast", lambda: fast_bfloat16)
    wanted, found = ("float32", "bfloat16") if fast_bfloat16 else ("bfloat16", "float32")
    with pytest.raises(SystemExit) as exit_info:
        paper_grid.main(RUN_FLAGS + ["--require-dtype", wanted, "--results-dir", str(tmp_path / "results"),
                                     "--tracking-uri", f"sqlite:///{tmp_path}/mlflow.db"])
    err = capsys.readouterr().err
    assert exit_info.value.code == 2 and "--require-dtype" in err and f"to {found}, not {wanted}" in err
    assert not (tmp_path / "results").exists() and not (tmp_path / "mlflow.db").exists()


def test_a_failed_run_is_tried_once_and_its_dependants_are_skipped(tmp_path, monkeypatch):
    """Every het and scratch cell failing at once (the FAIL_ENV hook; nothing trains): a key shared
    by several studies is tried by its owner only, the others record it skipped, its dependants are
    skipped too, and every study's report lists them."""
    monkeypatch.setenv(FAIL_ENV, "het-*,colscratch-*")
    code, text = run_in(tmp_path)
    assert code == 1, text[-3000:]
    assert text.count("=== grid: group ") == 4
    assert text.count("] failed: RuntimeError: injected failure") == 2 * 2 * 2 + 2  # het one-hot and STE, scratch
    assert "[het-2type-ste-seed0] skipped: CellSkipped: compare_encodings has no result for it" in text
    assert "[seq-2type-ste-seed0] skipped: CellSkipped: needs het-2type-ste-seed0, which failed" in text
    assert "[col-3type-ste-seed0] skipped: CellSkipped: curriculum_study has no result for it" in text
    for study in STUDIES:
        report = (tmp_path / "results" / "default" / study / "report.md").read_text()
        assert "## Failed or missing runs" in report and "| het-3type-ste-seed1 | " in report, study


def test_a_stop_says_once_how_to_continue(tmp_path, monkeypatch):
    """A stop in the first run (nothing trains): exit 130, every study closes and writes its report,
    and the hint to rerun names the grid's command once, not once per study."""
    from warp_het.studies import engine

    def stop(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(engine, "_grid_cell", stop)
    code, text = run_in(tmp_path)
    assert code == 130, text[-3000:]
    assert text.count("interrupted: rerun the same command to continue (python -m pipelines.paper_grid ") == 1
    assert text.count(" cells done (") == len(STUDIES)
    for study in STUDIES:
        assert (tmp_path / "results" / "default" / study / "report.md").exists(), study


def test_grid_end_to_end_then_everything_reused(tmp_path):
    """Both setups at 2 seeds, one-hot and STE: 2 x 2 x (2 het + seq + col + control) + 2 scratch = 22 runs."""
    import torch

    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # tiny matmuls: more threads only contend on a busy 2-core machine
    results, out_file = tmp_path / "results", tmp_path / "REPRODUCTION.md"
    flags = RUN_FLAGS + ["--results-dir", str(results), "--tracking-uri", f"sqlite:///{tmp_path}/mlflow.db",
                         "--checkpoint-dir", str(tmp_path / "checkpoints"), "--reproduction-out", str(out_file)]
    try:
        out = io.StringIO()
        assert paper_grid.main(flags, out=out) == 0, out.getvalue()[-3000:]
        first = out.getvalue()
        reports = {s: json.loads((results / "default" / s / "report.json").read_text()) for s in STUDIES}
        assert all((results / "default" / s / "report.md").exists() for s in STUDIES)
        assert {s: sum(c["available"] for c in r["cells"].values()) for s, r in reports.items()} == {
            "compare_encodings": 8, "curriculum_study": 16, "scratch_vs_curriculum": 6}
        runs = {s: len(list((results / "default" / s / "runs").glob("*.json"))) for s in STUDIES}
        summary = json.loads(next((results / "default" / "compare_encodings" / "runs").glob("*.json")).read_text())
        code = {k: summary["provenance"][k] for k in ("commit", "dirty", "code_hash")}
        assert code == {k: code_version.code_version()[k] for k in code} and code["code_hash"] == code_version.code_hash()
        assert all(c["code"] == code for r in reports.values() for c in r["cells"].values())  # one code for all
        assert runs == {"compare_encodings": 8, "curriculum_study": 12, "scratch_vs_curriculum": 2}  # each run once
        assert "# Reproduction" in out_file.read_text() and f"wrote {out_file}" in first
        # depth-first: seed 0's 2-type het, its fine-tunes and control, then one-hot, before any seed-1 run
        trained = [line.split("] ")[0][1:] for line in first.splitlines() if line.endswith("] trained")]
        assert trained[:5] == ["het-2type-ste-seed0", "seq-2type-ste-seed0", "col-2type-ste-seed0",
                               "hetcontrol-2type-ste-seed0", "het-2type-ohe-seed0"] and len(trained) == 22
        again = io.StringIO()
        assert paper_grid.main(flags, out=again) == 0
        assert "] trained" not in again.getvalue() and "] resumed" not in again.getvalue()
        for study, n in (("compare_encodings", 8), ("curriculum_study", 16), ("scratch_vs_curriculum", 6)):
            assert f"study {study}: {n}/{n} cells done (0 trained now, {n} reused)" in again.getvalue()
            last = json.loads((results / "default" / study / "invocations.json").read_text())[-1]
            assert last["trained"] == [] and last["command"].startswith("python -m pipelines.paper_grid ")
    finally:
        torch.set_num_threads(threads)
