"""Does an older commit's judging code give today's verdicts? The claims' judges of each revision,
replayed on the same committed reports.

`replay(repo, revisions, results_dir)` extracts each revision's `warp_het` and `kernels` (`git
archive`) into a temporary folder and runs, in a child Python whose `PYTHONPATH` is that tree
(the child checks it imports the tree, not this checkout), that revision's
`claims.reproduction.reproduction_markdown(results_dir)`; the working tree's judges run on the same
reports here. Every outcome of every test row (status, raw p, Holm's p) and every claim's verdict
are compared, in the worlds both judge. A commit that touched `claims/` or `stats.py` for display
or refactoring alone gives no difference; one that changed a rule, a threshold or a computation
shows where.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import tempfile
from pathlib import Path

from warp_het.code_version import extract_tree, resolve_commit
from warp_het.studies.claims.reproduction import reproduction_markdown

TREE_PATHS = ("kernels", "warp_het")
JUDGED_PATHS = ("warp_het/studies/claims", "warp_het/studies/stats.py")
"""The judging code: the claims package and the statistics it calls."""

_CHILD = """
import json, sys
from pathlib import Path
tree, results, out = sys.argv[1:4]
import warp_het
assert Path(warp_het.__file__).resolve().is_relative_to(Path(tree).resolve()), warp_het.__file__
from warp_het.studies.claims.reproduction import reproduction_markdown
_, data = reproduction_markdown(results)
Path(out).write_text(json.dumps({"verdicts": data["verdicts"], "rows": data["rows"]}, default=str))
"""


def judged_by(tree: Path, results_dir: Path, out: Path) -> dict:
    """{"verdicts", "rows"} of `reproduction_markdown` as the code in `tree` computes it (a child process)."""
    env = {**os.environ, "PYTHONPATH": str(tree)}
    done = subprocess.run([sys.executable, "-c", _CHILD, str(tree), str(results_dir), str(out)], cwd=tree, env=env,
                          capture_output=True, text=True, timeout=1800)
    if done.returncode != 0:
        raise RuntimeError(f"the judges of {tree.name} did not run: {done.stderr.strip().splitlines()[-1:]}")
    return json.loads(out.read_text())


def _same_p(a, b) -> bool:
    if a is None or b is None:
        return a is None and b is None
    return a == b or (math.isfinite(a) and math.isfinite(b) and math.isclose(a, b, rel_tol=1e-12, abs_tol=0.0))


def differences(old: dict, new: dict) -> dict:
    """{"outcomes": compared, "differing": [lines], "verdicts": compared} between two judgings, over the
    worlds both hold; a row or outcome present in one only is a difference."""
    lines, outcomes, verdicts = [], 0, 0
    for world in sorted(set(old["rows"]) & set(new["rows"])):
        for claim, rows in new["rows"][world].items():
            verdicts += 1
            if old["verdicts"][world].get(claim) != new["verdicts"][world][claim]:
                lines.append(f"{world} {claim}: verdict {old['verdicts'][world].get(claim)!r} -> "
                             f"{new['verdicts'][world][claim]!r}")
            before = {r["id"]: r for r in old["rows"][world].get(claim, [])}
            for row in rows:
                was = before.pop(row["id"], None)
                if was is None:
                    lines.append(f"{world} {row['id']}: new row")
                    continue
                if len(was["outcomes"]) != len(row["outcomes"]):
                    lines.append(f"{world} {row['id']}: {len(was['outcomes'])} -> {len(row['outcomes'])} outcomes")
                for a, b in zip(was["outcomes"], row["outcomes"]):
                    outcomes += 1
                    if a["setup"] != b["setup"] or a["status"] != b["status"] or not _same_p(a["p"], b["p"]) \
                            or not _same_p(a["p_adj"], b["p_adj"]):
                        lines.append(f"{world} {row['id']} {b['setup']}: {a['status']} p {a['p']} (Holm {a['p_adj']}) "
                                     f"-> {b['status']} p {b['p']} (Holm {b['p_adj']})")
            lines += [f"{world} {rule}: row gone" for rule in before]
    return {"outcomes": outcomes, "differing": lines, "verdicts": verdicts}


def replay(repo: Path, revisions: list[str], results_dir: Path, progress=None) -> list[dict]:
    """One {"revision", "commit", "outcomes", "verdicts", "differing"} per revision: its judges against
    the working tree's on the reports under `results_dir`. ValueError naming an unknown revision."""
    commits = [(rev, resolve_commit(repo, rev)) for rev in revisions]
    _, today = reproduction_markdown(results_dir)
    today = {"verdicts": today["verdicts"], "rows": today["rows"]}
    out = []
    with tempfile.TemporaryDirectory(prefix="judging-replay-") as work:
        for rev, commit in commits:
            if progress:
                progress(f"judging_replay: {rev} ({commit[:12]})")
            tree = extract_tree(repo, commit, Path(work) / commit[:12], TREE_PATHS)
            try:
                found = differences(judged_by(tree, Path(results_dir).resolve(), Path(work) / f"{commit[:12]}.json"),
                                    today)
            except RuntimeError as error:  # an old tree that cannot read today's reports: a finding, not a crash
                found = {"outcomes": 0, "verdicts": 0, "differing": [str(error)]}
            out.append({"revision": rev, "commit": commit, **found})
    return out


def judging_commits(repo: Path, since: str, until: str = "HEAD") -> list[str]:
    """The commits after `since` up to `until` that touched the judging code (`JUDGED_PATHS`), oldest first."""
    done = subprocess.run(["git", "-C", str(repo), "log", "--reverse", "--format=%h", f"{since}..{until}", "--",
                           *JUDGED_PATHS], capture_output=True, text=True, timeout=60)
    if done.returncode != 0:
        raise ValueError(f"git log {since}..{until} failed in {repo}: {done.stderr.strip()}")
    return done.stdout.split()
