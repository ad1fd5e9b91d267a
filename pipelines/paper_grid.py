"""`python -m pipelines.paper_grid`: the whole grid of a world in one command.

The cells of compare_encodings, curriculum_study (transfer evaluations, compute-matched
controls) and scratch_vs_curriculum, depth-first per (setup, seed) (`warp_het.studies.grid`), so
a stop loses at most the group in flight; after each group the three reports under
results/<world>/ and REPRODUCTION.md are rebuilt from what has finished. The study commands keep
working on the same summaries.
"""

from __future__ import annotations

import sys

from warp_het.cli import run_main
from warp_het.sim.config import ENCODINGS

# torch, Warp and MLflow load inside the functions, after `run_main` has set the process up (warp_het.cli).


def build_parser():
    from warp_het.studies.cells import SCRATCH_TYPES
    from warp_het.studies.engine import study_parser
    from warp_het.studies.grid import GRID_ENCODINGS, MATMUL_DTYPES

    p = study_parser("paper_grid", """The whole grid of a world: compare_encodings (het per type setup x encoding
        x seed), curriculum_study (seq and col fine-tuned from the STE het runs, the compute-matched control) and
        scratch_vs_curriculum (col from scratch), run depth-first per (setup, seed): the STE het run, then the runs
        started from it, then that seed's other encodings and the scratch run. Finished runs are reused and
        interrupted ones resumed (rerun the same command to continue); each study's report and REPRODUCTION.md
        are rebuilt after every (setup, seed). Float32 matmuls in the paper_scale world.""",
                     ("--encodings", None, "compare_encodings' encodings, any of " + ",".join(ENCODINGS) + "; default: "
                      + "; ".join(f"{','.join(e)} in the {w} world" for w, e in GRID_ENCODINGS.items())
                      + ", all elsewhere"))
    p.add_argument("--scratch-types", default=",".join(map(str, SCRATCH_TYPES)),
                   help="type setups of scratch_vs_curriculum (of --types)")
    p.add_argument("--require-dtype", default=None, choices=MATMUL_DTYPES,
                   help="train only if this machine resolves every run's matmul dtype to this one (a grid that "
                        "spans sittings on different CPUs must not mix dtypes); default: no check")
    p.add_argument("--reproduction-out", default="REPRODUCTION.md",
                   help="where REPRODUCTION.md (pipelines.reproduction, from every world's reports) is written")
    return p


def main(argv: list[str] | None = None, out=sys.stdout) -> int:
    from warp_het.studies.grid import grid_cli

    return grid_cli(build_parser, argv, out)

if __name__ == "__main__":
    run_main(main)
