"""Studies find committed run summaries by `PipelineSettings.key()`: the settings a summary
records, read back into `PipelineSettings` (a field it does not name takes its default), must
give the key it was filed under. A new settings field that entered the keys of existing runs
at its default would fail here; such a change must be a stated protocol decision instead
(`warp_het.curriculum.settings.PROTOCOLS`, one protocol per world)."""

from __future__ import annotations

import dataclasses
import json
from collections import Counter
from pathlib import Path

import pytest

from warp_het.curriculum.settings import PROTOCOLS, PipelineSettings
from warp_het.sim import presets
from warp_het.studies.claims.rules import REPLICATION_SEEDS
from warp_het.studies.summaries import REPLICATION as REPLICATION_FOLDER
from warp_het.studies.summaries import RESULTS_DIR

ROOT = Path(__file__).resolve().parent.parent
REPLICATION = ROOT / RESULTS_DIR / REPLICATION_FOLDER
SUMMARIES = sorted([p for p in (ROOT / "results").glob("*/*/runs/*.json") if REPLICATION not in p.parents]
                   + list(REPLICATION.glob("*/*/runs/*.json")))


def settings_of(recorded: dict) -> PipelineSettings:
    """`PipelineSettings` from its `to_dict()` form (as a run summary records it)."""
    values = {}
    for field in dataclasses.fields(PipelineSettings):
        if field.name not in recorded:
            continue
        value = recorded[field.name]
        if field.name in ("stages", "also_evaluate_in"):
            value = tuple(value.split(",")) if value else ()
        elif field.name in ("steps", "training"):
            value = tuple(value.items())
        values[field.name] = value
    return PipelineSettings(**values)


def folder_of(path: Path) -> str:
    return path.parts[-4]


def test_every_committed_summary_is_in_its_worlds_folder():
    """`SUMMARIES` holds every summary under results/ (none sits deeper or shallower), each in the
    folder of a world."""
    assert SUMMARIES == sorted((ROOT / "results").rglob("runs/*.json"))
    by_folder = Counter(folder_of(p) for p in SUMMARIES)
    assert {folder_of(p) for p in REPLICATION.glob("*/*/runs/*.json")} <= {"default"}
    assert set(by_folder) == set(presets.WORLDS), sorted(by_folder)
    assert by_folder["default"] > 100


@pytest.mark.parametrize("path", SUMMARIES, ids=lambda p: f"{p.parts[-4]}/{p.parts[-3]}/{p.stem}")
def test_a_committed_summary_is_found_by_its_settings(path):
    """...under its world's current protocol."""
    summary = json.loads(path.read_text())
    settings = settings_of(summary["settings"])
    assert settings.to_dict() == summary["settings"]
    assert settings.world == folder_of(path)
    assert settings.key() == summary["key"]


def test_protocols_are_per_world_and_the_default_world_keeps_its_keys():
    """Every world has a protocol, the one in its keys, and each earlier protocol gives other keys.
    The paper_scale grid rule (c93f0e4) moved paper_scale's to 3 and left the default world's at
    the 2 both worlds had then, the one its committed summaries hold (checked one by one above)."""
    assert set(PROTOCOLS) == set(presets.WORLDS)
    for world in presets.WORLDS:
        settings = PipelineSettings(world=world)
        assert settings.key() == settings.key(protocol=PROTOCOLS[world])
        assert all(settings.key() != settings.key(protocol=p) for p in range(1, PROTOCOLS[world]))
    assert PROTOCOLS == {"default": 2, "paper_scale": 3}


def test_fields_added_later_leave_the_key_at_their_default():
    """How the fields added after the first committed runs keep their keys: at its default such a
    field is not in the params or the key; set, it is in both."""
    settings = PipelineSettings()
    assert "start_from" not in settings.to_dict() and "also_evaluate_in" not in settings.to_dict()
    assert PipelineSettings(start_from="abc").key() != settings.key()
    assert PipelineSettings(also_evaluate_in=("seq",)).key() != settings.key()


REPLICATED = sorted(REPLICATION.glob("*/*/runs/*.json"))


def test_every_replication_run_is_traced_to_one_clean_commit():
    """The registered replication (seeds 7-13 of the default world): every run on a replication seed,
    trained by one commit from a clean tree (a pinned install), with one code hash, one CPU model
    and one resolved matmul dtype; none of them reused from, or filed beside, the original's runs."""
    summaries = [json.loads(p.read_text()) for p in REPLICATED]
    assert all(s["settings"].get("seed", 0) in REPLICATION_SEEDS for s in summaries)
    code = {(s["provenance"]["commit"], s["provenance"]["dirty"], s["provenance"]["code_hash"]) for s in summaries}
    assert len(code) <= 1 and all(commit and dirty is False and h for commit, dirty, h in code), code
    assert len({(s["provenance"]["cpu"], s["provenance"]["dtype"]) for s in summaries}) <= 1
    assert all(s["source"] in ("trained", "resumed") for s in summaries)
    originals = {json.loads(p.read_text())["key"] for p in SUMMARIES if REPLICATION not in p.parents}
    assert not originals & {s["key"] for s in summaries}


def test_replication_runs_are_the_original_cells_on_new_seeds():
    """Each replication run is the cell of seeds 0-6 of the same name on seed s - 7: the same
    settings but its seed (and the key of the run it starts from, which follows the seed)."""
    originals = {}
    for p in SUMMARIES:
        if REPLICATION not in p.parents:
            s = json.loads(p.read_text())
            originals.setdefault(s["cell"], s["settings"])
    shift = REPLICATION_SEEDS[0]
    for p in REPLICATED:
        s = json.loads(p.read_text())
        seed = s["settings"]["seed"]
        name = s["cell"].removesuffix(f"seed{seed}") + f"seed{seed - shift}"
        original = originals[name]
        drop = ("seed", "start_from")
        assert {k: v for k, v in s["settings"].items() if k not in drop} == \
            {k: v for k, v in original.items() if k not in drop}, p.name
