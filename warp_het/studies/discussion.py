"""results/discussion.md: hand-written prose whose numbers are references into the study reports.

`render_discussion(text, results_dir)` replaces each `{{world:study:path|format}}` by the value at
`path` (dots; list indices as numbers) of results/<world>/<study>/report.json, e.g.
`{{default:compare_encodings:groups.2/ste.mean|.1f}}` (formats: a Python spec, `p` for a p-value,
`M` for agent-steps in millions), so no number in the discussion is typed by hand.
"""

from __future__ import annotations

import re
from pathlib import Path

from warp_het.studies.reports.markdown import fmt, fmt_p, fmt_steps
from warp_het.studies.summaries import load_report


_REFERENCE = re.compile(r"\{\{\s*([a-z0-9_]+):([a-z_]+):([^|}]+?)\s*(?:\|\s*([^}]+?)\s*)?\}\}")


def _lookup(report: dict, path: str):
    value = report
    for part in path.split("."):
        if isinstance(value, list):
            value = value[int(part)]
        else:
            value = value[part]
    return value


def render_discussion(text: str, results_dir: Path) -> str:
    """`text` with every {{world:study:path|format}} replaced by the value in
    results/<world>/<study>/report.json (format: a Python spec such as .1f, `p` for a p-value,
    `M` for agent-steps in millions); a reference that does not resolve becomes "n/a" and is
    listed in a last line (a study not finished yet, or a typo)."""
    cache: dict[tuple[str, str], dict | None] = {}
    missing: list[str] = []

    def value(match: re.Match) -> str:
        world, study, path, spec = match.groups()
        if (world, study) not in cache:
            cache[world, study] = load_report(results_dir, world, study)
        report = cache[world, study]
        try:
            found = _lookup(report, path) if report is not None else None
        except (KeyError, IndexError, ValueError, TypeError):
            found = None
        if not isinstance(found, (int, float)) or isinstance(found, bool):
            if found is None:
                missing.append(f"`{world}:{study}:{path}`")
                return "n/a"
            return str(found)
        if spec == "p":
            return fmt_p(float(found))
        if spec == "M":
            return fmt_steps(float(found))
        return fmt(float(found), spec or ".1f")

    out = _REFERENCE.sub(value, text)
    if missing:
        out = out.rstrip() + f"\n\n*Not (yet) in the reports: {', '.join(dict.fromkeys(missing))}.*\n"
    return out
