"""`python -m pipelines.judging_replay`: replay older commits' claim judges on today's committed reports.

Each revision's `warp_het/studies/claims` and `stats.py` judge the same `results/<world>/*/report.json`
as the working tree's do (`warp_het.studies.judging_replay`); the table says, per revision, how
many test outcomes and verdicts were compared and which differ. `--since REV` takes every commit
after REV that touched the judging code. Trains nothing.
"""

from __future__ import annotations

import sys
from pathlib import Path

from warp_het import options
from warp_het.cli import run_main
from warp_het.studies.summaries import RESULTS_DIR

# torch, Warp and MLflow load inside the functions, after `run_main` has set the process up (warp_het.cli).


def build_parser():
    from warp_het.studies.judging_replay import JUDGED_PATHS

    p = options.new_parser("pipelines.judging_replay", __doc__.splitlines()[0].split(": ", 1)[1])
    p.add_argument("revisions", nargs="*", metavar="REV", help="revisions whose judges are replayed")
    p.add_argument("--since", default=None, metavar="REV",
                   help=f"also every commit after REV that touched {', '.join(JUDGED_PATHS)}, oldest first")
    p.add_argument("--results-dir", default=RESULTS_DIR, help="folder holding <world>/<study>/report.json")
    return p


def main(argv: list[str] | None = None, out=sys.stdout) -> int:
    from warp_het.studies.judging_replay import judging_commits, replay

    parser = build_parser()
    args = parser.parse_args(argv)
    repo = Path(__file__).resolve().parents[1]
    revisions = options.parse_or_exit(parser, lambda: list(args.revisions) + (
        judging_commits(repo, args.since) if args.since else []))
    if not revisions:
        parser.error("give a REV or --since REV")
    progress = lambda line: print(line, file=sys.stderr, flush=True)  # noqa: E731
    found = options.parse_or_exit(parser, lambda: replay(repo, revisions, Path(args.results_dir), progress))
    print("| revision | commit | outcomes compared | verdicts compared | differing |", file=out)
    print("| --- | --- | ---: | ---: | ---: |", file=out)
    for r in found:
        print(f"| {r['revision']} | {r['commit'][:12]} | {r['outcomes']} | {r['verdicts']} | {len(r['differing'])} |",
              file=out)
    for r in found:
        for line in r["differing"]:
            print(f"- {r['revision']}: {line}", file=out)
    print(f"revisions whose judging differs: {sum(1 for r in found if r['differing'])} of {len(found)}", file=out)
    return 0


if __name__ == "__main__":
    run_main(main)
