"""Builds the Warp structs of a batch (model, state, counters) from an ArenaConfig; owns the checkpoint format.

The structs are defined in `kernels/structs.py` (the kernels take them as arguments); this
module allocates their arrays on the CPU, the only backend this project runs, and converts the
changing part to and from numpy (`checkpoint_arrays`, `save_arrays`, `load_arrays`).
"""

from __future__ import annotations

import math
import os
import sys
import tempfile

import numpy as np
import warp as wp

from kernels import tasks
from kernels.structs import ArenaMetrics, ArenaModel, ArenaState
from warp_het.sim.config import ArenaConfig
from warp_het.sim.encoding import encoding_table

_started: list = []
"""[True] once `init_warp_on_cpu` has run in this process."""

CUDA_NOTICE = "Warp CUDA warning: Could not find or load the NVIDIA CUDA driver"
"""The line Warp's native library prints on every start of a machine without a GPU driver."""


def init_warp_on_cpu() -> None:
    """Starts Warp for this process, quietly: its log level to warnings (no init banner or per-module
    load lines), then `wp.init()` without the CUDA-driver notice on a CPU-only machine. Called by each
    command's process set-up (`warp_het.cli.setup_process`) and by `ArenaBatch` (a library user's first
    batch), never at import; a no-op once Warp runs. The native library prints the notice
    with fprintf to file descriptor 2 (warp 1.20: `init_cuda_driver`), which no `wp.config` setting
    (`log_level`, `quiet`) reaches; so file descriptor 2 is captured while Warp initialises and every
    other line it printed is passed on to stderr unchanged. A machine with a driver prints no notice."""
    if _started:
        return
    _started.append(True)
    wp.config.log_level = wp.LOG_WARNING
    sys.stderr.flush()  # wp.init() is a no-op once Warp is initialised
    saved = os.dup(2)
    with tempfile.TemporaryFile() as capture:
        os.dup2(capture.fileno(), 2)
        try:
            wp.init()
        finally:
            os.dup2(saved, 2)
            os.close(saved)
        capture.seek(0)
        printed = capture.read().decode(errors="replace")
    kept = "".join(line for line in printed.splitlines(keepends=True) if not line.startswith(CUDA_NOTICE))
    if kept:
        sys.stderr.write(kept)
        sys.stderr.flush()



DEVICE = "cpu"
"""Every array lives on the CPU: numpy views of them share memory, and launches run there."""

MODE_INDEX = {"het": int(tasks.MODE_HET), "seq": int(tasks.MODE_SEQ), "col": int(tasks.MODE_COL)}

# Counters zeroed by `ArenaBatch.metrics(reset=True)`; spawn_failures is kept for the batch's life.
RESETTABLE_METRICS = ("cum_reward", "right", "wrong", "full_completions", "delay_sum", "delay_count",
                      "wait_sum", "wait_count", "steps")


def _const(values, dtype) -> wp.array:
    return wp.array(np.asarray(values), dtype=dtype, device=DEVICE)


def _zeros(shape, dtype) -> wp.array:
    return wp.zeros(shape, dtype=dtype, device=DEVICE)


def ray_angles(config: ArenaConfig) -> np.ndarray:
    """float64 [K]: each ray's angle [rad] relative to the heading (evenly spaced over 360
    degrees, or from -fov/2 to +fov/2 for a partial fan)."""
    K = config.ray_count
    if config.ray_fov_deg >= 360.0:
        first, spacing = 0.0, 2.0 * math.pi / K
    elif K == 1:
        first, spacing = 0.0, 0.0
    else:
        fov = math.radians(config.ray_fov_deg)
        first, spacing = -fov / 2.0, fov / (K - 1)
    return (first + spacing * np.arange(K)).astype(np.float64)


def build_model(config: ArenaConfig, arena_count: int) -> ArenaModel:
    """The static parameters of `arena_count` arenas of `config` (angles converted to radians)."""
    c, A = config, arena_count
    half = c.arena_size / 2.0
    types = np.array(c.robot_types(), np.int32)
    angles = ray_angles(c)
    model = ArenaModel()
    model.bounds = wp.vec4(-half, -half, half, half)
    model.dt = c.dt
    model.mode = MODE_INDEX[c.mode]
    model.decision_period = c.decision_period
    model.type_speed = _const(np.array(c.robot_speed, np.float32), float)
    model.type_turn_rate = _const(np.radians(np.array(c.robot_turn_rate, np.float64)).astype(np.float32), float)
    model.robot_type = _const(np.tile(types, (A, 1)), wp.int32)
    model.robot_radius = _const(np.tile(np.array(c.robot_radius, np.float32)[types], (A, 1)), float)
    model.task_radius = _const(np.full((A, c.task_count), c.task_radius, np.float32), float)
    model.initial_task_label = _const(np.array(c.initial_task_labels(), np.int32), wp.int32)
    model.reward_right = c.reward_right
    model.reward_wrong = c.reward_wrong
    model.col_reward = _const(np.array(c.col_reward, np.float32), float)
    model.col_reward_wrong = c.col_reward_wrong
    model.contact_tolerance = c.contact_tolerance
    model.spawn_margin = c.spawn_margin
    model.obstacle_radius_lo = c.obstacle_radius_range[0]
    model.obstacle_radius_hi = c.obstacle_radius_range[1]
    model.encoding_table = _const(encoding_table(c.encoding, c.type_count), float)
    model.ray_cos = _const(np.cos(angles).astype(np.float32), float)
    model.ray_sin = _const(np.sin(angles).astype(np.float32), float)
    model.ray_length = c.ray_length
    model.ray_cast_radius = c.ray_cast_radius
    model.ray_obs_offset = c.sensor_offset
    model.tag_count = c.tag_count
    model.motion_width = c.motion_width
    model.grid_rows, model.grid_cols = c.grid_shape
    model.grid_cell_size = c.cell_size
    model.grid_wall_thickness = c.grid_wall_thickness
    return model


def _state_shapes(config: ArenaConfig, A: int) -> dict[str, tuple[tuple[int, ...], type]]:
    R, T, O, K = config.robot_count, config.task_count, config.obstacle_count, config.ray_count
    return {
        "rng": ((A,), wp.uint32),
        "episode_step": ((A,), wp.int32),
        "robot_pos": ((A, R), wp.vec2),
        "robot_heading": ((A, R), float),
        "robot_move": ((A, R), wp.vec2),
        "robot_forward": ((A, R), float),
        "robot_turn": ((A, R), float),
        "robot_engaged": ((A, R), wp.int32),
        "robot_engaged_since": ((A, R), wp.int32),
        "robot_contact": ((A, R, T), wp.uint8),
        "task_pos": ((A, T), wp.vec2),
        "task_label": ((A, T), wp.int32),
        "task_stage_start": ((A, T), wp.int32),
        "obstacle_pos": ((A, O), wp.vec2),
        "obstacle_radius": ((A, O), float),
        "ray_dist": ((A, R, K), float),
        "ray_tag": ((A, R, K), wp.int32),
    }


def _metric_shapes(config: ArenaConfig, A: int) -> dict[str, tuple[tuple[int, ...], type]]:
    N = config.type_count
    return {
        "cum_reward": ((A,), wp.float64),
        "right": ((A, N), wp.int32),
        "wrong": ((A, N), wp.int32),
        "full_completions": ((A,), wp.int32),
        "delay_sum": ((A, N), wp.float64),
        "delay_count": ((A, N), wp.int32),
        "wait_sum": ((A, N), wp.float64),
        "wait_count": ((A, N), wp.int32),
        "steps": ((A,), wp.int32),
        "spawn_failures": ((A,), wp.int32),
    }


def _allocate(struct, shapes: dict):
    for name, (shape, dtype) in shapes.items():
        setattr(struct, name, _zeros(shape, dtype))
    return struct


def build_state(config: ArenaConfig, arena_count: int) -> ArenaState:
    """Zeroed changing state of `arena_count` arenas (seed and spawn it before stepping)."""
    return _allocate(ArenaState(), _state_shapes(config, arena_count))


def build_metrics(config: ArenaConfig, arena_count: int) -> ArenaMetrics:
    """Zeroed per-arena counters."""
    return _allocate(ArenaMetrics(), _metric_shapes(config, arena_count))


def checkpoint_arrays(state: ArenaState, metrics: ArenaMetrics) -> dict[str, wp.array]:
    """Every array of the state and counters, named `state.<member>` / `metrics.<member>`."""
    out = {f"state.{name}": getattr(state, name) for name in ArenaState.vars}
    out.update({f"metrics.{name}": getattr(metrics, name) for name in ArenaMetrics.vars})
    return out


def save_arrays(arrays: dict[str, wp.array]) -> dict[str, np.ndarray]:
    """numpy copies of `checkpoint_arrays` (vec2 members as float32 [..., 2])."""
    return {name: array.numpy().copy() for name, array in arrays.items()}


def load_arrays(arrays: dict[str, wp.array], values: dict, what: str = "state_dict") -> None:
    """Copies `values` (as made by `save_arrays`) into `arrays`, after checking every name,
    shape and dtype; a ValueError names what is missing, unexpected or of the wrong shape/dtype,
    and nothing is written unless everything matches."""
    missing = sorted(set(arrays) - set(values))
    unexpected = sorted(set(values) - set(arrays))
    if missing or unexpected:
        raise ValueError(f"{what} does not match this batch: missing {missing}, unexpected {unexpected}")
    targets = {}
    for name, array in arrays.items():
        target = array.numpy()
        value = values[name]
        if not isinstance(value, np.ndarray):
            raise ValueError(f"{what}[{name!r}] must be a numpy array, got {type(value).__name__}")
        if value.shape != target.shape or value.dtype != target.dtype:
            raise ValueError(f"{what}[{name!r}] must be {target.dtype} of shape {target.shape}, "
                             f"got {value.dtype} of shape {value.shape}")
        targets[name] = target
    for name, target in targets.items():
        np.copyto(target, values[name])


_OFFSET_SALT = 0x5EED0FF5E7  # the seed's rotation never equals a hash used elsewhere
_GOLDEN64 = 0x9E3779B97F4A7C15  # 2**64 / golden ratio


def _splitmix64(x: np.ndarray) -> np.ndarray:
    with np.errstate(over="ignore"):
        x = x + np.uint64(_GOLDEN64)
        x = (x ^ (x >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
        x = (x ^ (x >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    return x ^ (x >> np.uint64(31))


def episode_offsets(seed: int, first_arena: int, arena_count: int, episode_length: int) -> np.ndarray:
    """int32 [arena_count]: the step in [0, episode_length) at which the first episode of global
    arena i = first_arena + a starts: floor(L * frac(u + i / golden ratio)), u in [0, 1) a hash
    of the seed (64-bit fixed point, exact).

    A function of (seed, global arena id) only, so any split of the arenas among batches gives
    each arena the same offset; each offset is uniform over seeds. Consecutive arenas form a
    golden-ratio (Weyl) sequence: N of them leave gaps of at least 1 / (sqrt(5) N) on the circle
    (three-distance theorem), so at most floor(sqrt(5) N / L) + 1 of them share an offset, i.e.
    end an episode in the same step (2 of 64 arenas at L = 50, where independent uniform offsets
    reach 5-8). Does not touch the arenas' random streams (`state.rng`): layouts are unchanged."""
    arena = np.arange(first_arena, first_arena + arena_count, dtype=np.uint64)
    with np.errstate(over="ignore"):
        x = _splitmix64(np.uint64(seed) ^ np.uint64(_OFFSET_SALT)) + arena * np.uint64(_GOLDEN64)
    # floor(u * L) in integers, u the top 32 bits / 2**32: exactly in [0, L) for any L < 2**31.
    return (((x >> np.uint64(32)) * np.uint64(episode_length)) >> np.uint64(32)).astype(np.int32)
