"""Simulator throughput benchmark: `python -m warp_het.bench sim`.

Random actions, 3-type het (Table I), the default sensor (16 sphere-cast rays over 360
degrees). For each arena count it measures agent-steps/s (robots x steps per second) in one
process and in two processes (the arenas split between them, started together behind a
barrier; the figure is all agent-steps over the slower process's wall time). Each figure is the
median of `--repeats` runs. The table is printed; `--write` also logs it (`warp_het.bench.summary`).
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import statistics
import sys
import time

import numpy as np

from warp_het import faults
from warp_het.bench.common import bench_parser, busy_note, load_note, publish
from warp_het.sim.config import SENSORS

DEFAULT_ARENAS = (1, 64, 1024, 4096)
def _make_batch(arena_count: int, first_arena: int, seed: int, sensor: str = "rays"):
    from warp_het.sim import presets
    from warp_het.sim.arena import ArenaBatch

    batch = ArenaBatch(presets.three_type(mode="het", sensor=sensor), arena_count, seed=seed, first_arena=first_arena)
    batch.reset()
    return batch


def _timed_steps(batch, steps: int, seed: int) -> float:
    """Wall time of `steps` steps with pre-drawn random actions (drawing is not timed)."""
    rng = np.random.default_rng(seed)
    actions = [rng.integers(0, 3, batch.rows, dtype=np.int32) for _ in range(16)]
    for i in range(3):  # warm-up
        batch.step(actions[i])
    start = time.perf_counter()
    for i in range(steps):
        batch.step(actions[i % len(actions)])
    return time.perf_counter() - start


def _steps_for(arena_count: int, budget: float) -> int:
    """Steps per timed run: about `budget` agent-steps, at least 20 and at most 2000 steps."""
    return int(min(2000, max(20, budget / (12 * arena_count))))


def _worker(arena_count, first_arena, steps, seed, barrier, results, index, sensor):
    try:
        batch = _make_batch(arena_count, first_arena, seed, sensor)
        barrier.wait()
        results[index] = _timed_steps(batch, steps, seed + index)
    except BaseException:  # report the failure as a negative time; the parent raises
        results[index] = -1.0
        raise


def run_one_process(arena_count: int, repeats: int, budget: float, seed: int = 0, sensor: str = "rays") -> float:
    batch = _make_batch(arena_count, 0, seed, sensor)
    steps = _steps_for(arena_count, budget)
    times = [_timed_steps(batch, steps, seed + r) for r in range(repeats)]
    return batch.rows * steps / statistics.median(times)


def run_two_processes(arena_count: int, repeats: int, budget: float, seed: int = 0, sensor: str = "rays") -> float:
    """Two spawned processes with arena_count // 2 and the rest; None-safe for 1 arena."""
    halves = (arena_count // 2, arena_count - arena_count // 2)
    steps = _steps_for(max(halves), budget)
    ctx = mp.get_context("spawn")
    rates = []
    for r in range(repeats):
        barrier = ctx.Barrier(2)
        results = ctx.Array("d", 2)
        procs = [ctx.Process(target=_worker, args=(halves[i], i * halves[0], steps, seed + r, barrier, results, i, sensor),
                             daemon=True) for i in range(2)]
        for p in procs:
            p.start()
        for p in procs:
            p.join(timeout=600)
            if p.is_alive():
                p.kill()
                raise RuntimeError("benchmark worker hung for 600 s")
        if any(p.exitcode != 0 for p in procs) or min(results) <= 0:
            raise RuntimeError(f"benchmark worker failed (exit codes {[p.exitcode for p in procs]})")
        rates.append(12 * arena_count * steps / max(results))
    return statistics.median(rates)


def kernel_profile(arena_count: int, steps: int = 50, seed: int = 0, sensor: str = "rays") -> dict[str, float]:
    """Mean milliseconds per step of each kernel (synchronised timing around every launch)."""
    import warp as wp

    batch = _make_batch(arena_count, 0, seed, sensor)
    totals: dict[str, float] = {}
    original = wp.launch

    def timed_launch(kernel, *args, **kwargs):
        start = time.perf_counter()
        original(kernel, *args, **kwargs)
        wp.synchronize()
        name = kernel.key.split(".")[-1].split("__")[-1]
        totals[name] = totals.get(name, 0.0) + time.perf_counter() - start

    _timed_steps(batch, 3, seed)
    wp.launch = timed_launch
    try:
        _timed_steps(batch, steps, seed)
    finally:
        wp.launch = original
    # Episodes do not end inside this window (episode length 1000), so spawns are not counted.
    return {name: 1e3 * total / steps for name, total in sorted(totals.items(), key=lambda kv: -kv[1])}


def format_table(rows: list[dict]) -> str:
    lines = ["| arenas | agents | 1 process (agent-steps/s) | 2 processes (agent-steps/s) | 2-process speed-up |",
             "| ---: | ---: | ---: | ---: | ---: |"]
    for row in rows:
        two = row["two"]
        two_s = f"{two:,.0f}" if two is not None else "n/a (1 arena)"
        speedup = f"{two / row['one']:.2f}x" if two is not None else "—"
        lines.append(f"| {row['arenas']} | {12 * row['arenas']} | {row['one']:,.0f} | {two_s} | {speedup} |")
    return "\n".join(lines)


def headline(rows: list[dict], sensor: str, repeats: int) -> dict:
    """The record's headline: one and two processes at 1024 arenas (else the largest count measured)."""
    row = next((r for r in rows if r["arenas"] == 1024), rows[-1])
    figure = (f"{row['one']:,.0f} / {row['two']:,.0f} agent-steps/s (1 / 2 processes, {row['arenas']} arenas)"
              if row["two"] is not None else f"{row['one']:,.0f} agent-steps/s (1 process, {row['arenas']} arenas)")
    return {"setting": "grid sensor" if sensor == "grid" else "16 rays", "dtype": None, "figure": figure,
            "runs": repeats}


def _positive_ints(text: str) -> tuple[int, ...]:
    try:
        values = tuple(int(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated positive integers, got {text!r}")
    if not values or min(values) < 1:
        raise argparse.ArgumentTypeError(f"expected comma-separated positive integers, got {text!r}")
    return values


def build_parser() -> argparse.ArgumentParser:
    parser = bench_parser("sim", "Simulator throughput (random actions, 3-type het, 16 rays or --sensor grid): "
                          "agent-steps/s for several arena counts in one and two processes.")
    parser.add_argument("--arenas", type=_positive_ints, default=DEFAULT_ARENAS,
                        help="comma-separated arena counts")
    parser.add_argument("--repeats", type=int, default=5, help="timed runs per figure; the median is reported")
    parser.add_argument("--budget", type=float, default=600_000,
                        help="agent-steps per timed run, bounded to 20..2000 steps")
    parser.add_argument("--sensor", default="rays", choices=SENSORS,
                        help="the robots' sensor: 16 sphere-cast rays, or the 40x40 grid of Table II's 8,010 inputs")
    parser.add_argument("--no-two", action="store_true", help="skip the two-process measurement")
    parser.add_argument("--profile", type=int, default=1024, metavar="ARENAS",
                        help="also print the per-kernel time split at this arena count (0: skip)")
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    args = build_parser().parse_args(argv)
    if args.repeats < 1:
        build_parser().error(f"--repeats must be >= 1, got {args.repeats}")
    _make_batch(1, 0, 0, args.sensor).step(np.zeros(12, np.int32))  # compile or load the kernels once, untimed
    faults.hold("bench", 0)  # test hook (warp_het.faults); nothing happens unless asked for
    load_start = os.getloadavg()[0]
    rows = []
    try:
        from tqdm import tqdm
    except ImportError:  # pragma: no cover
        tqdm = None
    arena_counts = tqdm(args.arenas, desc="arena counts", file=sys.stderr) if tqdm else args.arenas
    for arenas in arena_counts:
        one = run_one_process(arenas, args.repeats, args.budget, sensor=args.sensor)
        two = None if (args.no_two or arenas < 2) else run_two_processes(arenas, args.repeats, args.budget,
                                                                             sensor=args.sensor)
        rows.append({"arenas": arenas, "one": one, "two": two})
    table = format_table(rows)
    body = table
    if args.profile:
        prof = kernel_profile(args.profile, sensor=args.sensor)
        total = sum(prof.values())
        split = ", ".join(f"{name} {ms:.2f} ms ({100 * ms / total:.0f}%)" for name, ms in prof.items())
        body += f"\n\nPer-step kernel time at {args.profile} arenas, one process: {total:.1f} ms = {split}."
    load = load_note(load_start, os.getloadavg()[0])
    body += f"\n\nMedian of {args.repeats} runs per figure. {load}"
    title = "Simulator throughput" + (" (grid sensor, 8,010 inputs)" if args.sensor == "grid" else "")
    publish(args, "sim", argv, title, body, {**headline(rows, args.sensor, args.repeats), "note": busy_note(load_start)},
            load)
    return 0
