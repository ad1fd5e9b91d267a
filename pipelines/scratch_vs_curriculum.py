"""`python -m pipelines.scratch_vs_curriculum`: col from scratch vs het then col (Section V.D, Fig. 7).

The curriculum arm is the curriculum study's het and col runs (reused when they exist); the
scratch arm trains col from scratch for het's + col's budget. Writes
results/<world>/scratch_vs_curriculum/report.md.
"""

from __future__ import annotations

import sys

from warp_het.cli import run_main

# torch, Warp and MLflow load inside the functions, after `run_main` has set the process up (warp_het.cli).


def build_parser():
    from warp_het.studies.cells import SCRATCH_TYPES
    from warp_het.studies.engine import study_parser

    return study_parser("scratch_vs_curriculum", """Scratch vs curriculum on collaborative tasks: col trained from
        scratch for the full budget (3-type: 20M + 10M = 30M agent-steps, x --steps-scale) against het 20M then col
        10M fine-tuned from it, over seeds, STE. Report: final cumulative reward of both arms, Student/Welch t-tests,
        Cohen's d, P(curriculum > scratch), Fig. 7 curves. Use the same run flags as the other studies so their runs
        are reused.""", default_types=",".join(map(str, SCRATCH_TYPES)))


def plan(opts, args):
    from warp_het.studies.cells import scratch_cells
    from warp_het.studies.reports.scratch import scratch_report

    return scratch_cells(opts), scratch_report


def main(argv: list[str] | None = None, out=sys.stdout) -> int:
    from warp_het.studies.engine import study_cli

    return study_cli("scratch_vs_curriculum", build_parser, plan, argv, out)

if __name__ == "__main__":
    run_main(main)
