"""`StudyContext`: what a study's report builder gets (the cells, their summaries, failures, options)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from warp_het.studies.cell import Cell
from warp_het.studies.options import StudyOptions


@dataclass
class StudyContext:
    """What a report builder gets: the cells, their summaries (None: not available) and failures."""

    name: str
    cells: list[Cell]
    summaries: dict[str, dict | None]
    failures: dict[str, str]
    options: StudyOptions
    study_dir: Path
    invocations: list[dict]
    sources: dict[str, str]
    summary_paths: dict[str, str]
    trained_again: dict[str, str] = field(default_factory=dict)
    """Cells this study trained although another study (the value) had trained them first."""
