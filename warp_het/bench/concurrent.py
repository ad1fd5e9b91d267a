"""Two jobs on one machine: N default curricula at once against one alone.

`python -m warp_het.bench concurrent` runs the curriculum CLI (default settings: 3-type, STE,
512 arenas on 2 process runners; budgets from --steps) once alone, then N copies at the same
time, each in its own temporary directory and MLflow store, and compares agent-steps per
second. Throughput is read from the runs' own checkpoint histories (every training iteration
records its agent-steps and wall-clock time): alone, the agent-steps trained between the first
and last iteration over that span; together, the agent-steps all jobs trained inside the window
where every job was training, over that window. Repeated --repeats times; medians reported. The
table is printed; `--write` also logs it (`warp_het.bench.summary`).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from warp_het.bench.common import ROOT, bench_parser, busy_note, default_dtype, machine_load, publish

DEFAULT_STEPS = "het=4M,seq=2M,col=2M"
"""The default curriculum's stages and budgets."""


def _history(workdir: Path) -> list[dict]:
    """Every training iteration of the job in `workdir` (all stages), in time order."""
    entries = []
    for history in workdir.glob("mlruns/checkpoints/*/*/set-*/history.json"):
        if (history.parent / "evaluation.json").exists():  # the stage's final set
            previous = 0
            for entry in json.loads(history.read_text()):
                steps = int(entry["agent_steps"])
                entries.append({"wall_time": float(entry["wall_time"]), "steps": steps - previous,
                                "seconds": float(entry.get("time_iteration_s", 0.0))})
                previous = steps
    return sorted(entries, key=lambda e: e["wall_time"])


def run_jobs(count: int, stage_args: list[str], extra_env: dict[str, str] | None = None) -> dict:
    """Starts `count` curricula at once; returns their histories and wall times."""
    env = {**os.environ, "PYTHONPATH": str(ROOT), **(extra_env or {})}
    env.pop("MLFLOW_TRACKING_URI", None)
    with tempfile.TemporaryDirectory(prefix="warp_het_concurrent_") as tmp:
        dirs = [Path(tmp) / f"job{i}" for i in range(count)]
        procs = []
        t0 = time.monotonic()
        for workdir in dirs:
            workdir.mkdir()
            procs.append(subprocess.Popen(
                [sys.executable, "-m", "pipelines.curriculum", "--no-progress", *stage_args], cwd=workdir, env=env,
                stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True))
        errors = []
        for proc in procs:
            _, err = proc.communicate()
            if proc.returncode != 0:
                errors.append(f"exit {proc.returncode}: {err[-2000:]}")
        wall = time.monotonic() - t0
        if errors:
            raise RuntimeError("a curriculum job failed:\n" + "\n".join(errors))
        return {"histories": [_history(d) for d in dirs], "wall_s": wall}


def combined_rate(histories: list[list[dict]]) -> float:
    """Agent-steps per second of all jobs together while every one of them was training."""
    # An iteration ending at wall_time took `seconds`: it covers [wall_time - seconds, wall_time].
    start = max(h[0]["wall_time"] - h[0]["seconds"] for h in histories)
    end = min(h[-1]["wall_time"] for h in histories)
    if end <= start:
        raise RuntimeError("the jobs did not train at the same time")
    steps = 0.0
    for history in histories:
        for entry in history:
            lo, hi = entry["wall_time"] - entry["seconds"], entry["wall_time"]
            overlap = max(0.0, min(hi, end) - max(lo, start))
            if entry["seconds"] > 0:
                steps += entry["steps"] * overlap / entry["seconds"]
    return steps / (end - start)


def headline(one: float, many: float, jobs: int, steps: str, repeats: int) -> dict:
    """The record's headline: all jobs' agent-steps/s together and against one alone."""
    setting = ", ".join(([f"{jobs} jobs"] if jobs != 2 else []) + ([f"steps {steps}"] if steps != DEFAULT_STEPS else []))
    return {"setting": setting, "dtype": default_dtype(), "runs": repeats,
            "figure": f"{many:,.0f} agent-steps/s for {jobs} jobs together, {100 * many / one:.0f}% of one alone "
                      f"({one:,.0f})"}


def build_parser() -> argparse.ArgumentParser:
    parser = bench_parser("concurrent", "Throughput of N default curricula running at once on this machine against one "
                          "alone.")
    parser.add_argument("--jobs", type=int, default=2, help="curricula run at the same time")
    parser.add_argument("--steps", default=DEFAULT_STEPS,
                        help="stage budgets passed to each curriculum (the default curriculum's stages and settings)")
    parser.add_argument("--repeats", type=int, default=3, help="alone + together measurements; medians reported")
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.jobs < 2 or args.repeats < 1:
        parser.error(f"--jobs must be >= 2 and --repeats >= 1, got {args.jobs}, {args.repeats}")
    stage_args = []
    for item in args.steps.split(","):
        if "=" not in item:
            parser.error(f"--steps expects STAGE=N,..., got {args.steps!r}")
        stage_args += ["--steps", item.strip()]
    stage_args += ["--stages", ",".join(item.split("=")[0].strip() for item in args.steps.split(","))]
    load_start, busy = machine_load(), os.getloadavg()[0]
    alone, together, walls = [], [], []
    for repeat in range(args.repeats):
        solo = run_jobs(1, stage_args)
        alone.append(combined_rate(solo["histories"]))
        both = run_jobs(args.jobs, stage_args)
        together.append(combined_rate(both["histories"]))
        walls.append((solo["wall_s"], both["wall_s"]))
        print(f"  repeat {repeat + 1}: alone {alone[-1]:,.0f}, {args.jobs} together {together[-1]:,.0f} "
              f"agent-steps/s (wall {walls[-1][0]:.0f} s / {walls[-1][1]:.0f} s)", file=sys.stderr, flush=True)
    one, many = statistics.median(alone), statistics.median(together)
    load = f"Machine load at start / end: {load_start} / {machine_load()}"
    body = ("| jobs at once | agent-steps/s (all jobs) | per job | vs one alone | wall time of the jobs |\n"
            "| ---: | ---: | ---: | ---: | ---: |\n"
            f"| 1 | {one:,.0f} | {one:,.0f} | 100% | {statistics.median(w[0] for w in walls):.0f} s |\n"
            f"| {args.jobs} | {many:,.0f} | {many / args.jobs:,.0f} | {100 * many / one:.0f}% | "
            f"{statistics.median(w[1] for w in walls):.0f} s |\n\n"
            f"Each job: `python -m pipelines.curriculum {' '.join(stage_args)}` (default settings otherwise: "
            f"3-type, STE, 512 arenas on 2 process runners), in its own directory and MLflow store. agent-steps/s: "
            f"training iterations only, alone over the job's span, together inside the window where all jobs "
            f"trained; median of {args.repeats} repeats (each: one alone, then {args.jobs} at once). Per repeat "
            f"(alone / together): {', '.join(f'{a:,.0f} / {t:,.0f}' for a, t in zip(alone, together))}. "
            f"{load}.")
    publish(args, "concurrent", argv, f"{args.jobs} training jobs at once", body,
            {**headline(one, many, args.jobs, args.steps, args.repeats), "note": busy_note(busy)}, load)
    return 0
