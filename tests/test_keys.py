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

ROOT = Path(__file__).resolve().parent.parent
SUMMARIES = sorted((ROOT / "results").glob("*/*/runs/*.json"))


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
