"""The whole grid of a world in one command (`python -m pipelines.paper_grid`): the cells of
compare_encodings, curriculum_study and scratch_vs_curriculum in one dependency-aware order.

Why one order: checkpoints and `mlruns/` do not move from one working machine to the next, and
a fine-tuning cell needs its het cell's checkpoint. Run study after study, a stop leaves het
runs whose seq, col and control must later train het again elsewhere. `grid_order` runs the grid
depth-first per (setup, seed): the STE het cell, then the cells started from it (seq, col, the
control), then that seed's other encodings and the scratch run, so a stop loses at most the
group in flight. Each cell keeps its study: its summary goes to the study that lists it first
(the folder the study commands, run in order, would give it), the others reuse it; the engine
(`engine.run_grid`) runs the groups and rebuilds every report and REPRODUCTION.md after each.
The three study commands keep working on the same summaries: their cells have the same keys.
"""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

from warp_het import options
from warp_het.cli import StopSignals, exit_code
from warp_het.cpus import cpu_model
from warp_het.files import atomic_write_text
from warp_het.curriculum.tracking import TrackingUnreachable
from warp_het.sim.config import ENCODINGS
from warp_het.studies.cell import Cell
from warp_het.studies.cells import curriculum_cells, encoding_cells, scratch_cells
from warp_het.studies.engine import Study, run_grid
from warp_het.studies.options import FINE_TUNE, StudyOptions, options_from_args, parse_encodings
from warp_het.studies.reports.curriculum import curriculum_report
from warp_het.studies.reports.encoding import encoding_report
from warp_het.studies.replication import reproduction_page
from warp_het.studies.reports.scratch import scratch_report
from warp_het.studies.summaries import run_provenance

GRID_ENCODINGS = {"paper_scale": ("none", "ohe", "ste")}
"""compare_encodings' encodings in a world's grid (default: all of `ENCODINGS`): the ablations
(ohe_centered, ohe_scaled) are a question of the default world."""

def grid_order(plans: dict[str, list[Cell]]) -> list[list[tuple[str, Cell]]]:
    """The cells of several studies ({study: cells}, in the order the study commands run) as
    groups, one per (types, seed) in the order the groups first appear, each a list of (study,
    cell): every pipeline key once, owned by the first study listing it; within a group the cells
    on a dependency chain (`Cell.given`, `Cell.start`) first, each after what it needs, then the
    others, in the studies' order. A cell needing one outside its group or the plans is a
    ValueError (the group would not be self-contained)."""
    owner: dict[str, tuple[str, Cell]] = {}
    needs: dict[str, list[str]] = {}
    for study, cells in plans.items():
        keys = {c.name: c.key for c in cells}
        for cell in cells:
            names = [name for _, name in cell.given] + ([cell.start] if cell.start else [])
            missing = [n for n in names if n not in keys]
            if missing:
                raise ValueError(f"cells: {study}'s {cell.name} needs {missing}, not among its cells")
            owner.setdefault(cell.key, (study, cell))
            needs.setdefault(cell.key, [])
            needs[cell.key] += [keys[n] for n in names if keys[n] not in needs[cell.key]]
    group_of = {key: (c.settings.types, c.settings.seed) for key, (_, c) in owner.items()}
    chained = {key for key, needed in needs.items() if needed} | {k for needed in needs.values() for k in needed}
    groups: dict[tuple[int, int], list[str]] = {}
    for key in owner:
        groups.setdefault(group_of[key], []).append(key)
    out = []
    for group, keys in groups.items():
        done: list[str] = []

        def visit(key: str) -> None:
            if key in done:
                return
            for needed in needs[key]:
                if group_of[needed] != group:
                    raise ValueError(f"cells: {owner[key][1].name} needs {owner[needed][1].name} of another "
                                     f"(types, seed) group")
                visit(needed)
            done.append(key)

        for key in [k for k in keys if k in chained] + [k for k in keys if k not in chained]:
            visit(key)
        out.append([owner[key] for key in done])
    return out


def grid_plans(opts: StudyOptions, encodings: tuple[str, ...], scratch_types: tuple[int, ...]) -> dict:
    """{study: (cells, report builder, options)} of the grid, as the three study commands would
    plan them with these options (scratch_vs_curriculum at `scratch_types`)."""
    scratch_opts = dataclasses.replace(opts, types=scratch_types,
                                       seeds_for=tuple((t, n) for t, n in opts.seeds_for if t in scratch_types))
    return {"compare_encodings": (encoding_cells(opts, encodings), encoding_report(encodings), opts),
            "curriculum_study": (curriculum_cells(opts, FINE_TUNE), curriculum_report(FINE_TUNE), opts),
            "scratch_vs_curriculum": (scratch_cells(scratch_opts), scratch_report, scratch_opts)}


def _plan(args) -> tuple[StudyOptions, tuple[str, ...], tuple[int, ...]]:
    """Validated options, encodings and scratch type setups; ValueError naming the field."""
    opts = options_from_args(args)
    if opts.ray_address:
        raise ValueError("ray_address: the grid runs its cells here, one after another, depth-first; on a Ray "
                         "cluster run the three study commands, each with --ray-address")
    encodings = parse_encodings(args.encodings) if args.encodings else GRID_ENCODINGS.get(opts.world, ENCODINGS)
    try:
        scratch_types = tuple(int(t) for t in args.scratch_types.split(",") if t.strip())
    except ValueError:
        raise ValueError(f"scratch_types: expected comma-separated integers, got {args.scratch_types!r}") from None
    if not scratch_types or not set(scratch_types) <= set(opts.types) or len(set(scratch_types)) != len(scratch_types):
        raise ValueError(f"scratch_types must be distinct type setups of types {args.types}, got {args.scratch_types!r}")
    return opts, encodings, scratch_types


MATMUL_DTYPES = ("float32", "bfloat16")


def check_dtype(required: str | None, cells: list[Cell]) -> None:
    """ValueError naming `require_dtype` unless every cell's matmuls resolve to `required` on this
    machine (`run_provenance`, as the learner resolves them); None checks nothing. A grid that spans
    sittings on machines whose CPUs resolve "auto" differently then stops instead of mixing dtypes."""
    if required is None:
        return
    if required not in MATMUL_DTYPES:
        raise ValueError(f"require_dtype must be one of {MATMUL_DTYPES}, got {required!r}")
    found = sorted({run_provenance(c.settings)["dtype"] for c in cells})
    if found != [required]:
        raise ValueError(f"require_dtype: this machine ({cpu_model()}) resolves the cells' matmuls to "
                         f"{', '.join(found)}, not {required}; run on a CPU that resolves {required} "
                         f"(its runs must not mix dtypes)")


def grid_cli(build_parser, argv: list[str] | None = None, out=sys.stdout) -> int:
    """`python -m pipelines.paper_grid`: parse `argv`, run the grid (`run_grid`), write
    REPRODUCTION.md (`--reproduction-out`) after every group. Exit statuses as `study_cli`'s."""
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    args = parser.parse_args(argv)
    opts, encodings, scratch_types = options.parse_or_exit(parser, lambda: _plan(args))
    plans = grid_plans(opts, encodings, scratch_types)
    if not args.report_only:
        options.parse_or_exit(parser, lambda: check_dtype(args.require_dtype,
                                                          [c for cells, _, _ in plans.values() for c in cells]))
    command = "python -m pipelines.paper_grid"
    studies = [Study(name, cells, study_opts, report, argv=argv, out=out, command=command)
               for name, (cells, report, study_opts) in plans.items()]
    groups = grid_order({name: cells for name, (cells, _, _) in plans.items()})

    failed: list[str] = []

    def reproduction() -> None:
        """REPRODUCTION.md from the reports as they stand; a failure to build it is said and the
        grid goes on (hours of training must not stop for a report), the last one sets exit 1."""
        try:
            atomic_write_text(Path(args.reproduction_out), reproduction_page(opts.results_dir)[0])
            failed.clear()
        except Exception as error:
            failed[:] = [f"{type(error).__name__}: {error}"]
            print(f"{args.reproduction_out} not rebuilt: {failed[0]}", file=out, flush=True)

    with StopSignals() as stops:
        try:
            code = run_grid(studies, groups, reproduction, report_only=args.report_only)
        except KeyboardInterrupt as error:
            return exit_code(error)
        except TrackingUnreachable as error:  # it names the field: say the flag
            print(f"{command}: error: {options.flag_message(parser, str(error))}", file=sys.stderr, flush=True)
            return 2
        stops.finished()
    if failed:
        return max(code, 1)
    print(f"wrote {args.reproduction_out}", file=out, flush=True)
    return code
