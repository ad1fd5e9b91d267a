"""Studies find committed run summaries by `PipelineSettings.key()`: the settings a summary
records, read back into `PipelineSettings` (a field it does not name takes its default), must
give the key it was filed under. A new settings field that entered the keys of existing runs
at its default would fail here; such a change must be a stated protocol decision instead
(`warp_het.curriculum.settings.PROTOCOLS`, one protocol per world). Retired results
(`warp_het.studies.summaries.RETIRED`) were filed under their world's protocol of then: checked
against that one, and shown to be found by no current study of their world."""

from __future__ import annotations

import dataclasses
import json
from collections import Counter
from pathlib import Path

import pytest

from warp_het.curriculum.settings import PROTOCOLS, PipelineSettings
from warp_het.sim import presets
from warp_het.sim.config import ENCODINGS
from warp_het.studies.cells import curriculum_cells, encoding_cells
from warp_het.studies.options import StudyOptions
from warp_het.studies.summaries import RETIRED, SummaryIndex

ROOT = Path(__file__).resolve().parent.parent
SUMMARIES = sorted((ROOT / "results").glob("*/*/runs/*.json"))
RETIRED_COUNTS = {"paper_scale_v1": 34}
"""The summaries each retired folder holds: retired results never gain or lose one."""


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


def test_every_committed_summary_is_found_in_a_world_or_a_retired_folder():
    """`SUMMARIES` holds every summary under results/ (none sits deeper or shallower), each in a
    world's folder or a retired one: the 34 of paper_scale_v1 and every default-world one."""
    assert SUMMARIES == sorted((ROOT / "results").rglob("runs/*.json"))
    by_folder = Counter(folder_of(p) for p in SUMMARIES)
    assert set(by_folder) <= set(presets.WORLDS) | set(RETIRED), sorted(by_folder)
    assert {f: by_folder[f] for f in RETIRED} == RETIRED_COUNTS
    assert by_folder["default"] > 100


@pytest.mark.parametrize("path", SUMMARIES, ids=lambda p: f"{p.parts[-4]}/{p.parts[-3]}/{p.stem}")
def test_a_committed_summary_is_found_by_its_settings(path):
    """...under the protocol it was made under: its world's current one, or its retired folder's."""
    summary = json.loads(path.read_text())
    settings = settings_of(summary["settings"])
    assert settings.to_dict() == summary["settings"]
    retired = RETIRED.get(folder_of(path))
    assert settings.world == (retired.world if retired else folder_of(path))
    if retired is None:
        assert settings.key() == summary["key"]
    else:
        assert settings.key(protocol=retired.protocol) == summary["key"] != settings.key()


def test_protocols_are_per_world_and_the_default_world_keeps_its_keys():
    """Every world has a protocol, the one in its keys. The paper_scale grid rule (c93f0e4) moved
    paper_scale's past that of its retired results and left the default world's at the protocol
    both worlds had then, the one its committed summaries hold (checked one by one above)."""
    assert set(PROTOCOLS) == set(presets.WORLDS)
    for world in presets.WORLDS:
        settings = PipelineSettings(world=world)
        assert settings.key() == settings.key(protocol=PROTOCOLS[world])
        assert all(settings.key() != settings.key(protocol=p) for p in range(1, PROTOCOLS[world]))
    for retired in RETIRED.values():
        assert PROTOCOLS[retired.world] > retired.protocol
    assert PROTOCOLS["default"] == RETIRED["paper_scale_v1"].protocol


@pytest.mark.parametrize("folder", sorted(RETIRED))
def test_a_study_of_the_world_reuses_no_retired_summary(folder):
    """`--world paper_scale` finds no summary of results/paper_scale_v1/: its index reads
    results/paper_scale/ only, and the keys of the same settings, and of the cells the retired
    studies' own options give today, hold protocol 3, so not even an index over the retired folder
    has one of them."""
    retired = RETIRED[folder]
    summaries = [json.loads(p.read_text()) for p in SUMMARIES if folder_of(p) == folder]
    keys = {s["key"] for s in summaries}
    current = {settings_of(s["settings"]).key() for s in summaries}
    assert len(current) == len(summaries) and not current & keys
    assert not set(SummaryIndex(ROOT / "results" / retired.world).by_key) & keys
    for study, build in {"compare_encodings": lambda o: encoding_cells(o, ENCODINGS),
                         "curriculum_study": curriculum_cells}.items():
        options = json.loads((ROOT / "results" / folder / study / "invocations.json").read_text())[-1]["options"]
        assert (options.pop("protocol"), options["world"]) == (retired.protocol, retired.world)
        seeds_for = tuple((int(t), n) for t, n in options.pop("seeds_for", {}).items())
        opts = StudyOptions(**{**options, "types": tuple(options["types"]), "seeds": tuple(options["seeds"]),
                               "seeds_for": seeds_for})
        assert not {c.key for c in build(opts)} & keys, study


def test_fields_added_later_leave_the_key_at_their_default():
    """How the fields added after the first committed runs keep their keys: at its default such a
    field is not in the params or the key; set, it is in both."""
    settings = PipelineSettings()
    assert "start_from" not in settings.to_dict() and "also_evaluate_in" not in settings.to_dict()
    assert PipelineSettings(start_from="abc").key() != settings.key()
    assert PipelineSettings(also_evaluate_in=("seq",)).key() != settings.key()
