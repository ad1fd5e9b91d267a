"""Learning per agent-step and per second for sampling modes and matmul dtypes:
`python -m warp_het.bench learning`.

Each mode trains het from scratch (default PPO settings, Table I preset) for `--steps`
agent-steps per seed, records the training curve (cumulative reward per arena per 1000 steps
of each rollout, against agent-steps and wall time) and evaluates the final policy (1000 steps,
64 fresh arenas). Modes are `sync` or `async` (`env_runners(async_sampling=...)`), a runner
count and a matmul dtype, written `sync:2:bfloat16`. The figures per agent-step do not depend
on the machine's load (every mode is deterministic for its seed); the ones per second do. The
table is printed; `--write` also logs it (`warp_het.bench.summary`).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from pathlib import Path

from warp_het.bench.common import bench_parser, busy_note, default_dtype, machine_load, publish

DEFAULT_MODES = "sync:2:float32,sync:2:bfloat16,async:1:bfloat16"


def _mode(text: str) -> tuple[str, int, str]:
    sampling, _, rest = text.partition(":")
    runners, _, dtype = rest.partition(":")
    if sampling not in ("sync", "async") or not runners.isdigit() or int(runners) < 1 or \
            dtype not in ("float32", "bfloat16", "auto"):
        raise argparse.ArgumentTypeError(
            f"mode must be sync|async:RUNNERS:float32|bfloat16|auto, e.g. async:1:bfloat16, got {text!r}")
    return sampling, int(runners), dtype


def run_mode(types: int, steps: int, mode: tuple[str, int, str], seed: int) -> dict:
    """One training run; its curve [(agent_steps, seconds, reward)] and final evaluation."""
    from warp_het.sim import presets
    from warp_het.rl.metrics import summarize_metrics
    from warp_het.training.algorithm import PPOConfig

    sampling, runners, dtype = mode
    config = (PPOConfig().environment(config=presets.by_types(types), seed=seed)
              .env_runners(num_env_runners=runners, backend="process", async_sampling=sampling == "async")
              .training(compute_dtype=dtype))
    start = time.perf_counter()
    with config.build() as algo:
        curve = []
        started = time.perf_counter()

        def record(_algo, result):
            curve.append((result["agent_steps"], time.perf_counter() - started, result["cum_reward_per_1000"]))

        algo.train_steps(steps, progress=False, callback=record)
        final = summarize_metrics(algo.evaluate(steps=1000, arena_count=64), algo.type_names)
    return {"mode": ":".join(map(str, mode)), "seed": seed, "wall_s": time.perf_counter() - start,
            "curve": curve, "eval_reward": final["cum_reward_per_1000"], "eval_right": final["right_per_1000"],
            "eval_ratio": final["right_wrong_ratio"]}


def _at(curve, index: int, limit: float) -> float:
    """Training reward of the last rollout at or before `limit` (agent-steps: index 0; s: 1)."""
    points = [p[2] for p in curve if p[index] <= limit]
    return points[-1] if points else float("nan")


def format_table(runs: list[dict], steps: int) -> str:
    marks = [steps * f for f in (0.1, 0.2, 0.4, 0.7, 1.0)]
    longest = max(r["curve"][-1][1] for r in runs)
    times = [longest * f for f in (0.2, 0.4, 0.7, 1.0)]
    lines = ["| mode | seeds | agent-steps/s | eval reward | eval right | right/wrong | train reward at "
             + ", ".join(f"{m / 1e6:g}M" for m in marks) + " steps | at " + ", ".join(f"{t:.0f}" for t in times)
             + " s |", "| --- | ---: | ---: | ---: | ---: | ---: | --- | --- |"]
    for mode in dict.fromkeys(r["mode"] for r in runs):
        group = [r for r in runs if r["mode"] == mode]

        def mean(values):
            return statistics.fmean(values)

        rate = mean([r["curve"][-1][0] / r["curve"][-1][1] for r in group])
        by_steps = " / ".join(f"{mean([_at(r['curve'], 0, m) for r in group]):.0f}" for m in marks)
        by_time = " / ".join(f"{mean([_at(r['curve'], 1, t) for r in group]):.0f}" for t in times)
        lines.append(f"| {mode} | {len(group)} | {rate:,.0f} | {mean([r['eval_reward'] for r in group]):.1f} | "
                     f"{mean([r['eval_right'] for r in group]):.1f} | {mean([r['eval_ratio'] for r in group]):.1f} | "
                     f"{by_steps} | {by_time} |")
    return "\n".join(lines)


def headline(runs: list[dict], types: int, steps: int) -> dict:
    """The record's headline: the eval reward and agent-steps/s of sync:2 in the machine's dtype
    (else of the first mode), means over its seeds."""
    dtype = default_dtype()
    modes = list(dict.fromkeys(r["mode"] for r in runs))
    mode = next((m for m in modes if m in (f"sync:2:{dtype}", "sync:2:auto")), modes[0])
    group = [r for r in runs if r["mode"] == mode]
    reward = statistics.fmean(r["eval_reward"] for r in group)
    rate = statistics.fmean(r["curve"][-1][0] / r["curve"][-1][1] for r in group)
    chosen = mode.rsplit(":", 1)[-1]
    return {"setting": f"{types}-type", "dtype": dtype if chosen == "auto" else chosen, "runs": None,
            "basis": f"mean of {len(group)} seed{'s' if len(group) > 1 else ''}",
            "figure": f"eval reward {reward:.1f} ({mode}, {steps:,} agent-steps), {rate:,.0f} agent-steps/s"}


def build_parser() -> argparse.ArgumentParser:
    parser = bench_parser("learning", "Learning per agent-step and per second for sampling modes (sync / async_sampling), "
                    "runner counts and matmul dtypes.")
    parser.add_argument("--types", type=int, default=2, choices=(2, 3), help="Table I preset")
    parser.add_argument("--steps", type=float, default=1.2e6, help="agent-steps per run")
    parser.add_argument("--seeds", type=int, default=3, help="seeds 0..N-1 per mode")
    parser.add_argument("--modes", type=lambda t: tuple(_mode(m) for m in t.split(",")),
                        default=tuple(_mode(m) for m in DEFAULT_MODES.split(",")),
                        help="comma-separated sync|async:RUNNERS:DTYPE")
    parser.add_argument("--json", type=Path, default=None, help="also write every run (with curves) here (default: not written)")
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.seeds < 1:
        parser.error(f"--seeds must be >= 1, got {args.seeds}")
    if args.steps < 1:
        parser.error(f"--steps must be >= 1, got {args.steps:g}")
    load_start, busy = machine_load(), os.getloadavg()[0]
    runs = []
    for seed in range(args.seeds):
        for mode in args.modes:
            runs.append(run_mode(args.types, int(args.steps), mode, seed))
            r = runs[-1]
            print(f"  {r['mode']} seed {seed}: eval reward {r['eval_reward']:.1f}, right {r['eval_right']:.1f}, "
                  f"ratio {r['eval_ratio']:.1f}, {r['wall_s']:.1f} s", file=sys.stderr, flush=True)
    if args.json is not None:
        args.json.write_text(json.dumps(runs))
    body = format_table(runs, int(args.steps))
    load = f"Machine load at start / end: {load_start} / {machine_load()}"
    body += (f"\n\n{args.types}-type het from scratch, STE, default PPO settings, {int(args.steps):,} agent-steps "
             f"per run; train reward: cumulative reward per arena per 1000 steps of the rollout, mean over seeds; "
             f"eval: 1000 steps on 64 fresh arenas. Per agent-step figures are load-independent; agent-steps/s "
             f"(whole run incl. start-up) and the per-second columns are not. {load}.")
    publish(args, "learning", argv, "Learning by sampling mode", body,
            {**headline(runs, args.types, int(args.steps)), "note": busy_note(busy)}, load)
    return 0
