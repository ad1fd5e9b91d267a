"""`python -m pipelines.reproduction`: REPRODUCTION.md from the studies' results/<world>/<study>/report.json.

Every claim of the paper (C1-C5) marked reproduced / partly / not reproduced / not yet run in
each world, test by test, with our numbers, p-values, the paper's numbers, the type-scaling
summary, results/discussion.md (its number references filled in) and each study's wall time.
Trains nothing.
"""

from __future__ import annotations

import sys
from pathlib import Path

from warp_het import options
from warp_het.cli import run_main
from warp_het.studies.claims import reproduction_markdown
from warp_het.studies.summaries import RESULTS_DIR, atomic_write


def build_parser():
    p = options.new_parser(
        "pipelines.reproduction",
        "Write REPRODUCTION.md: the paper's claims (C1 STE beats no encoding and C2 one-hot, in final reward and "
        "learning speed; C3 het transfers to seq and fine-tuning refines it; C4 col is learned and earlier robots wait; "
        "C5 col from scratch fails) judged in each world from the reports of compare_encodings, curriculum_study, "
        "scratch_vs_curriculum (and type_scaling).")
    p.add_argument("--results-dir", default=RESULTS_DIR, help="folder holding <world>/<study>/report.json")
    p.add_argument("--out", default="REPRODUCTION.md", help="markdown file to write")
    return p


def main(argv: list[str] | None = None, out=sys.stdout) -> int:
    args = build_parser().parse_args(argv)
    text, data = reproduction_markdown(args.results_dir)
    atomic_write(Path(args.out), text)
    for world, verdicts in data["verdicts"].items():
        for claim, verdict in verdicts.items():
            print(f"{world:>12}  {claim}  {verdict}", file=out)
    print(f"wrote {args.out}", file=out)
    return 0


if __name__ == "__main__":
    run_main(main)
