"""Learner update time by PPO implementation: `python -m warp_het.bench learner`.

Times one full `Learner.update` (epochs x minibatches of Adam steps, with its batch checks and
its snapshot for the rollback) on a realistic batch: the 3-type observation width (155 floats),
98,304 samples (16 steps x 512 arenas x 12 robots), the default 3 epochs x 32 minibatches and
Table II's network. Observations are uniform in [0, 1], actions, log-probs and values come from
the policy, advantages and returns are standard normal. With `--sensor grid` the policy is Table
II's 8,010-input network on packed grid rows (`--grid-layer` picks the first layer's method) and
the observations are real: 512 arenas of the 3-type grid preset stepped with random actions
(`warp_het.bench.grid_layer.arena_rows`). The implementations run interleaved (A, B, A, B, ...)
after one untimed update each, so a change in the load of a shared machine hits them alike;
the median per implementation is reported. The table is printed; `--write` also logs it
(`warp_het.bench.summary`).
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time

import torch

from warp_het.bench.common import bench_parser, busy_note, machine_load, publish
from warp_het.rl.grid_input import GRID_LAYERS, resolve_grid_layer
from warp_het.rl.policy import COMPUTE_DTYPES
from warp_het.rl.policy import PolicyConfig, SharedPolicy
from warp_het.rl.ppo import IMPLEMENTATIONS, Learner, PPOSettings


def make_batch(policy: SharedPolicy, samples: int, seed: int = 0, obs: torch.Tensor | None = None
               ) -> dict[str, torch.Tensor]:
    """A flat batch of `samples` rows for `policy` (see the module doc); `obs` if given."""
    gen = torch.Generator().manual_seed(seed)
    if obs is None:
        obs = torch.rand(samples, policy.obs_dim, generator=gen)
    actions, logprobs, values = policy.act(obs, generator=gen)
    return {"obs": obs, "actions": actions, "logprobs": logprobs, "values": values,
            "advantages": torch.randn(samples, generator=gen), "returns": torch.randn(samples, generator=gen)}


def measure(implementations=IMPLEMENTATIONS, repeats: int = 5, samples: int = 98_304, obs_dim: int = 155,
            epochs: int = 3, minibatches: int = 32, hidden: tuple[int, ...] = (256,), compute_dtype: str = "auto",
            progress: bool = False, sensor: str = "rays", grid_layer: str = "auto") -> dict[str, list[float]]:
    """{implementation: [seconds per update, one per repeat]}, measured interleaved. With
    `sensor="grid"` the policy takes packed grid rows of real arenas (`obs_dim` is ignored)."""
    obs = None
    if sensor == "grid":
        from warp_het.bench.grid_layer import arena_rows

        obs_dim, obs = arena_rows(samples, arenas=512)
    learners = {}
    for implementation in implementations:
        torch.manual_seed(0)
        policy = SharedPolicy(obs_dim, PolicyConfig(hidden_sizes=hidden, compute_dtype=compute_dtype,
                                                    grid_layer=grid_layer))
        settings = PPOSettings(epochs=epochs, minibatch_count=minibatches, implementation=implementation)
        learners[implementation] = Learner(policy, settings, seed=0, threads=torch.get_num_threads())
    batch = make_batch(next(iter(learners.values())).policy, samples, obs=obs)
    for learner in learners.values():
        learner.update(batch)  # warm-up: allocator, caches, oneDNN kernels
    times = {implementation: [] for implementation in implementations}
    for repeat in range(repeats):
        for implementation, learner in learners.items():
            start = time.perf_counter()
            learner.update(batch)
            times[implementation].append(time.perf_counter() - start)
            if progress:
                print(f"  {repeat + 1}/{repeats} {implementation}: {times[implementation][-1]:.3f} s", file=sys.stderr)
    return times


def format_table(times: dict[str, list[float]]) -> str:
    fastest = min(statistics.median(t) for t in times.values())
    lines = ["| implementation | median update | vs fastest | every run |", "| --- | ---: | ---: | --- |"]
    for implementation, runs in times.items():
        median = statistics.median(runs)
        lines.append(f"| {implementation} | {median:.3f} s | {median / fastest:.2f}x | "
                     f"{' / '.join(f'{t:.3f}' for t in runs)} |")
    return "\n".join(lines)


def headline(times: dict[str, list[float]], sensor: str, layer: str | None, dtype: str, repeats: int) -> dict:
    """The record's headline: the median update of each implementation (and the first layer on grid rows)."""
    figure = ", ".join(f"{name} {statistics.median(runs):.3f} s" for name, runs in times.items()) + " per update"
    if layer:
        figure += f" (first layer {layer})"
    return {"setting": "grid sensor" if sensor == "grid" else "16 rays", "dtype": dtype, "figure": figure,
            "runs": repeats}


def build_parser() -> argparse.ArgumentParser:
    parser = bench_parser("learner", "Time a full Learner.update per PPO implementation (autograd specification vs fused "
                    "hand-written backward) on a realistic batch, interleaved.")
    parser.add_argument("--implementations", default=",".join(IMPLEMENTATIONS),
                        help=f"comma-separated, of {list(IMPLEMENTATIONS)}")
    parser.add_argument("--repeats", type=int, default=5, help="timed updates per implementation")
    parser.add_argument("--samples", type=int, default=98_304, help="batch size")
    parser.add_argument("--obs-dim", type=int, default=155, help="observation width (rays)")
    parser.add_argument("--sensor", default="rays", choices=("rays", "grid"),
                        help="rays: uniform random rows of --obs-dim floats; grid: Table II's 8,010-input policy on "
                             "packed grid rows of real arenas")
    parser.add_argument("--grid-layer", default="auto", choices=GRID_LAYERS,
                        help="the first layer's method on packed grid rows (warp_het.rl.grid_input)")
    parser.add_argument("--epochs", type=int, default=3, help="PPO epochs")
    parser.add_argument("--minibatches", type=int, default=32, help="minibatches per epoch")
    parser.add_argument("--hidden", default="256", help="comma-separated hidden sizes")
    parser.add_argument("--compute-dtype", default="auto", choices=tuple(COMPUTE_DTYPES),
                        help="matmul dtype of the policy")
    parser.add_argument("--threads", type=int, default=None,
                        help="torch threads of the learner's update (default: torch's; one on minibatches "
                             "under 2048 rows)")
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    args = parser.parse_args(argv)
    implementations = tuple(name.strip() for name in args.implementations.split(","))
    unknown = [name for name in implementations if name not in IMPLEMENTATIONS]
    if unknown or not implementations:
        parser.error(f"--implementations must name some of {list(IMPLEMENTATIONS)}, got {args.implementations!r}")
    if args.threads is not None and args.threads < 1:
        parser.error(f"--threads must be >= 1, got {args.threads}")
    if args.threads is not None:
        torch.set_num_threads(args.threads)
    for name in ("repeats", "samples", "obs_dim", "epochs", "minibatches"):
        if getattr(args, name) < 1:
            parser.error(f"--{name.replace('_', '-')} must be >= 1, got {getattr(args, name)}")
    if args.samples % args.minibatches:
        parser.error(f"--minibatches ({args.minibatches}) must divide --samples ({args.samples})")
    try:
        hidden = tuple(int(size) for size in args.hidden.split(","))
    except ValueError:
        parser.error(f"--hidden must be comma-separated ints, got {args.hidden!r}")
    load_start, busy = machine_load(), os.getloadavg()[0]
    times = measure(implementations, args.repeats, args.samples, args.obs_dim, args.epochs, args.minibatches,
                    hidden, args.compute_dtype, progress=True, sensor=args.sensor, grid_layer=args.grid_layer)
    load_end = machine_load()
    dtype = PolicyConfig(compute_dtype=args.compute_dtype).resolved_dtype()
    body = format_table(times)
    rows, layer = f"{args.obs_dim} floats", None
    if args.sensor == "grid":
        layer = resolve_grid_layer(args.grid_layer, dtype)
        rows = f"8,010 inputs (packed grid rows of 410 words from real arenas; first layer {layer!r})"
    body += (f"\n\nOne full `Learner.update` of {args.samples:,} samples x {rows}, {args.epochs} epochs x "
             f"{args.minibatches} minibatches, hidden {hidden}, matmuls in {str(dtype).removeprefix('torch.')}, "
             f"up to {torch.get_num_threads()} torch thread(s); "
             f"median of {args.repeats} updates per implementation, run interleaved after one warm-up update each. "
             f"Machine load at start: {load_start}; at end: {load_end} (other engineers share these cores).")
    title = "Learner update by implementation" + (" (grid sensor, 8,010 inputs)" if args.sensor == "grid" else "")
    fields = headline(times, args.sensor, layer, str(dtype).removeprefix("torch."), args.repeats)
    publish(args, "learner", argv, title, body, {**fields, "note": busy_note(busy)},
            f"Machine load at start / end: {load_start} / {load_end}")
    return 0
