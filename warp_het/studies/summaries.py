"""Study summaries: the committed JSON record of each finished cell, and the index that finds them.

Each finished cell leaves `results/<world>/<study>/runs/<cell>-<key>.json` (settings, run ids,
final metrics, evaluation rows, the evaluations in other modes and of the random policy
(`also`), training curve subsampled to <= 200 points, wall time): small, committed, and enough
to rebuild a report anywhere (`--report-only`). `SummaryIndex` finds them under
`results/<world>/*/runs/` by pipeline key, so one study reuses another's runs.
"""

from __future__ import annotations

import json
import math
import os
import socket
from datetime import datetime, timezone
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from warp_het.cpus import cpu_model
from warp_het.files import atomic_write_text

if TYPE_CHECKING:
    from warp_het.studies.engine import Cell

RESULTS_DIR = "results"
"""Where results/<world>/<study>/ (report, plots, runs/) is written by default."""
SUMMARY_FORMAT = 1


CURVE_POINTS = 200


CURVE_KEYS = ("agent_steps", "cum_reward_per_1000", "task_completion_per_1000", "right_wrong_ratio")


def now() -> str:
    """The UTC time, to the second, ISO 8601."""
    return datetime.now(timezone.utc).isoformat(timespec="seconds")


def atomic_write(path: Path, text: str) -> None:
    """Writes `text` to `path` atomically (`warp_het.files`)."""
    atomic_write_text(path, text)


def clean(value):
    """JSON-safe: non-finite floats -> None, numpy scalars -> Python, tuples -> lists."""
    if isinstance(value, dict):
        return {str(k): clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [clean(v) for v in value]
    if isinstance(value, (np.floating, float)):
        return float(value) if math.isfinite(value) else None
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.bool_):
        return bool(value)
    return value


def subsample(points: list[dict], limit: int = CURVE_POINTS) -> list[dict]:
    """At most `limit` points, evenly spaced, first and last kept."""
    if len(points) <= limit:
        return points
    idx = np.unique(np.linspace(0, len(points) - 1, limit).round().astype(int))
    return [points[i] for i in idx]


def _curve_from_history(history: list[dict]) -> list[dict]:
    return subsample([{k: h.get(k) for k in CURVE_KEYS if k in h} for h in history])


def _load_curve(client, result: dict) -> list[dict]:
    path = result.get("history")
    if path and os.path.isfile(path):
        return _curve_from_history(json.loads(Path(path).read_text()))
    if client is None:
        return []
    by_step: dict[int, dict] = {}
    for key in CURVE_KEYS[1:]:
        for m in client.get_metric_history(result["run_id"], key):
            by_step.setdefault(int(m.step), {"agent_steps": float(m.step)})[key] = float(m.value)
    return subsample([by_step[s] for s in sorted(by_step)])


def _load_table(client, result: dict) -> dict:
    path = result.get("table")
    if path and os.path.isfile(path):
        return json.loads(Path(path).read_text())
    if client is None:
        return {"rows": []}
    local = client.download_artifacts(result["run_id"], f"{result.get('artifacts', '')}evaluation.json")
    return json.loads(Path(local).read_text())


def _run_wall_s(client, run_id: str) -> float | None:
    if client is None:
        return None
    info = client.get_run(run_id).info
    if info.end_time and info.start_time:
        return (info.end_time - info.start_time) / 1000.0
    return None


def earlier_training_s(client, run_id: str, since: float) -> float:
    """Seconds a stage run trained before `since` (epoch seconds): the sum of the `time_iteration_s`
    of its iterations logged earlier, i.e. by attempts a stop interrupted (work a resume redid from
    the last checkpoint included: it was spent)."""
    points = client.get_metric_history(run_id, "time_iteration_s")
    return float(sum(p.value for p in points if p.timestamp < since * 1000.0))


def make_summary(study: str, cell: Cell, results: dict[str, dict], client, pipeline_run_id: str | None,
                 experiment_id: str | None, source: str, wall_s: float | None, since: float | None = None) -> dict:
    """The committed record of one finished cell (see the module docstring). `wall_s` is this
    attempt's wall time; a resumed cell (`since`: when this attempt started, epoch seconds) adds
    the training time of its earlier, interrupted attempts (`wall_s_earlier`; their start-up and
    evaluations are not known, so not included)."""
    s = cell.settings
    adopted = {stage for stage, _ in cell.given}
    out_stages = {}
    for spec in s.plan():
        r = results[spec.name]
        table = _load_table(client, r)
        out_stages[spec.name] = {
            "run_id": r["run_id"], "steps": spec.steps, "init_from": spec.init_from, "adopted": spec.name in adopted,
            "summary": r.get("summary", {}), "final_train": r.get("final_train", {}),
            "rows": table.get("rows", []), "type_names": table.get("types"), "mode": table.get("mode", spec.name),
            "also": table.get("also", {}),
            "dt": s.arena_config(spec.name).dt,
            "curve": _load_curve(client, r), "wall_s": None if spec.name in adopted else _run_wall_s(client, r["run_id"]),
            "result": r,
        }
    if wall_s is None:
        walls = [v["wall_s"] for v in out_stages.values() if v["wall_s"] is not None and not v["adopted"]]
        wall_s = float(sum(walls)) if walls else None
    earlier = None
    if source == "resumed" and since is not None and client is not None:
        earlier = sum(earlier_training_s(client, v["run_id"], since) for v in out_stages.values() if not v["adopted"])
        wall_s = (wall_s or 0.0) + earlier
    return clean({
        "format": SUMMARY_FORMAT, "study": study, "cell": cell.name, "key": cell.key, "labels": cell.labels,
        "settings": s.to_dict(), "given": {stage: name for stage, name in cell.given},
        "pipeline_run_id": pipeline_run_id, "experiment_id": experiment_id, "source": source,
        "wall_s": wall_s, **({} if earlier is None else {"wall_s_earlier": earlier}), "host": socket.gethostname(),
        "cpu": cpu_model(), "finished_at": now(), "stages": out_stages,
    })


class SummaryIndex:
    """Finished-cell summaries under results/*/runs/, by pipeline key: the study's own (`study`)
    first, else the latest anywhere. Own first: a study that trains another's cell again (its
    checkpoint was gone) reports the rerun; the other study keeps reporting its own run."""

    def __init__(self, results_dir: Path, study: str | None = None):
        self.results_dir = Path(results_dir)
        self.study = study
        self.by_key: dict[str, tuple[Path, dict]] = {}
        self.own: dict[str, tuple[Path, dict]] = {}
        self.first: dict[str, tuple[str, str]] = {}  # key -> (finished_at, study) of its earliest summary
        for path in sorted(self.results_dir.glob("*/runs/*.json")):
            try:
                summary = json.loads(path.read_text())
            except (OSError, ValueError):
                continue
            if isinstance(summary, dict) and summary.get("format") == SUMMARY_FORMAT and "key" in summary:
                self._keep(path, summary)

    def _keep(self, path: Path, summary: dict) -> None:
        when = (summary.get("finished_at", ""), path.parent.parent.name)
        self.first[summary["key"]] = min(self.first.get(summary["key"], when), when)
        for table in [self.by_key] + ([self.own] if path.parent.parent.name == self.study else []):
            old = table.get(summary["key"])
            if old is None or old[1].get("finished_at", "") <= summary.get("finished_at", ""):
                table[summary["key"]] = (path, summary)

    def _find(self, key: str) -> tuple[Path, dict] | None:
        return self.own.get(key) or self.by_key.get(key)

    def first_elsewhere(self, key: str, study: str) -> str | None:
        """The other study that trained `key` first, when `study` trained it again (e.g. on a machine
        without that run's checkpoint); else None."""
        found = self.first.get(key)
        return found[1] if found and found[1] != study else None

    def get(self, key: str) -> dict | None:
        found = self._find(key)
        return found[1] if found else None

    def path(self, key: str) -> Path | None:
        found = self._find(key)
        return found[0] if found else None

    def add(self, path: Path, summary: dict) -> None:
        atomic_write(path, json.dumps(summary, indent=1))
        self._keep(path, summary)

