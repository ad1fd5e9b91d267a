"""Study summaries: the committed JSON record of each finished cell, and the index that finds them.

Each finished cell leaves `results/<world>/<study>/runs/<cell>-<key>.json` (settings, run ids,
final metrics, evaluation rows, the evaluations in other modes and of the random policy
(`also`), training curve subsampled to <= 200 points, wall time): small, committed, and enough
to rebuild a report anywhere (`--report-only`). `SummaryIndex` finds them under
`results/<world>/*/runs/` by pipeline key, so one study reuses another's runs.

Each summary records where and by what code it was trained (`provenance`: CPU model and flags, the
matmul dtype, the learner's torch threads, library versions, the commit, tree state and code hash),
since wall times and bfloat16 rounding depend on it;
`provenance(summary)` also says what can honestly be told of older summaries that lack it.
"""

from __future__ import annotations

import json
import math
import os
import socket
from collections import Counter
from datetime import datetime, timezone
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from warp_het import code_version
from warp_het.cpus import cpu_model
from warp_het.files import atomic_write_text

if TYPE_CHECKING:
    from warp_het.curriculum.settings import PipelineSettings
    from warp_het.studies.cell import Cell

RESULTS_DIR = "results"
"""Where results/<world>/<study>/ (report, plots, runs/) is written by default."""
REPLICATION = "replication"
"""The folder, under the results dir, of the default world's registered replication (seeds 7–13,
`claims.rules.REPLICATION_SEEDS`; run with `--results-dir results/replication`): its <world>/<study>/
folders lie beside the original's, so its reports never overwrite theirs and no study of the
original reuses its runs."""


SUMMARY_FORMAT = 1


CURVE_POINTS = 200


CURVE_KEYS = ("agent_steps", "cum_reward_per_1000", "task_completion_per_1000", "right_wrong_ratio")


def now() -> str:
    """The UTC time, to the second, ISO 8601."""
    return datetime.now(timezone.utc).isoformat(timespec="seconds")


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
    evaluations are not known, so not included). `provenance` is this process's (`run_provenance`),
    the one that ran the learner."""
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
        "provenance": run_provenance(s), "finished_at": now(), "stages": out_stages,
    })


FLOAT32_PEAK_RATE = {"default": 92_522.0, "paper_scale": 4_670.0}
"""The fastest training measured with float32 matmuls, per world, in agent-steps (decisions) per
second, on a CPU without AMX or AVX512-BF16 (no float32 training was measured on an AMX CPU).
Where the values come from, both records of benchmarks/log.jsonl: default, the fastest row (process
x2 sync) of `python -m warp_het.bench train`; paper_scale, the seconds per iteration (98,304
decisions each) of a 3-type STE het curriculum run, faster than the short windows of `python -m
warp_het.bench train --world paper_scale` on the same CPU. bfloat16 on an AMX CPU trained both
worlds well above these rates (the same log)."""
AMX_MARGIN = 1.3
"""How far above `FLOAT32_PEAK_RATE` a run's throughput must be for it to count as bfloat16 on
bfloat16 matrix hardware: room for load, the type count and a float32 machine faster than the
one measured."""
NO_BF16_CPUS = {"AMD EPYC": 'benchmarks/log.jsonl, "This machine against the AMX Xeon — 2026-12-17": AVX2, '
                            'no AMX or AVX512-BF16'}
"""CPU model strings (`cpu_model`) measured without bfloat16 matrix instructions, and the record
of benchmarks/log.jsonl that says so."""


def run_provenance(settings: PipelineSettings) -> dict:
    """Where a run is trained, read in the process that runs its learner: the CPU model, the torch
    dtype of the policy's matmuls (the settings' `PolicyConfig` as the pipeline builds it, resolved
    on this machine by `PolicyConfig.resolved_dtype`, as the learner does), the learner's torch
    threads (`AlgorithmConfig.learner_threads`: fixed for the run; summaries before 2026-12-19 hold
    `torch_threads` instead, the most an update could take while the count followed the load), torch
    and warp versions."""
    from warp_het.curriculum.settings import algorithm_config

    config = algorithm_config(settings, settings.plan()[0].name).validate()
    policy = config.training.policy
    return {"cpu": cpu_model(), "dtype": str(policy.resolved_dtype()).removeprefix("torch."),
            "compute_dtype": policy.compute_dtype, "learner_threads": config.learner_threads(),
            **code_version.record()}


def _slowest_stage_rate(summary: dict) -> tuple[float, str] | None:
    """(agent-steps/s, stage) of the slowest stage the summary trained itself: the agent-steps it
    trained (its curve's last point, else its budget) over the stage run's wall time (start-up and
    evaluation included, so below its training rate); None without a trained stage's wall time."""
    rates = []
    for name, stage in summary.get("stages", {}).items():
        if stage.get("adopted") or not stage.get("wall_s"):
            continue
        steps = max([stage.get("steps") or 0] + [p.get("agent_steps") or 0 for p in stage.get("curve", [])[-1:]])
        rates.append((steps / stage["wall_s"], name))
    return min(rates) if rates else None


_RECORDED_BY = {
    "resumed": "recorded by the run's last attempt (resumed after a stop)",
    "store": "recorded by the process that found the run finished in the MLflow store (the machine that trained "
             "it, unless the store is shared between machines)"}


def provenance(summary: dict) -> dict:
    """{"cpu", "dtype", "source", "why"} of a summary: where it was trained, as far as it can be told.

    - "recorded": the summary's `provenance` (`run_provenance`).
    - "inferred" for summaries without it, where the evidence supports it: the dtype its settings fix
      (`compute_dtype` not "auto"); float32 where a recorded CPU model is in `NO_BF16_CPUS` ("auto"
      picks float32 there); AMX bfloat16 where the slowest stage it trained ran faster than
      `AMX_MARGIN` x the fastest float32 rate measured in its world (`FLOAT32_PEAK_RATE`): no
      float32 machine measured trains that fast, and a stage's steps over its wall time
      (evaluation included) is below its training rate.
    - "unknown" otherwise: slower runs (a bfloat16 run on shared cores can be as slow as float32),
      resumed runs (their attempts may have run on different CPUs), worlds without a float32
      measurement, a recorded float32-only CPU that ran faster than float32 allows.
    """
    recorded = summary.get("provenance")
    if recorded:
        return {"cpu": recorded.get("cpu"), "dtype": recorded.get("dtype"), "source": "recorded",
                "why": _RECORDED_BY.get(summary.get("source"), "recorded by the process that trained it")}
    cpu, world = summary.get("cpu"), summary.get("settings", {}).get("world", "default")
    fixed = summary.get("settings", {}).get("training", {}).get("compute_dtype", "auto")
    if fixed != "auto":
        return {"cpu": cpu, "dtype": fixed, "source": "inferred",
                "why": f"inferred: {fixed} (its settings fix compute_dtype={fixed!r})"}
    found = _slowest_stage_rate(summary)
    peak = FLOAT32_PEAK_RATE.get(world)
    fast = found is not None and peak is not None and found[0] > AMX_MARGIN * peak
    rate = "" if found is None else f"its {found[1]} stage ran {found[0]:,.0f} agent-steps/s (steps / stage wall time)"
    limit = "" if peak is None else (f"{AMX_MARGIN} x {peak:,.0f}, the fastest float32 rate measured in the {world} "
                                     f"world (BENCHMARKS.md)")
    if cpu in NO_BF16_CPUS:
        if fast:
            return {"cpu": cpu, "dtype": None, "source": "unknown",
                    "why": f"unknown: the recorded CPU {cpu!r} has no AMX ({NO_BF16_CPUS[cpu]}), yet {rate}, above {limit}"}
        return {"cpu": cpu, "dtype": "float32", "source": "inferred",
                "why": f"inferred: float32 (recorded CPU has no AMX: {cpu!r}, {NO_BF16_CPUS[cpu]}; compute_dtype 'auto')"}
    if summary.get("source") == "resumed":
        return {"cpu": cpu, "dtype": None, "source": "unknown",
                "why": "unknown: resumed after a stop, so its attempts may have run on different CPUs"}
    if peak is None:
        return {"cpu": cpu, "dtype": None, "source": "unknown", "why": f"unknown: no float32 rate measured in the {world} world"}
    if found is None:
        return {"cpu": cpu, "dtype": None, "source": "unknown", "why": "unknown: no stage wall time to judge by"}
    if fast:
        return {"cpu": cpu, "dtype": "bfloat16", "source": "inferred",
                "why": f"inferred: AMX bfloat16 (from its iteration times: {rate}, above {limit})"}
    return {"cpu": cpu, "dtype": None, "source": "unknown",
            "why": f"unknown: {rate}, not above {limit} (bfloat16 on shared cores can run this slowly)"}


def code_of(summary: dict) -> dict:
    """{"commit", "dirty", "code_hash"} of the code that trained a summary's run (`run_provenance`);
    None values for summaries written before 2026-12-25, which did not record it."""
    recorded = summary.get("provenance") or {}
    return {name: recorded.get(name) for name in ("commit", "dirty", "code_hash")}


def describe_provenance(cpu: str | None, dtype: str | None, source: str) -> str:
    """One readable phrase, e.g. "AMD EPYC, float32" or "CPU not recorded, bfloat16 (inferred)"."""
    return f"{cpu or 'CPU not recorded'}, {dtype or 'dtype unknown'}" + (" (inferred)" if source == "inferred" else "")


def mixed_code(report: dict, cell_names: list[str]) -> str | None:
    """A short note when the available cells named were trained by different code (`code_hash` of
    `code_of`), e.g. "arms mix code: c53147ba6ee7719c (af19f18) 10, 14b4cc1717fc1e3d (83233ca, dirty) 4";
    None when they agree or none recorded it. A cell without a recorded hash is a value of its own
    ("not recorded") once some cell has one."""
    found = [report["cells"][name].get("code") or {} for name in cell_names if report["cells"][name].get("available")]
    hashes = Counter((c.get("code_hash"), c.get("commit"), c.get("dirty")) for c in found)
    if len({h for h, _, _ in hashes}) <= 1:
        return None

    def label(code_hash, commit, dirty) -> str:
        if code_hash is None:
            return "not recorded"
        return f"{code_hash} ({(commit or 'commit unknown')[:7]}{', dirty' if dirty else ''})"

    parts = sorted(hashes.items(), key=lambda kv: (-kv[1], str(kv[0])))
    return "arms mix code: " + ", ".join(f"{label(*key)} {n}" for key, n in parts)


def mixed_provenance(report: dict, cell_names: list[str]) -> str | None:
    """A short note when the available cells named (of a study's report.json `cells`) were trained
    on different CPUs or with different matmul dtypes (unknown is a value of its own), e.g. "arms mix
    dtypes: bfloat16 (inferred) 10, float32 4", and when they were trained by different code
    (`mixed_code`), the two notes joined by "; "; None when they agree. A cell of a report written
    before provenance was recorded counts as unknown."""
    notes = [n for n in (_mixed_machines(report, cell_names), mixed_code(report, cell_names)) if n]
    return "; ".join(notes) or None


def _mixed_machines(report: dict, cell_names: list[str]) -> str | None:
    unknown = {"cpu": None, "dtype": None, "source": "unknown"}
    found = [report["cells"][name].get("provenance") or unknown for name in cell_names
             if report["cells"][name].get("available")]
    cpus, dtypes = {p["cpu"] for p in found}, {p["dtype"] for p in found}
    if len(cpus) <= 1 and len(dtypes) <= 1:
        return None
    groups: dict[tuple, set[str]] = {}
    counts = Counter((p["cpu"], p["dtype"]) for p in found)
    for p in found:
        groups.setdefault((p["cpu"], p["dtype"]), set()).add(p["source"])

    def label(cpu, dtype) -> str:
        text = (dtype or "unknown") + (" (inferred)" if dtype and "inferred" in groups[cpu, dtype] else "")
        return text + (f" on {cpu or 'an unrecorded CPU'}" if len(cpus) > 1 else "")

    what = " and ".join(w for w, many in (("CPUs", len(cpus) > 1), ("dtypes", len(dtypes) > 1)) if many)
    parts = sorted(counts.items(), key=lambda kv: (-kv[1], str(kv[0])))
    known = len(cpus - {None}) > 1 or len(dtypes - {None}) > 1
    head = f"arms mix {what}" if known else f"{what} not known for every run (they may or may not differ)"
    return f"{head}: " + ", ".join(f"{label(*value)} {n}" for value, n in parts)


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
        atomic_write_text(path, json.dumps(summary, indent=1))
        self._keep(path, summary)



def load_report(results_dir: Path, world: str, study: str) -> dict | None:
    """results/<world>/<study>/report.json, or None where there is none (or it does not parse)."""
    path = Path(results_dir) / world / study / "report.json"
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None
