"""The cells of the paper's studies: which pipelines each study runs, shared between studies by key.

Cells are built by `engine.cell_settings`, so the same (types, encoding, seed, stages) is the
same pipeline in every study: the curriculum study adopts the encoding study's STE het runs and
the scratch study reuses the curriculum study's col runs.

* `encoding_cells`: het from scratch for types x encodings x seeds (Tables III-V, Fig. 3);
* `curriculum_cells`: seq and col fine-tuned from the STE het runs (Table VI, Fig. 4);
* `scratch_cells`: col from scratch for het+col's budget vs het then col (Fig. 7).
"""

from __future__ import annotations

from warp_het.studies.engine import Cell, cell_settings, scaled
from warp_het.studies.options import StudyOptions

def het_cell(opts: StudyOptions, types: int, encoding: str, seed: int) -> Cell:
    return Cell(f"het-{types}type-{encoding}-seed{seed}", cell_settings(opts, types, encoding, seed, ("het",)),
                {"types": types, "encoding": encoding, "seed": seed, "stage": "het"})


def fine_tune_cell(opts: StudyOptions, types: int, stage: str, seed: int) -> Cell:
    """`stage` fine-tuned from the STE het run of the same seed (adopted, not retrained)."""
    return Cell(f"{stage}-{types}type-ste-seed{seed}", cell_settings(opts, types, "ste", seed, ("het", stage)),
                {"types": types, "encoding": "ste", "seed": seed, "stage": stage},
                given=(("het", het_cell(opts, types, "ste", seed).name),))


def scratch_cell(opts: StudyOptions, types: int, seed: int) -> Cell:
    from warp_het.curriculum.stages import paper_steps

    steps = scaled(paper_steps(types, "het"), opts.steps_scale) + scaled(paper_steps(types, "col"), opts.steps_scale)
    return Cell(f"colscratch-{types}type-ste-seed{seed}",
                cell_settings(opts, types, "ste", seed, ("col",), steps={"col": steps}),
                {"types": types, "encoding": "ste", "seed": seed, "stage": "col", "arm": "scratch"})


# Seed-major order: a study stopped half-way has every configuration at the first seeds.
def encoding_cells(opts: StudyOptions, encodings: tuple[str, ...]) -> list[Cell]:
    return [het_cell(opts, t, e, s) for s in opts.seeds for t in opts.types for e in encodings]


def curriculum_cells(opts: StudyOptions, fine_tune: tuple[str, ...] = ("seq", "col")) -> list[Cell]:
    cells = []
    for s in opts.seeds:
        for t in opts.types:
            cells.append(het_cell(opts, t, "ste", s))
            cells += [fine_tune_cell(opts, t, stage, s) for stage in fine_tune]
    return cells


def scratch_cells(opts: StudyOptions) -> list[Cell]:
    cells = []
    for s in opts.seeds:
        for t in opts.types:
            cells += [scratch_cell(opts, t, s), het_cell(opts, t, "ste", s), fine_tune_cell(opts, t, "col", s)]
    return cells

