"""`python -m pipelines.compare_encodings`: the paper's encoding study (Tables III-V, Fig. 3).

het from scratch for every --types x --encodings x seed, in one MLflow experiment per study and
world (a run per cell); writes results/<world>/compare_encodings/report.md (tables beside the
paper's numbers, tests, plots). Finished
runs are reused, interrupted ones resumed: rerun the same command to continue or add seeds.
"""

from __future__ import annotations

import sys

from warp_het.cli import run_main
from warp_het.sim.config import ENCODINGS

# torch, Warp and MLflow load inside the functions, after `run_main` has set the process up (warp_het.cli).


def plan(opts, args):
    from warp_het.studies.cells import encoding_cells
    from warp_het.studies.options import parse_encodings
    from warp_het.studies.reports.encoding import encoding_report

    encodings = parse_encodings(args.encodings)
    return encoding_cells(opts, encodings), encoding_report(encodings)


def build_parser():
    from warp_het.studies.engine import study_parser

    return study_parser("compare_encodings", """The encoding study: het trained from scratch for each type setup x
        encoding x seed with the paper's budgets (2-type 10M, 3-type 20M agent-steps, x --steps-scale); report with
        Tables III-V (mean, std, t-based 95% CI; STE vs each baseline: Student and Welch t-tests, Cohen's d; IQM
        with stratified-bootstrap CIs and probability of improvement) and Fig. 3 curves.""",
                        ("--encodings", ",".join(ENCODINGS), f"type encodings to compare, any of {','.join(ENCODINGS)} "
                         "(ohe_centered = one-hot - 1/N and ohe_scaled = 2 one-hot: STE's shift and scale apart)"))


def main(argv: list[str] | None = None, out=sys.stdout) -> int:
    from warp_het.studies.engine import study_cli

    return study_cli("compare_encodings", build_parser, plan, argv, out)

if __name__ == "__main__":
    run_main(main)
