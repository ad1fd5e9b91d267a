"""End-to-end training throughput: `python -m warp_het.bench train`.

Default PPO settings and default algorithm layout (3-type het, Table I; `--world paper_scale`:
the grid sensor's 8,010-input policy, decision period 5, agent-steps = decisions), measured for
the inline backend, 1 process runner and 2 process runners; `--grid-layers` measures each
first-layer method of the grid policy (`PolicyConfig.grid_layer`), each in a matmul dtype of its own if
asked (`dense:float32`), side by side. A figure is all agent-steps of
`--iterations` training iterations (sample + update + weight push) over their wall time, after
one untimed warm-up iteration; each is the median of `--repeats` such windows. The time split
says where an iteration goes: sampling (of which the runners' policy inference and simulator
stepping), the learner's update (GAE + PPO epochs) and the weight push. The table is printed; `--write` also logs it
(`warp_het.bench.summary`).
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys

from warp_het.bench.common import bench_parser, busy_note, default_dtype, machine_load, publish
from warp_het.rl.grid_input import GRID_LAYERS
from warp_het.rl.policy import COMPUTE_DTYPES
from warp_het.sim.presets import WORLDS

WORLD_NAMES = tuple(WORLDS)
GRID_LAYER_NAMES = tuple(m for m in GRID_LAYERS if m != "auto")

DEFAULT_LAYOUTS = (("inline", 1, False), ("process", 1, False), ("process", 2, False), ("process", 1, True),
                   ("process", 2, True))
_MODES = {"": False, "sync": False, "async": True}


def _layouts(text: str) -> tuple[tuple[str, int, bool], ...]:
    out = []
    for item in text.split(","):
        backend, _, rest = item.strip().partition(":")
        count, _, mode = rest.partition(":")
        try:
            out.append((backend, int(count or 1), _MODES[mode]))
        except (ValueError, KeyError):
            raise argparse.ArgumentTypeError(
                f"expected backend[:runners[:sync|async]],... e.g. inline,process:2:sync, got {text!r}")
    return tuple(out)


def make_config(backend: str = "process", runners: int = 2, arenas: int | None = None, types: int = 3,
                async_sampling: bool = False, world: str = "default", **training):
    """The default PPOConfig with the benchmark's layout (3-type het Table I preset of `world`)."""
    from warp_het.sim import presets
    from warp_het.training.algorithm import PPOConfig

    config = PPOConfig().environment(config=presets.world(world, types)).env_runners(
        num_env_runners=runners, backend=backend, async_sampling=async_sampling)
    if arenas is not None:
        config = config.environment(arena_count=arenas)
    if training:
        config = config.training(**training)
    return config


def measure(backend: str, runners: int, iterations: int = 5, repeats: int = 3, arenas: int | None = None,
            types: int = 3, progress: bool = False, async_sampling: bool = False, world: str = "default",
            **training) -> dict:
    """Median end-to-end agent-steps/s of one layout and the mean time split per iteration."""
    config = make_config(backend, runners, arenas, types, async_sampling, world, **training)
    settings = config.validate()
    mode = "overlapped" if settings.env_runners.async_sampling else "sync"
    rates, results = [], []
    with config.build() as algo:
        algo.train()  # warm-up: first-touch of buffers, allocator, caches
        for _ in range(repeats):
            window = [algo.train() for _ in range(iterations)]
            results += window
            rates.append(sum(settings.batch_size for _ in window) / sum(r["time_iteration_s"] for r in window))
            if progress:
                print(f"  {backend} x{runners} {mode} {training}: {rates[-1]:,.0f} agent-steps/s", file=sys.stderr)

    def mean(key):
        return statistics.fmean(r[key] for r in results)

    return {
        "backend": backend, "runners": runners, "mode": mode, "arenas": settings.environment.arena_count,
        "grid_layer": training.get("grid_layer", "") + (f" ({training['compute_dtype']})" if "compute_dtype" in training else ""),
        "batch_size": settings.batch_size, "agent_steps_per_s": statistics.median(rates),
        "rates": rates, "iteration_s": mean("time_iteration_s"), "sample_s": mean("time_sample_s"),
        "inference_s": mean("time_inference_s"), "sim_s": mean("time_sim_s"), "update_s": mean("time_update_s"),
        "push_s": mean("time_push_s"),
    }


def run(layouts=DEFAULT_LAYOUTS, iterations: int = 5, repeats: int = 3, arenas: int | None = None,
        types: int = 3, progress: bool = False, world: str = "default", grid_layers=(None,), **training) -> list[dict]:
    """`measure` for each (backend, runners, async_sampling) layout, and each first-layer method
    in `grid_layers`: None (the default), a method, or (method, compute dtype)."""
    return [measure(backend, runners, iterations, repeats, arenas, types, progress, mode, world,
                    **training, **_layer_settings(layer))
            for backend, runners, mode in layouts for layer in grid_layers]


def _layer_settings(layer) -> dict:
    if layer is None:
        return {}
    method, dtype = layer if isinstance(layer, tuple) else (layer, None)
    return {"grid_layer": method, **({} if dtype is None else {"compute_dtype": dtype})}


def _grid_layers(text: str) -> tuple:
    """`method[:dtype],...` -> (method or (method, dtype), ...); ValueError naming what is wrong."""
    out = []
    for item in text.split(","):
        method, _, dtype = item.strip().partition(":")
        if method not in GRID_LAYER_NAMES:
            raise ValueError(f"--grid-layers must name methods of {', '.join(GRID_LAYER_NAMES)}, got {method!r}")
        if dtype and dtype not in COMPUTE_DTYPES:
            raise ValueError(f"--grid-layers: a method's dtype must be one of {', '.join(COMPUTE_DTYPES)}, "
                             f"got {dtype!r}")
        out.append((method, dtype) if dtype else method)
    return tuple(out)


def format_table(rows: list[dict]) -> str:
    layers = any(r["grid_layer"] for r in rows)
    lines = ["| backend | runners | sampling | " + ("first layer | " if layers else "") + "arenas | batch | "
             "agent-steps/s | iteration | wait for rollout | (inference) | (simulator) | update | push |",
             "| --- | ---: | --- | " + ("--- | " if layers else "") + "---: | ---: | ---: | ---: | ---: | ---: | ---: "
             "| ---: | ---: |"]
    for r in rows:
        it = r["iteration_s"]

        def part(key):
            return f"{r[key]:.3f} s ({100 * r[key] / it:.0f}%)"

        layer = f"{r['grid_layer']} | " if layers else ""
        lines.append(f"| {r['backend']} | {r['runners']} | {r['mode']} | {layer}{r['arenas']} | {r['batch_size']:,} | "
                     f"{r['agent_steps_per_s']:,.0f} | {it:.3f} s | {part('sample_s')} | {part('inference_s')} | "
                     f"{part('sim_s')} | {part('update_s')} | {part('push_s')} |")
    return "\n".join(lines)


def headline(rows: list[dict], world: str, types: int, repeats: int) -> dict:
    """The record's headline: the default layout (process x2 sync) if measured, else the first row;
    its first layer where the run compared them."""
    row = next((r for r in rows if r["backend"] == "process" and r["runners"] == 2 and r["mode"] == "sync"), rows[0])
    layer = f", first layer {row['grid_layer']}" if any(r["grid_layer"] for r in rows) else ""
    setting = "paper_scale world" if world == "paper_scale" else f"{world} world"
    if types != 3:
        setting += f", {types}-type"
    dtype = row["grid_layer"].partition(" (")[2].rstrip(")") or default_dtype()
    return {"setting": setting, "dtype": dtype, "runs": repeats,
            "figure": f"{row['agent_steps_per_s']:,.0f} agent-steps/s ({row['backend']} x{row['runners']} "
                      f"{row['mode']}{layer})"}


def build_parser() -> argparse.ArgumentParser:
    parser = bench_parser("train", "End-to-end PPO training throughput (sampling + update, default settings, 3-type het) for "
                    "the inline backend and 1 and 2 process runners, with the time split.")
    parser.add_argument("--iterations", type=int, default=5, help="training iterations per timed window")
    parser.add_argument("--repeats", type=int, default=3, help="timed windows per layout; the median is reported")
    parser.add_argument("--arenas", type=int, default=None, help="arenas in total (default: the algorithm's)")
    parser.add_argument("--types", type=int, default=3, help="robot types of the Table I preset")
    parser.add_argument("--world", default="default", choices=WORLD_NAMES,
                        help="the world: default (16 rays) or paper_scale (the grid's 8,010 inputs, decision period 5)")
    parser.add_argument("--grid-layers", default=None, metavar="M[:DTYPE],...",
                        help=f"comma-separated first-layer methods of the grid policy to measure side by side, of "
                             f"{', '.join(GRID_LAYER_NAMES)}, each optionally with the policy's matmul dtype "
                             f"({', '.join(COMPUTE_DTYPES)}), e.g. set_cells,dense:float32 (default: the default "
                             f"method only)")
    parser.add_argument("--layouts", type=_layouts, default=DEFAULT_LAYOUTS,
                        help="comma-separated backend[:runners[:sync|async]] (async: async_sampling=True; "
                             "default: inline,process:1,process:2,process:1:async,process:2:async)")
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    args = parser.parse_args(argv)
    for name in ("iterations", "repeats", "types"):
        if getattr(args, name) < 1:
            parser.error(f"--{name} must be >= 1, got {getattr(args, name)}")
    if args.arenas is not None and args.arenas < 1:
        parser.error(f"--arenas must be >= 1, got {args.arenas}")
    try:
        layers = (None,) if args.grid_layers is None else _grid_layers(args.grid_layers)
    except ValueError as error:
        parser.error(str(error))
    try:
        for backend, runners, mode in args.layouts:
            make_config(backend, runners, args.arenas, args.types, mode, args.world).validate()
    except ValueError as error:
        parser.error(str(error))
    load_start, busy = machine_load(), os.getloadavg()[0]
    rows = run(args.layouts, args.iterations, args.repeats, args.arenas, args.types, progress=True, world=args.world,
               grid_layers=layers)
    load_end = machine_load()
    defaults = make_config(arenas=args.arenas, types=args.types, world=args.world).validate()
    ppo = defaults.training.ppo
    body = format_table(rows)
    world = "" if args.world == "default" else (
        f"world {args.world} (obs_dim {defaults.environment.config.obs_dim}, stored as "
        f"{defaults.environment.config.obs_layout.width} words; agent-steps are decisions of "
        f"{defaults.environment.config.decision_period} physics steps), ")
    body += (f"\n\n{world}{args.types}-type het, {ppo.epochs} epochs x {ppo.minibatch_count} minibatches, rollout_length "
             f"{defaults.env_runners.rollout_length}, policy {defaults.training.policy.hidden_sizes}. "
             f"agent-steps/s: median of {args.repeats} windows of {args.iterations} iterations (after one warm-up); "
             f"times are means per iteration. sync: the learner waits for the rollout (wait = sampling), "
             f"then updates; overlapped (async_sampling): the runners sample the next rollout during the "
             f"update, so the wait is what sampling takes beyond the update. inference and simulator are the "
             f"runners' time per rollout (mean over runners). Machine load at start / end: {load_start} / {load_end} (other "
             f"engineers share these 2 cores; CPU pressure is the % of time some task waited for a core).")
    publish(args, "train", argv, "Training throughput", body,
            {**headline(rows, args.world, args.types, args.repeats), "note": busy_note(busy)},
            f"Machine load at start / end: {load_start} / {load_end}")
    return 0
