"""The first layer on packed grid rows, per method: `python -m warp_het.bench grid-layer` (and `floor`).

Times forward + backward (weight and bias gradients, none for the observations) of Table II's
Linear(8010, 256) on 3,072-row minibatches of packed 3-type grid rows, per `grid_layer` method
of `warp_het.rl.grid_input`, at 1 and 2 torch threads, beside the float32 nn.Linear on the same
rows already dense (the dense policy's path) and, where numba is installed, a numba version of
"set_cells" (`warp_het.bench.grid_layer_numba`, a candidate only). The rows are real: 64 arenas
of the 3-type grid preset stepped with random actions (after some warm-up steps, so the robots
have moved): about 450 of the 1,600 cells non-empty under ML-Agents' wall rule (kernels/grid.py).
`--outside-walls` paints every empty cell partly outside the arena as wall as well, the retired
rule's density (about 1,030 cells set), to measure what ML-Agents' rule saves the layer. Methods
and thread counts run interleaved (A, B, ..., A, B, ...) so a change in a shared machine's load hits them
alike; the median of the repeats is reported in samples/s. The table is printed; `--write` also
logs it (`warp_het.bench.summary`).
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time

import numpy as np
import torch
import torch.nn.functional as F

from warp_het.bench import grid_layer_numba
from warp_het.bench.common import bench_parser, busy_note, load_note, publish
from warp_het.rl import grid_input
from warp_het.rl.policy import COMPUTE_DTYPES

REFERENCE = "dense float32 (nn.Linear on dense rows)"
NUMBA = "set_cells_numba"
METHODS = tuple(name for name in grid_input.GRID_LAYERS if name != "auto")
CANDIDATES = METHODS + (NUMBA,)
FLOAT32_ONLY = (REFERENCE, "set_cells", NUMBA)


def arena_rows(samples: int, arenas: int = 64, warmup: int = 20, seed: int = 0, outside_walls: bool = False):
    """(layout, packed rows float32 [samples, width]) of the 3-type grid preset, `arenas`
    arenas stepped `warmup` steps with random actions, then rows from the following steps; with
    `outside_walls`, every empty cell partly outside the arena tagged wall (the retired rule's
    test: the cell's axis-aligned extent, (|cos| + |sin|) s / 2 about its centre, leaves the bounds)."""
    from warp_het.sim import presets
    from warp_het.sim.arena import ArenaBatch

    config = presets.three_type(sensor="grid")
    layout = config.obs_layout
    batch = ArenaBatch(config, arena_count=arenas, seed=seed)
    obs = batch.reset()
    rng = np.random.default_rng(seed)
    out = []
    for step in range(warmup + -(-samples // batch.rows)):
        obs = batch.step(rng.integers(0, 3, batch.rows).astype(np.int32))[0]
        if step >= warmup:
            rows = np.array(obs if obs.shape[1] == layout.width else layout.pack(obs), np.float32, copy=True)
            if outside_walls:
                _paint_outside(rows, layout, config, batch.state())
            out.append(rows)
    return layout, torch.from_numpy(np.concatenate(out)[:samples])


def _paint_outside(rows: np.ndarray, layout, config, state: dict) -> None:
    """Tags wall (code 1) every empty cell of `rows` (packed, in place) that lies partly outside
    the arena, for the robot poses of `state`."""
    grid_rows, grid_cols = config.grid_shape
    s, half = config.cell_size, config.arena_size / 2
    heading = state["robot_heading"].reshape(-1, 1)
    pos = state["robot_pos"].reshape(-1, 1, 2)
    u = (np.arange(grid_rows) + 0.5 - grid_rows / 2) * s
    v = (np.arange(grid_cols) + 0.5 - grid_cols / 2) * s
    uu, vv = (a.ravel()[None, :] for a in np.meshgrid(u, v, indexing="ij"))  # cell c = i * cols + j
    cos, sin = np.cos(heading), np.sin(heading)
    x = pos[..., 0] + cos * uu - sin * vv
    y = pos[..., 1] + sin * uu + cos * vv
    ext = (np.abs(cos) + np.abs(sin)) * s / 2
    outside = (x - ext < -half) | (x + ext > half) | (y - ext < -half) | (y + ext > half)
    codes = layout.codes(rows)
    codes[(codes == 0) & outside] = 1


def pass_function(method: str, layout, rows: torch.Tensor, dtype: torch.dtype, hidden: int = 256):
    """A function running one forward + backward of the first layer by `method` (or REFERENCE)."""
    gen = torch.Generator().manual_seed(0)
    weight = (0.02 * torch.randn(hidden, layout.dim, generator=gen)).requires_grad_()
    bias = torch.zeros(hidden, requires_grad=True)
    grad = torch.randn(rows.shape[0], hidden, generator=gen)
    if method == REFERENCE:
        dense = torch.from_numpy(layout.to_dense(rows.numpy()))

        def run():
            weight.grad = bias.grad = None
            F.linear(dense, weight, bias).backward(grad)
    elif method == NUMBA:
        def run():
            grid_layer_numba.forward_and_weight_grad(rows, layout, weight, bias, grad, torch.get_num_threads())
    else:
        def run():
            weight.grad = bias.grad = None
            out = grid_input.grid_linear(rows, layout, weight, bias, method, dtype)
            out.backward(grad.to(out.dtype))
    return run


def measure(methods, threads=(1, 2), repeats: int = 5, samples: int = 3072, dtype: torch.dtype = torch.bfloat16,
            progress: bool = False, outside_walls: bool = False) -> tuple[dict[tuple[str, int], list[float]], float]:
    """({(method, threads): [samples/s per repeat]}, mean non-empty cells per row)."""
    layout, rows = arena_rows(samples, outside_walls=outside_walls)
    active = float((grid_input.cell_codes(rows, layout) != 0).sum(1).double().mean())
    runs = {method: pass_function(method, layout, rows, dtype) for method in methods}
    before = torch.get_num_threads()
    rates = {(method, count): [] for method in methods for count in threads}
    try:
        for count in threads:  # warm-up: allocator, oneDNN kernels, every thread count
            torch.set_num_threads(count)
            for run in runs.values():
                run()
        for repeat in range(repeats):
            for count in threads:
                torch.set_num_threads(count)
                for method, run in runs.items():
                    start = time.perf_counter()
                    run()
                    rates[method, count].append(samples / (time.perf_counter() - start))
                    if progress:
                        print(f"  {repeat + 1}/{repeats} {method}, {count} thread(s): "
                              f"{rates[method, count][-1]:,.0f} samples/s", file=sys.stderr)
    finally:
        torch.set_num_threads(before)
    return rates, active


def _median_ms(run, repeats: int) -> float:
    run()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        run()
        times.append(time.perf_counter() - start)
    return 1e3 * statistics.median(times)


def floor(threads: int, repeats: int = 7, samples: int = 3072, hidden: int = 256, cells: int = 1600,
          tags: int = 5, vector: int = 10) -> dict[str, float]:
    """ms per minibatch of `samples` rows at `threads` torch threads for the parts no method of the
    first layer can skip: its forward and weight-gradient matmuls (bfloat16, each in the fastest
    layout found: five [n, cells] x [cells, hidden] products, and X^T G with X^T stored), one write
    of the bfloat16 one-hot (tag-major, torch.eq from uint8 codes), and the fused Adam step of the
    policy's parameters (hidden, hidden) after it."""
    before = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        gen = torch.Generator().manual_seed(0)
        dim = vector + cells * tags
        x = (torch.rand(samples, dim, generator=gen) < 0.13).to(torch.bfloat16)
        xt = x.t().contiguous()
        w = torch.randn(dim, hidden, generator=gen).to(torch.bfloat16)
        g = torch.randn(samples, hidden, generator=gen).to(torch.bfloat16)
        blocks = [x[:, vector + t * cells:vector + (t + 1) * cells].contiguous() for t in range(tags)]
        parts = [w[vector + t * cells:vector + (t + 1) * cells] for t in range(tags)]
        codes = torch.randint(0, tags + 1, (samples, cells), dtype=torch.uint8, generator=gen)
        masks = torch.empty(samples, tags, cells, dtype=torch.bfloat16)
        params = [torch.nn.Parameter(torch.randn(*shape, generator=gen)) for shape in
                  ((hidden, dim), (hidden,), (hidden, hidden), (hidden,), (4, hidden), (4,))]
        for p in params:
            p.grad = torch.randn(p.shape, generator=gen)
        adam = torch.optim.Adam(params, lr=1e-9, fused=True)

        def expand():
            for t in range(tags):
                torch.eq(codes, t + 1, out=masks[:, t])

        return {"forward matmul": _median_ms(lambda: [b @ p for b, p in zip(blocks, parts)], repeats),
                "weight-gradient matmul": _median_ms(lambda: xt @ g, repeats),
                "one-hot write": _median_ms(expand, repeats),
                "Adam step (fused)": _median_ms(adam.step, repeats)}
    finally:
        torch.set_num_threads(before)


def format_floor(parts: dict[int, dict[str, float]], minibatches: int, samples: int) -> str:
    threads = sorted(parts)
    head = " | ".join(f"{count} thread{'s' if count > 1 else ''}" for count in threads)
    lines = [f"| part (per minibatch of {samples:,} rows) | {head} |", "| --- | " + "---: | " * len(threads)]
    for name in parts[threads[0]]:
        lines.append(f"| {name} | " + " | ".join(f"{parts[c][name]:.1f} ms" for c in threads) + " |")
    lines.append("| sum | " + " | ".join(f"{sum(parts[c].values()):.1f} ms" for c in threads) + " |")
    lines.append(f"| x {minibatches} minibatches (one update) | "
                 + " | ".join(f"{sum(parts[c].values()) * minibatches / 1e3:.2f} s" for c in threads) + " |")
    return "\n".join(lines)


def format_table(rates: dict[tuple[str, int], list[float]], dtype: torch.dtype) -> str:
    methods = list(dict.fromkeys(method for method, _ in rates))
    threads = sorted({count for _, count in rates})
    best = max(statistics.median(rates[method, threads[0]]) for method in methods)
    head = " | ".join(f"{count} thread{'s' if count > 1 else ''}" for count in threads)
    lines = [f"| method | dtype | {head} | vs fastest (1 thread) | every run, samples/s |",
             "| --- | --- | " + "---: | " * len(threads) + "---: | --- |"]
    for method in methods:
        kind = "float32" if method in FLOAT32_ONLY else str(dtype).removeprefix("torch.")
        medians = " | ".join(f"{statistics.median(rates[method, count]):,.0f}" for count in threads)
        every = "; ".join(" / ".join(f"{rate / 1000:.1f}k" for rate in rates[method, count]) for count in threads)
        ratio = statistics.median(rates[method, threads[0]]) / best
        lines.append(f"| {method} | {kind} | {medians} | {ratio:.2f}x | {every} |")
    return "\n".join(lines)


def _threads_text(counts) -> str:
    """"1 / 2 threads" (or "1 thread")."""
    return " / ".join(map(str, counts)) + (" thread" if list(counts) == [1] else " threads")


def headline(rates: dict[tuple[str, int], list[float]], dtype: torch.dtype, outside_walls: bool, repeats: int) -> dict:
    """The record's headline: samples/s per thread count of the method `auto` picks for `dtype`
    (else of the first method measured)."""
    methods = list(dict.fromkeys(method for method, _ in rates))
    auto = grid_input.auto_grid_layer(dtype)
    method = auto if auto in methods else methods[0]
    counts = sorted(count for m, count in rates if m == method)
    values = " / ".join(f"{statistics.median(rates[method, count]):,.0f}" for count in counts)
    return {"setting": "outside walls (the retired rule's density)" if outside_walls else "real rows",
            "dtype": "float32" if method in FLOAT32_ONLY else str(dtype).removeprefix("torch."),
            "figure": f"{values} samples/s ({_threads_text(counts)}, {method})", "runs": repeats}


def floor_headline(parts: dict[int, dict[str, float]], minibatches: int, repeats: int) -> dict:
    """The floor's headline: seconds per update of `minibatches` minibatches per thread count."""
    counts = sorted(parts)
    values = " / ".join(f"{sum(parts[count].values()) * minibatches / 1e3:.2f} s" for count in counts)
    return {"setting": "", "dtype": "bfloat16", "runs": repeats,
            "figure": f"{values} per update of {minibatches} minibatches ({_threads_text(counts)})"}


def build_parser() -> argparse.ArgumentParser:
    parser = bench_parser("grid-layer", "Time the policy's first layer (Linear(8010, 256), forward + backward) on "
                          "packed grid rows per grid_layer method, at 1 and 2 torch threads, interleaved.")
    parser.add_argument("--methods", default=",".join(CANDIDATES),
                        help=f"comma-separated, of {list(CANDIDATES)} ({NUMBA}: left out where numba is missing)")
    parser.add_argument("--threads", default="1,2", help="comma-separated torch thread counts")
    parser.add_argument("--repeats", type=int, default=5, help="timed passes per method and thread count")
    parser.add_argument("--samples", type=int, default=3072, help="rows per minibatch")
    parser.add_argument("--compute-dtype", default="auto", choices=tuple(COMPUTE_DTYPES),
                        help="matmul dtype of the dense methods")
    parser.add_argument("--no-reference", action="store_true", help="skip the dense float32 nn.Linear reference")
    parser.add_argument("--outside-walls", action="store_true",
                        help="also tag every empty cell partly outside the arena as wall: the retired rule's density "
                             "(~1,030 cells set), to measure what ML-Agents' rule saves")
    return parser


def build_floor_parser() -> argparse.ArgumentParser:
    parser = bench_parser("floor", "The arithmetic floor of a PPO update's minibatch on the 8,010-input grid policy: "
                          "the first layer's two matmuls in their fastest layouts, one one-hot write and the fused "
                          "Adam step.")
    parser.add_argument("--threads", default="1,2", help="comma-separated torch thread counts")
    parser.add_argument("--repeats", type=int, default=5, help="timed passes per figure (at least 3 are run)")
    parser.add_argument("--samples", type=int, default=3072, help="rows per minibatch")
    parser.add_argument("--minibatches", type=int, default=96,
                        help="minibatches per update (epochs x minibatch_count; 3 x 32 in paper_scale)")
    return parser


def _threads(parser: argparse.ArgumentParser, args) -> tuple[int, ...]:
    try:
        threads = tuple(int(count) for count in args.threads.split(","))
    except ValueError:
        parser.error(f"--threads must be comma-separated ints, got {args.threads!r}")
    if min(threads) < 1 or args.repeats < 1 or args.samples < 1:
        parser.error("--threads, --repeats and --samples must be >= 1")
    return threads


def floor_main(argv: list[str] | None = None) -> int:
    """`python -m warp_het.bench floor`."""
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_floor_parser()
    args = parser.parse_args(argv)
    threads = _threads(parser, args)
    if args.minibatches < 1:
        parser.error("--minibatches must be >= 1")
    load_start = os.getloadavg()[0]
    parts = {count: floor(count, max(args.repeats, 3), args.samples) for count in threads}
    body = format_floor(parts, args.minibatches, args.samples)
    load = load_note(load_start, os.getloadavg()[0])
    body += (f"\n\nWhat a PPO update of Linear(8010, 256) costs before anything else runs: the forward and "
             f"weight-gradient matmuls in bfloat16 in the fastest layouts measured here, one write of the "
             f"bfloat16 one-hot per minibatch (methods that keep it for the backward write it once), and the "
             f"fused Adam step; the rest of the network, the loss and the gradient clip come on top. Median "
             f"of {max(args.repeats, 3)} per figure. {load}")
    publish(args, "floor", argv, "Floor of a grid-policy update", body,
            {**floor_headline(parts, args.minibatches, max(args.repeats, 3)), "note": busy_note(load_start)}, load)
    return 0


def main(argv: list[str] | None = None) -> int:
    from warp_het.rl.policy import PolicyConfig

    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    args = parser.parse_args(argv)
    methods = tuple(name.strip() for name in args.methods.split(","))
    if not methods or any(name not in CANDIDATES for name in methods):
        parser.error(f"--methods must name some of {list(CANDIDATES)}, got {args.methods!r}")
    if NUMBA in methods and not grid_layer_numba.available():
        print(f"numba is not installed: {NUMBA} left out", file=sys.stderr)
        methods = tuple(name for name in methods if name != NUMBA)
    threads = _threads(parser, args)
    dtype = PolicyConfig(compute_dtype=args.compute_dtype).resolved_dtype()
    load_start = os.getloadavg()[0]
    rates, active = measure(methods + (() if args.no_reference else (REFERENCE,)), threads, args.repeats,
                            args.samples, dtype, progress=True, outside_walls=args.outside_walls)
    load = load_note(load_start, os.getloadavg()[0])
    body = format_table(rates, dtype)
    outside = ", every empty cell partly outside the arena tagged wall as the retired rule did" * args.outside_walls
    body += (f"\n\nForward + backward (weight and bias gradients) of Linear(8010, 256) on {args.samples:,} packed "
             f"3-type grid rows from 64 arenas stepped with random actions ({active:.0f} of 1,600 cells "
             f"non-empty per row on average{outside}), samples/s, median of {args.repeats} passes per figure, "
             f"methods and thread counts interleaved. `auto` with matmuls in {str(dtype).removeprefix('torch.')} is "
             f"{grid_input.auto_grid_layer(dtype)!r}. {load}")
    publish(args, "grid-layer", argv, "Grid input layer", body,
            {**headline(rates, dtype, args.outside_walls, args.repeats), "note": busy_note(load_start)}, load)
    return 0
