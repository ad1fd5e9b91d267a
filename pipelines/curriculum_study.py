"""`python -m pipelines.curriculum_study`: seq and col fine-tuned from het over seeds (Table VI, Fig. 4).

Every STE het run is the encoding study's (same settings: adopted, not retrained); each seed
gets a seq and a col pipeline starting from it. Writes results/curriculum_study/report.md.
"""

from __future__ import annotations

import argparse
import sys

from warp_het.studies.paper import curriculum_cells, curriculum_report
from warp_het.studies.engine import HelpFormatter, Study, add_study_args, exit_with_study, options_from_args

FINE_TUNE = ("seq", "col")


def parse_fine_tune(text: str) -> tuple[str, ...]:
    names = tuple(v.strip() for v in text.split(",") if v.strip())
    unknown = [n for n in names if n not in FINE_TUNE]
    if not names or unknown or len(set(names)) != len(names):
        raise ValueError(f"--fine-tune: expected any of {','.join(FINE_TUNE)} without repeats, got {text!r}")
    return tuple(n for n in FINE_TUNE if n in names)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m pipelines.curriculum_study",
        description="The curriculum study: for each type setup and seed, the STE het run (shared with "
                    "compare_encodings: run both with the same --steps-scale/--arenas/--runners/--backend/--preset/"
                    "--eval-arenas so het is reused) fine-tuned on seq and on col for 10M agent-steps each (x "
                    "--steps-scale). Report: cumulative reward and task completion before and after fine-tuning "
                    "with t-tests (independent and paired), col waiting times, Table VI from the best runs, Fig. 4.",
        formatter_class=HelpFormatter)
    p.add_argument("--fine-tune", default="seq,col", help="stages fine-tuned from het, any of seq,col")
    add_study_args(p)
    return p


def main(argv: list[str] | None = None, out=sys.stdout) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        opts = options_from_args(args)
        fine_tune = parse_fine_tune(args.fine_tune)
        cells = curriculum_cells(opts, fine_tune)
    except ValueError as error:
        parser.error(str(error))  # exit code 2
    study = Study("curriculum_study", cells, opts, curriculum_report(fine_tune), argv=argv, out=out)
    return exit_with_study(study, args.report_only)


if __name__ == "__main__":
    from warp_het.cli import run_main

    run_main(main)
