"""`python -m pipelines.compare_encodings`: the paper's encoding study (Tables III-V, Fig. 3).

het from scratch for every --types x --encodings x seed under one MLflow study run; writes
results/compare_encodings/report.md (tables beside the paper's numbers, tests, plots). Finished
runs are reused, interrupted ones resumed: rerun the same command to continue or add seeds.
"""

from __future__ import annotations

import argparse
import sys

from warp_het.studies.paper import encoding_cells, encoding_report
from warp_het.studies.engine import HelpFormatter, Study, add_study_args, exit_with_study, options_from_args, parse_encodings


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m pipelines.compare_encodings",
        description="The encoding study: het trained from scratch for each type setup x encoding x seed with the "
                    "paper's budgets (2-type 10M, 3-type 20M agent-steps, x --steps-scale); report with Tables "
                    "III-V (mean, std, t-based 95% CI; STE vs each baseline: Student and Welch t-tests, Cohen's d; "
                    "IQM with stratified-bootstrap CIs and probability of improvement) and Fig. 3 curves.",
        formatter_class=HelpFormatter)
    p.add_argument("--encodings", default="none,ohe,ste", help="type encodings to compare, any of none,ohe,ste")
    add_study_args(p)
    return p


def main(argv: list[str] | None = None, out=sys.stdout) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        opts = options_from_args(args)
        encodings = parse_encodings(args.encodings)
        cells = encoding_cells(opts, encodings)
    except ValueError as error:
        parser.error(str(error))  # exit code 2
    study = Study("compare_encodings", cells, opts, encoding_report(encodings), argv=argv, out=out)
    return exit_with_study(study, args.report_only)


if __name__ == "__main__":
    from warp_het.cli import run_main

    run_main(main)
