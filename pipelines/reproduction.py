"""`python -m pipelines.reproduction`: REPRODUCTION.md from the studies' results/<study>/report.json.

Every claim of the paper marked reproduced / partly / not reproduced / not yet run, with our
numbers, p-values, the paper's numbers and each study's wall time. Trains nothing.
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
        "Write REPRODUCTION.md: the paper's claims (STE beats no encoding; STE beats one-hot; seq fine-tuning raises "
        "completion; col is learned with the curriculum and earlier robots wait; col from scratch fails) judged from "
        "the reports of compare_encodings, curriculum_study and scratch_vs_curriculum.")
    p.add_argument("--results-dir", default=RESULTS_DIR, help="folder holding <study>/report.json")
    p.add_argument("--out", default="REPRODUCTION.md", help="markdown file to write")
    return p


def main(argv: list[str] | None = None, out=sys.stdout) -> int:
    args = build_parser().parse_args(argv)
    text, data = reproduction_markdown(args.results_dir)
    atomic_write(Path(args.out), text)
    for claim, verdict in data["verdicts"].items():
        print(f"{verdict:>18}  {claim}", file=out)
    print(f"wrote {args.out}", file=out)
    return 0


if __name__ == "__main__":
    run_main(main)
