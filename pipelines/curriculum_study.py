"""`python -m pipelines.curriculum_study`: seq and col fine-tuned from het over seeds (Table VI, Fig. 4).

Every STE het run is the encoding study's (same settings: adopted, not retrained); each seed
gets a seq and a col pipeline starting from it, and the control: het trained on in het for the
same budget (Section III.B's transfer, then refinement). Writes results/<world>/curriculum_study/report.md.
"""

from __future__ import annotations

import sys

from warp_het.cli import run_main

# torch, Warp and MLflow load inside the functions, after `run_main` has set the process up (warp_het.cli).


def build_parser():
    from warp_het.studies.engine import study_parser
    from warp_het.studies.options import FINE_TUNE

    return study_parser("curriculum_study", """The curriculum study: for each type setup and seed, the STE het run
        (shared with compare_encodings: run both with the same
        --steps-scale/--arenas/--runners/--backend/--preset/--eval-arenas so het is reused) fine-tuned on seq and on
        col for 10M agent-steps each (x --steps-scale), and the compute-matched control: the same het run trained
        10M more in het. Report: cumulative reward and task completion before and after fine-tuning with t-tests
        (independent and paired), transfer then refinement (random vs the zero-shot het policy vs the control vs
        the fine-tuned policy on the same evaluation arenas, paired tests), col waiting times and col in the
        paper's units, Table VI from the best runs, Fig. 4.""", ("--fine-tune", ",".join(FINE_TUNE), "stages fine-tuned from het, any of seq,col"))


def plan(opts, args):
    """Cells and report of the stages --fine-tune names."""
    from warp_het.studies.cells import curriculum_cells
    from warp_het.studies.options import parse_fine_tune
    from warp_het.studies.reports.curriculum import curriculum_report

    stages = parse_fine_tune(args.fine_tune)
    return curriculum_cells(opts, stages), curriculum_report(stages)


def main(argv: list[str] | None = None, out=sys.stdout) -> int:
    from warp_het.studies.engine import study_cli

    return study_cli("curriculum_study", build_parser, plan, argv, out)

if __name__ == "__main__":
    run_main(main)
