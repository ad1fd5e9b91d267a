"""The cells of the paper's studies: which pipelines each study runs, shared between studies by key.

Cells are built by `cell_settings`, so the same (types, encoding, seed, stages) is the
same pipeline in every study: the curriculum study adopts the encoding study's STE het runs and
the scratch study reuses the curriculum study's col runs.

* `encoding_cells`: het from scratch for types x encodings x seeds (Tables III-V, Fig. 3); the
  STE het runs also evaluate their final policy in seq and col (the transferred policy, Section
  III.B) and a uniform-random policy in all three modes, on the same evaluation arenas;
* `curriculum_cells`: seq and col fine-tuned from the STE het runs (Table VI, Fig. 4), and the
  compute-matched control of that fine-tuning: the STE het policy trained the fine-tuning budget
  more in het, evaluated in het, seq and col;
* `scratch_cells`: col from scratch for het+col's budget vs het then col (Fig. 7).
"""

from __future__ import annotations

from warp_het.curriculum.settings import PipelineSettings, dtype_training
from warp_het.curriculum.stages import paper_steps
from warp_het.sim.config import REFERENCE_ENCODING
from warp_het.studies.cell import Cell
from warp_het.studies.options import StudyOptions


def scaled(steps: int, scale: float) -> int:
    return max(1, int(round(steps * scale)))


def cell_settings(opts: StudyOptions, types: int, encoding: str, seed: int, stages: tuple[str, ...],
                  steps: dict[str, int] | None = None, also_evaluate_in: tuple[str, ...] = (),
                  start_from: str = "") -> PipelineSettings:
    """The pipeline of one cell; the same inputs give the same settings (and key) in every study.

    Budgets: `steps` where given, else the paper's (stages.paper_steps) times `steps_scale`;
    arenas, evaluation arenas and GIF frames: the options' where given, else the preset's; the
    matmul dtype: the options' (`StudyOptions.compute_dtype`)."""
    budget = {s: (steps or {}).get(s, scaled(paper_steps(types, s), opts.steps_scale)) for s in stages}
    smoke = opts.preset == "smoke"
    preset = PipelineSettings.smoke(stages=stages) if smoke else PipelineSettings(stages=stages)
    return PipelineSettings(
        stages=stages, types=types, encoding=encoding, seed=seed, steps=tuple(budget.items()), init_from="het",
        runners=opts.runners, backend=opts.backend,
        arenas=opts.arenas if opts.arenas is not None else preset.arenas,
        eval_arenas=opts.eval_arenas if opts.eval_arenas is not None else preset.eval_arenas,
        gif_frames=opts.gif_frames if opts.gif_frames is not None else preset.gif_frames,
        preset=opts.preset, experiment=opts.experiment or PipelineSettings.experiment, checkpoint_dir=opts.checkpoint_dir,
        checkpoint_every_s=min(opts.checkpoint_every_s, preset.checkpoint_every_s) if smoke else opts.checkpoint_every_s,
        max_runner_restarts=opts.max_runner_restarts, world=opts.world, also_evaluate_in=also_evaluate_in,
        start_from=start_from,
        training=dtype_training(opts.compute_dtype))


TRANSFER_MODES = ("seq", "col")
"""Where the STE het policy is evaluated beside het: the modes the curriculum fine-tunes."""


def het_cell(opts: StudyOptions, types: int, encoding: str, seed: int, steps: int | None = None,
             transfer: bool = True) -> Cell:
    """het from scratch (`steps`: the budget, default the paper's x steps_scale); an STE run with
    `transfer` also evaluates its policy in TRANSFER_MODES and the random policy."""
    also = TRANSFER_MODES if encoding == REFERENCE_ENCODING and transfer else ()
    return Cell(f"het-{types}type-{encoding}-seed{seed}",
                cell_settings(opts, types, encoding, seed, ("het",), also_evaluate_in=also,
                              steps=None if steps is None else {"het": steps}),
                {"types": types, "encoding": encoding, "seed": seed, "stage": "het"})


SCALING_STEPS_PER_OTHER_TYPE = 10_000_000
"""Type scaling's het budget: 10M agent-steps per other type a robot must tell apart, 10M x (N - 1):
the paper's 10M for 2 types and 20M for 3, continued the same way."""


def scaling_steps(types: int) -> int:
    return SCALING_STEPS_PER_OTHER_TYPE * (types - 1)


def scaling_cells(opts: StudyOptions, encodings: tuple[str, ...] = ("ohe", REFERENCE_ENCODING)) -> list[Cell]:
    """het from scratch for N = opts.types (2..6) x encodings x seeds, budget `scaling_steps(N)` x
    steps_scale; the 2- and 3-type cells are the encoding study's (same keys: reused)."""
    cells = []
    for s in opts.seeds:
        for t in [t for t in opts.types if s in opts.seeds_of(t)]:
            for e in encodings:
                if t <= 3:
                    assert scaling_steps(t) == paper_steps(t, "het")
                    cells.append(het_cell(opts, t, e, s))
                else:
                    cells.append(het_cell(opts, t, e, s, steps=scaled(scaling_steps(t), opts.steps_scale),
                                          transfer=False))
    return cells


def control_cell(opts: StudyOptions, types: int, seed: int) -> Cell:
    """The STE het policy of `seed` trained on in het for the fine-tuning budget (seq's and col's
    are the same, the paper's 10M x steps_scale): the compute-matched control of seq and col."""
    source = het_cell(opts, types, REFERENCE_ENCODING, seed)
    budget = scaled(paper_steps(types, TRANSFER_MODES[0]), opts.steps_scale)
    return Cell(f"hetcontrol-{types}type-ste-seed{seed}",
                cell_settings(opts, types, REFERENCE_ENCODING, seed, ("het",), steps={"het": budget}, also_evaluate_in=TRANSFER_MODES,
                              start_from=source.key),
                {"types": types, "encoding": REFERENCE_ENCODING, "seed": seed, "stage": "het", "arm": "control"},
                start=source.name)


def fine_tune_cell(opts: StudyOptions, types: int, stage: str, seed: int) -> Cell:
    """`stage` fine-tuned from the STE het run of the same seed (adopted, not retrained)."""
    return Cell(f"{stage}-{types}type-{REFERENCE_ENCODING}-seed{seed}", cell_settings(opts, types, REFERENCE_ENCODING, seed, ("het", stage)),
                {"types": types, "encoding": REFERENCE_ENCODING, "seed": seed, "stage": stage},
                given=(("het", het_cell(opts, types, REFERENCE_ENCODING, seed).name),))


def scratch_cell(opts: StudyOptions, types: int, seed: int) -> Cell:
    steps = scaled(paper_steps(types, "het"), opts.steps_scale) + scaled(paper_steps(types, "col"), opts.steps_scale)
    return Cell(f"colscratch-{types}type-ste-seed{seed}",
                cell_settings(opts, types, REFERENCE_ENCODING, seed, ("col",), steps={"col": steps}),
                {"types": types, "encoding": REFERENCE_ENCODING, "seed": seed, "stage": "col", "arm": "scratch"})


# Seed-major order: a study stopped half-way has every configuration at the first seeds.
def encoding_cells(opts: StudyOptions, encodings: tuple[str, ...]) -> list[Cell]:
    return [het_cell(opts, t, e, s) for s in opts.seeds for t in opts.types if s in opts.seeds_of(t) for e in encodings]


def curriculum_cells(opts: StudyOptions, fine_tune: tuple[str, ...] = ("seq", "col"),
                     control: bool = True) -> list[Cell]:
    cells = []
    for s in opts.seeds:
        for t in [t for t in opts.types if s in opts.seeds_of(t)]:
            cells.append(het_cell(opts, t, REFERENCE_ENCODING, s))
            cells += [fine_tune_cell(opts, t, stage, s) for stage in fine_tune]
            if control:
                cells.append(control_cell(opts, t, s))
    return cells


SCRATCH_TYPES = (3,)
"""The type setups of scratch_vs_curriculum by default (Fig. 7 is 3-type): its command's --types and
the paper grid's --scratch-types."""


def scratch_cells(opts: StudyOptions) -> list[Cell]:
    cells = []
    for s in opts.seeds:
        for t in [t for t in opts.types if s in opts.seeds_of(t)]:
            cells += [scratch_cell(opts, t, s), het_cell(opts, t, REFERENCE_ENCODING, s), fine_tune_cell(opts, t, "col", s)]
    return cells

