"""`python -m pipelines.reproduction`: REPRODUCTION.md from the studies' results/<study>/report.json.

Every claim of the paper marked reproduced / partly / not reproduced / not yet run, with our
numbers, p-values, the paper's numbers and each study's wall time. Trains nothing.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from warp_het.studies.paper import reproduction_markdown
from warp_het.studies.engine import atomic_write


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m pipelines.reproduction",
        description="Write REPRODUCTION.md: the paper's claims (STE beats no encoding; STE beats one-hot; seq "
                    "fine-tuning raises completion; col is learned with the curriculum and earlier robots wait; col "
                    "from scratch fails) judged from the reports of compare_encodings, curriculum_study and "
                    "scratch_vs_curriculum.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--results-dir", default="results", help="folder holding <study>/report.json")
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
    from warp_het.cli import run_main

    run_main(main)
