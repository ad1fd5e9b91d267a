"""Studies find committed run summaries by `PipelineSettings.key()`: the settings a summary
records, read back into `PipelineSettings` (a field it does not name takes its default), must
give the key it was filed under. A new settings field that entered the keys of existing runs
at its default would fail here; such a change must be a stated protocol decision instead
(`warp_het.curriculum.settings.PROTOCOL`)."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import pytest

from warp_het.curriculum.settings import PipelineSettings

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


def test_there_are_committed_summaries():
    assert len(SUMMARIES) > 100


@pytest.mark.parametrize("path", SUMMARIES, ids=lambda p: f"{p.parts[-4]}/{p.parts[-3]}/{p.stem}")
def test_a_committed_summary_is_found_by_its_settings(path):
    summary = json.loads(path.read_text())
    settings = settings_of(summary["settings"])
    assert settings.to_dict() == summary["settings"]
    assert settings.key() == summary["key"]


def test_fields_added_later_leave_the_key_at_their_default():
    """How the fields added after the first committed runs keep their keys: at its default such a
    field is not in the params or the key; set, it is in both."""
    settings = PipelineSettings()
    assert "start_from" not in settings.to_dict() and "also_evaluate_in" not in settings.to_dict()
    assert PipelineSettings(start_from="abc").key() != settings.key()
    assert PipelineSettings(also_evaluate_in=("seq",)).key() != settings.key()
