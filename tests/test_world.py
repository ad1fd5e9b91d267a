"""Worlds (`warp_het.sim.presets.WORLDS`): the paper_scale preset, the registry, `--world` in the
curriculum and study CLIs, the keys and results directories it changes and the ones it must not,
and one tiny paper_scale pipeline end to end (with --resume across worlds)."""

from __future__ import annotations

import io
import json
from dataclasses import fields
from pathlib import Path

import pytest

from pipelines import compare_encodings, curriculum, curriculum_study, scratch_vs_curriculum
from warp_het.curriculum import stages as stage_lib
from warp_het.curriculum import settings as settings_module
from warp_het.curriculum.settings import PipelineSettings
from warp_het.sim import presets
from warp_het.sim.config import ENCODINGS
from warp_het.studies.cells import curriculum_cells, encoding_cells, scratch_cells
from warp_het.studies.options import StudyOptions, options_from_args
from warp_het.studies.summaries import SummaryIndex

ROOT = Path(__file__).resolve().parent.parent
PAPER_SCALE_FIELDS = {"sensor": "grid", "dt": 0.02, "decision_period": 5, "episode_length": 5000}


@pytest.mark.parametrize("types, width", [(1, 8008), (2, 8009), (3, 8010)])
def test_paper_scale_is_the_table_i_preset_with_four_fields_changed(types, width):
    for mode in ("het", "col"):
        cfg = presets.paper_scale(types, mode=mode, encoding="ohe")
        base = presets.by_types(types, mode=mode, encoding="ohe")
        assert cfg.obs_dim == width  # Table II: 8,010 = 40 * 40 * 5 + 10 for 3 types
        assert (cfg.grid_shape, cfg.cell_size, cfg.grid_tag_count) == ((40, 40), 0.5, 5)
        assert cfg.episode_length // cfg.decision_period == 1000  # 1000 decisions per episode
        assert cfg.episode_length * cfg.dt == pytest.approx(base.episode_length * base.dt)  # 100 s both
        assert cfg.decision_period * cfg.dt == pytest.approx(base.dt)  # a decision is 0.1 s in both
        changed = {f.name for f in fields(cfg) if getattr(cfg, f.name) != getattr(base, f.name)}
        assert changed == set(PAPER_SCALE_FIELDS), changed
        assert {k: getattr(cfg, k) for k in PAPER_SCALE_FIELDS} == PAPER_SCALE_FIELDS
    assert presets.paper_scale(types, grid_shape=(8, 8)).grid_shape == (8, 8)  # overrides win


def test_world_registry():
    assert tuple(presets.WORLDS) == ("default", "paper_scale") and presets.DEFAULT_WORLD == "default"
    assert presets.world("default", 2, "seq", "none") == presets.two_type("seq", "none")
    assert presets.world("paper_scale", 3, mode="col") == presets.paper_scale(3, mode="col")
    assert stage_lib.stage_config(3, "het", "ste") == presets.three_type()
    assert stage_lib.stage_config(3, "seq", "ste", world="paper_scale") == presets.paper_scale(3, "seq")
    for bad in ("foo", None, "Default"):
        with pytest.raises(ValueError, match=r"world must be one of default, paper_scale, got "):
            presets.world(bad, 3)
    with pytest.raises(ValueError, match=r"^world must be one of default, paper_scale, got 'foo'"):
        PipelineSettings(world="foo")  # the library names the field; a command line its flag
    with pytest.raises(ValueError, match=r"^world must be one of default, paper_scale, got 'foo'"):
        StudyOptions(world="foo")


def test_world_is_parsed_into_the_pipeline_settings():
    parser = curriculum.build_parser()
    assert curriculum.settings_from_args(parser.parse_args([])).world == "default"
    for argv in (["--world", "paper_scale"], ["--world", "paper_scale", "--preset", "smoke", "--arenas", "4"]):
        settings = curriculum.settings_from_args(parser.parse_args(argv))
        assert settings.world == "paper_scale"
        assert settings.arena_config("col") == presets.paper_scale(3, mode="col")
    assert PipelineSettings().arena_config("het") == presets.three_type()


def test_curriculum_command_takes_its_worlds_compute_dtype():
    """paper_scale pins float32 like its study grid (WORLD_COMPUTE_DTYPES); "auto" stays out of
    the settings (the default world's keys do not change); --compute-dtype overrides either."""
    parser = curriculum.build_parser()
    training = {tuple(argv): dict(curriculum.settings_from_args(parser.parse_args(argv)).training)
                for argv in ([], ["--world", "paper_scale"], ["--world", "paper_scale", "--compute-dtype", "auto"],
                             ["--compute-dtype", "bfloat16"], ["--world", "paper_scale", "--preset", "smoke"])}
    assert training == {(): {}, ("--world", "paper_scale"): {"compute_dtype": "float32"},
                        ("--world", "paper_scale", "--compute-dtype", "auto"): {},
                        ("--compute-dtype", "bfloat16"): {"compute_dtype": "bfloat16"},
                        ("--world", "paper_scale", "--preset", "smoke"): {"compute_dtype": "float32"}}
    assert curriculum.settings_from_args(parser.parse_args([])) == PipelineSettings(steps=())
    assert settings_module.world_compute_dtype("paper_scale") == "float32"
    assert settings_module.world_compute_dtype("default") == "auto"
    with pytest.raises(SystemExit) as exit_info:
        parser.parse_args(["--compute-dtype", "half"])
    assert exit_info.value.code == 2


@pytest.mark.parametrize("module", [curriculum, compare_encodings, curriculum_study, scratch_vs_curriculum])
def test_unknown_world_exits_2_naming_the_worlds(module, capsys):
    with pytest.raises(SystemExit) as exit_info:
        module.main(["--world", "foo"])
    assert exit_info.value.code == 2
    err = capsys.readouterr().err
    assert "--world" in err and "'default', 'paper_scale'" in err and "Traceback" not in err


def test_keys_hold_the_world_and_the_protocol(monkeypatch):
    default, paper = PipelineSettings(), PipelineSettings(world="paper_scale")
    assert default.to_dict()["world"] == "default" and paper.to_dict()["world"] == "paper_scale"
    assert {k: v for k, v in paper.to_dict().items() if k != "world"} == \
        {k: v for k, v in default.to_dict().items() if k != "world"}
    assert default.key() != paper.key()
    assert default.other_world_keys() == {"paper_scale": paper.key()}
    assert StudyOptions().grid_dict()["world"] == "default"
    for world in presets.WORLDS:
        assert StudyOptions(world=world).grid_dict()["protocol"] == settings_module.PROTOCOLS[world]
    # The same settings under older code (another protocol of their world) are another pipeline:
    # never reused; a world's protocol moves its keys only.
    key, paper_key = default.key(), paper.key()
    monkeypatch.setitem(settings_module.PROTOCOLS, "paper_scale", settings_module.PROTOCOLS["paper_scale"] + 1)
    assert PipelineSettings(world="paper_scale").key() != paper_key and PipelineSettings().key() == key
    monkeypatch.setitem(settings_module.PROTOCOLS, "default", settings_module.PROTOCOLS["default"] - 1)
    assert PipelineSettings().key() != key


def test_committed_summaries_have_the_keys_of_their_cells():
    """Every study's committed summaries are found under the keys its cells have today (so a
    rerun of the recorded command reuses them)."""
    builders = {"compare_encodings": lambda o: encoding_cells(o, ENCODINGS), "curriculum_study": curriculum_cells,
                "scratch_vs_curriculum": scratch_cells}
    checked = set()
    for folder in presets.WORLDS:
        index = SummaryIndex(ROOT / "results" / folder)
        for study, cells in builders.items():
            path = ROOT / "results" / folder / study / "invocations.json"
            if not path.exists():
                continue
            options = json.loads(path.read_text())[-1]["options"]
            options.pop("protocol", None)
            seeds_for = tuple((int(t), n) for t, n in options.pop("seeds_for", {}).items())
            opts = StudyOptions(**{**options, "types": tuple(options["types"]), "seeds": tuple(options["seeds"]),
                                   "seeds_for": seeds_for})
            keys = {c.key for c in cells(opts)}
            stray = [summary["cell"] for _, summary in index.by_key.values()
                     if summary["study"] == study and summary["key"] not in keys]
            assert not stray, (folder, study, stray[:5])
            checked.add(folder)
    assert checked == set(presets.WORLDS)


def test_seeds_for_cuts_one_type_setup():
    parser = compare_encodings.build_parser()
    opts = options_from_args(parser.parse_args(["--seeds", "7", "--seeds-for", "3:3", "--encodings", "ste"]))
    names = [c.name for c in encoding_cells(opts, ("ste",))]
    assert sorted(names) == sorted([f"het-2type-ste-seed{s}" for s in range(7)] + [f"het-3type-ste-seed{s}" for s in range(3)])
    assert len(curriculum_cells(opts)) == 7 * 4 + 3 * 4 and len(scratch_cells(opts)) == 7 * 3 + 3 * 3
    assert opts.grid_dict()["seeds_for"] == {3: 3} and "seeds_for" not in StudyOptions().grid_dict()
    for bad in ("4:2", "3:1", "3"):
        with pytest.raises(ValueError, match="seeds_for"):
            options_from_args(parser.parse_args(["--seeds-for", bad]))


def test_world_is_part_of_every_study_cell():
    parser = compare_encodings.build_parser()
    opts = options_from_args(parser.parse_args(["--world", "paper_scale", "--results-dir", "out"]))
    assert opts.world == "paper_scale" and opts.grid_dict()["world"] == "paper_scale"
    assert opts.study_root == Path("out") / "paper_scale"
    assert options_from_args(parser.parse_args(["--results-dir", "out"])).study_root == Path("out") / "default"
    default = StudyOptions(seeds=(0, 1), types=(2, 3))
    paper = StudyOptions(seeds=(0, 1), types=(2, 3), world="paper_scale")
    for build in (lambda o: encoding_cells(o, ("ste",)), curriculum_cells, scratch_cells):
        a, b = build(default), build(paper)
        assert [c.name for c in a] == [c.name for c in b]
        assert all(c.settings.world == "paper_scale" for c in b)
        assert not {c.key for c in a} & {c.key for c in b}


def test_paper_scale_study_writes_under_its_world(tmp_path):
    out = io.StringIO()
    code = compare_encodings.main(["--world", "paper_scale", "--report-only", "--results-dir", str(tmp_path),
                                   "--seeds", "2", "--types", "2", "--encodings", "ste"], out=out)
    assert code == 0, out.getvalue()[-2000:]
    report = tmp_path / "paper_scale" / "compare_encodings" / "report.md"
    assert report.is_file() and not (tmp_path / "compare_encodings").exists()
    assert "World `paper_scale`" in report.read_text()
    assert json.loads(report.with_suffix(".json").read_text())["options"]["world"] == "paper_scale"


def test_paper_scale_pipeline_end_to_end_and_resume_across_worlds(tmp_path):
    """A tiny paper_scale het stage (4 arenas, 1,536 agent-steps) in process; its MLflow records;
    then --resume of its (killed) run: refused in the default world, naming paper_scale; done in it."""
    import torch
    from mlflow.tracking import MlflowClient

    from warp_het.curriculum.pipeline import CurriculumPipeline
    from warp_het.curriculum.settings import NothingToResume

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    uri = f"sqlite:///{tmp_path}/mlflow.db"
    settings = PipelineSettings(world="paper_scale", stages=("het",), steps=(("het", 1500),), arenas=4,
                                eval_arenas=1, gif_frames=0, backend="inline", runners=1, preset="smoke",
                                checkpoint_dir=str(tmp_path / "checkpoints"))
    try:
        out = io.StringIO()
        pipeline = CurriculumPipeline(settings, tracking_uri=uri, progress=False, out=out)
        result = pipeline.run()["het"]
    finally:
        torch.set_num_threads(threads)
    assert result["summary"]["steps_per_arena"] == 5000 and result["summary"]["decisions_per_arena"] == 1000
    assert "1 arenas x 5000 physics steps (1000 decisions)" in out.getvalue()
    client = MlflowClient(tracking_uri=uri)
    parent = client.get_run(pipeline.parent_id)
    stage = client.get_run(result["run_id"])
    assert parent.data.tags["world"] == stage.data.tags["world"] == "paper_scale"
    assert parent.data.params["world"] == stage.data.params["pipeline.world"] == "paper_scale"
    client.set_terminated(pipeline.parent_id, status="KILLED")
    other = PipelineSettings(**{**settings.__dict__, "world": "default"})
    with pytest.raises(NothingToResume, match="was run with --world paper_scale, not --world default"):
        CurriculumPipeline(other, tracking_uri=uri, progress=False, out=io.StringIO(), resume=True).run()
    out = io.StringIO()
    CurriculumPipeline(settings, tracking_uri=uri, progress=False, out=out, resume=True).run()
    assert "[het] finished earlier" in out.getvalue()
    assert client.get_run(pipeline.parent_id).info.status == "FINISHED"
