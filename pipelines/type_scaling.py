"""`python -m pipelines.type_scaling`: STE vs one-hot as the number of robot types grows (beyond the paper).

het from scratch for N = 2..6 types x {one-hot, STE} x seeds (default 3), budget 10M x (N - 1)
agent-steps; the 2- and 3-type runs are the encoding study's (reused). Writes
results/default/type_scaling/report.md: the table per N, whether STE's advantage grows with N,
and the figure.
"""

from __future__ import annotations

import sys

from warp_het.cli import run_main

# torch, Warp and MLflow load inside the functions, after `run_main` has set the process up (warp_het.cli).


def build_parser():
    from warp_het.studies.engine import study_parser

    p = study_parser("type_scaling", """Beyond the paper (its first item of future work): het trained from scratch for
        N robot types (the presets beyond 3: 4 robots and 20 tasks per type), STE vs one-hot, budget 10M x (N - 1)
        agent-steps (x --steps-scale; the paper's 10M and 20M for 2 and 3 types). Report: final reward and learning
        speed per N with every seed, the tests of STE vs one-hot, one regression over every run (reward ~
        encoding x N, the interaction with its 95% CI), what else grows with N, and a figure.""",
                     default_types="2,3,4,5,6")
    p.set_defaults(seeds=3)
    return p


def plan(opts, args):
    from warp_het.studies.cells import scaling_cells
    from warp_het.studies.reports.scaling import scaling_report

    return scaling_cells(opts), scaling_report()


def main(argv: list[str] | None = None, out=sys.stdout) -> int:
    from warp_het.studies.engine import study_cli

    return study_cli("type_scaling", build_parser, plan, argv, out)

if __name__ == "__main__":
    run_main(main)
