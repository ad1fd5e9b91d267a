"""What a study's cell is: `Cell` (one pipeline and its labels), its MLflow tags, and `CellSkipped`.

Which cells the paper's studies run is `cells`; the engine runs them (`engine.Study`), on Ray
too (`ray_cells`), and both take these types from here.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from warp_het.curriculum.settings import PipelineSettings


@dataclass(frozen=True, eq=False)
class Cell:
    """One pipeline of a study."""

    name: str
    """Unique in the study, e.g. `het-2type-ste-seed0`."""
    settings: PipelineSettings
    labels: dict = field(default_factory=dict)
    """types, encoding, seed, arm... for grouping in the report."""
    given: tuple[tuple[str, str], ...] = ()
    """(stage, cell name): stages adopted from that (earlier) cell's result instead of trained."""
    start: str = ""
    """The (earlier) cell whose het result the first stage starts from (`settings.start_from`
    holds that cell's key)."""

    @property
    def key(self) -> str:
        return self.settings.key()


class CellSkipped(RuntimeError):
    """A cell not run because a cell it needs failed or has no result."""


def cell_tags(study: str, cell: Cell) -> dict[str, str]:
    """MLflow tags of a cell's run: the study, the cell and one per label (types, encoding, seed,
    stage, arm; world comes with the pipeline), so the UI can group and filter by any axis."""
    return {"study": study, "cell": cell.name, **{k: str(v) for k, v in cell.labels.items()},
            "arm": str(cell.labels.get("arm", "main"))}
