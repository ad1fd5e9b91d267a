"""`python -m pipelines.scratch_vs_curriculum`: col from scratch vs het then col (Section V.D, Fig. 7).

The curriculum arm is the curriculum study's het and col runs (reused when they exist); the
scratch arm trains col from scratch for het's + col's budget. Writes
results/scratch_vs_curriculum/report.md.
"""

from __future__ import annotations

import argparse
import sys

from warp_het.studies.paper import scratch_cells, scratch_report
from warp_het.studies.engine import HelpFormatter, Study, add_study_args, exit_with_study, options_from_args


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m pipelines.scratch_vs_curriculum",
        description="Scratch vs curriculum on collaborative tasks: col trained from scratch for the full budget "
                    "(3-type: 20M + 10M = 30M agent-steps, x --steps-scale) against het 20M then col 10M fine-tuned "
                    "from it, over seeds, STE. Report: final cumulative reward of both arms, Student/Welch t-tests, "
                    "Cohen's d, P(curriculum > scratch), Fig. 7 curves. Use the same run flags as the other studies "
                    "so their runs are reused.",
        formatter_class=HelpFormatter)
    add_study_args(p, default_types="3")
    return p


def main(argv: list[str] | None = None, out=sys.stdout) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        opts = options_from_args(args)
        cells = scratch_cells(opts)
    except ValueError as error:
        parser.error(str(error))  # exit code 2
    study = Study("scratch_vs_curriculum", cells, opts, scratch_report, argv=argv, out=out)
    return exit_with_study(study, args.report_only)


if __name__ == "__main__":
    from warp_het.cli import run_main

    run_main(main)
