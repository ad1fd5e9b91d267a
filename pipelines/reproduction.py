"""`python -m pipelines.reproduction`: REPRODUCTION.md from the studies' results/<world>/<study>/report.json.

Every claim of the paper (C1-C7, C3 and C4 in three parts each) judged in each world by its
registered tests (warp_het/studies/claims/rules.py): the paper's sentences quoted, raw and
Holm-adjusted p, effect sizes with 95% CIs, why each setup has its seeds, the type-scaling
regression, results/discussion.md (its number references filled in), the registered tests and how
they changed, and each study's wall time; the default world's registered replication on seeds 7-13
beside its original (`warp_het.studies.replication`) and the power of each deciding test. Trains nothing.
"""

from __future__ import annotations

import sys
from pathlib import Path

from warp_het import options
from warp_het.cli import run_main
from warp_het.files import atomic_write_text
from warp_het.studies.summaries import RESULTS_DIR

# torch, Warp and MLflow load inside the functions, after `run_main` has set the process up (warp_het.cli).


def build_parser():
    p = options.new_parser(
        "pipelines.reproduction",
        "Write REPRODUCTION.md: the paper's claims (C1/C2 STE beats no encoding / one-hot in final reward and "
        "learning speed; C3a-c het transfers to seq, seq fine-tuning refines it, seq-in-seq above het-in-het; C4a-c "
        "the same for col, col above a random policy with the earlier robots waiting; C5 col from scratch fails; C6 "
        "STE improves task specialization; C7 and stability) judged in each world by their registered tests from "
        "the reports of compare_encodings, curriculum_study, scratch_vs_curriculum (and type_scaling). Trains nothing.")
    p.add_argument("--results-dir", default=RESULTS_DIR,
                   help="folder holding <world>/<study>/report.json")
    p.add_argument("--out", default="REPRODUCTION.md", help="markdown file to write")
    return p


def main(argv: list[str] | None = None, out=sys.stdout) -> int:
    from warp_het.studies.replication import reproduction_page

    args = build_parser().parse_args(argv)
    text, data = reproduction_page(args.results_dir)
    atomic_write_text(Path(args.out), text)
    for world, verdicts in data["verdicts"].items():
        for claim, verdict in verdicts.items():
            print(f"{world:>14}  {claim}  {verdict}", file=out)
    for claim, found in data["replication"].items():
        agree = {True: "agrees with seeds 0-6", False: "DISAGREES with seeds 0-6", None: "not finished"}[found["agree"]]
        print(f"{'replication':>14}  {claim}  {found['replicated']} ({agree})", file=out)
    print(f"wrote {args.out}", file=out)
    return 0


if __name__ == "__main__":
    run_main(main)
