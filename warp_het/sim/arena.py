"""ArenaBatch: many independent arenas stepped together by the Warp kernels in `kernels/`.

One step is five launches over all arenas: actions -> requested moves (A x R), collisions (A),
task logic + counters + respawns (A), own-motion features (A x R), rays (A x R). Episodes
of every arena of a batch run in lock-step, so truncation and auto-reset happen for the whole
batch at once, inside `step`.
"""

from __future__ import annotations

import math

import numpy as np
import warp as wp

wp.config.log_level = wp.LOG_WARNING  # before the kernels import: no init banner or per-module load lines

from kernels import collision, motion, rays, spawn, tasks  # noqa: E402

from warp_het.sim.config import ArenaConfig
from warp_het.sim.encoding import encoding_table

_MODE_INDEX = {"het": 0, "seq": 1, "col": 2}


def _view(array: wp.array) -> np.ndarray:
    """A numpy view (no copy) of a CPU Warp array."""
    return array.numpy()


class ArenaBatch:
    """`arena_count` arenas of one `ArenaConfig`.

    Observations are float32 [arena_count * robot_count, obs_dim], row `a * robot_count + r`
    is robot r of arena a; actions are integers of the same row order. Arena a's random stream
    is keyed by (seed, first_arena + a), so a batch holding arenas 8..15 of a run reproduces
    exactly those arenas of a batch holding 0..15.

    `obs_buffer`, `reward_buffer` (float32 [rows]) and `action_buffer` (int32 [rows]) may be
    given by the caller (e.g. shared-memory slices of a rollout worker): the kernels then write
    observations and rewards straight into them and read actions from them.
    """

    def __init__(
        self,
        config: ArenaConfig,
        arena_count: int,
        seed: int = 0,
        device: str = "cpu",
        first_arena: int = 0,
        obs_buffer: np.ndarray | None = None,
        reward_buffer: np.ndarray | None = None,
        action_buffer: np.ndarray | None = None,
    ):
        if not isinstance(config, ArenaConfig):
            raise ValueError(f"config must be an ArenaConfig, got {type(config).__name__}")
        if isinstance(arena_count, bool) or not isinstance(arena_count, (int, np.integer)) or arena_count < 1:
            raise ValueError(f"arena_count must be a positive int, got {arena_count!r}")
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or not 0 <= seed < 2**31:
            raise ValueError(f"seed must be an int in [0, 2**31), got {seed!r}")
        if isinstance(first_arena, bool) or not isinstance(first_arena, (int, np.integer)) or first_arena < 0:
            raise ValueError(f"first_arena must be a non-negative int, got {first_arena!r}")
        self.config = config
        self.arena_count = int(arena_count)
        self.robot_count = config.robot_count
        self.task_count = config.task_count
        self.type_count = config.type_count
        self.seed = int(seed)
        self.first_arena = int(first_arena)
        self.device = wp.get_device(device)
        self.rows = self.arena_count * self.robot_count
        self.obs_dim = config.obs_dim
        self.episode_step = 0
        half = config.arena_size / 2.0
        self.bounds = (-half, -half, half, half)
        self._bounds = wp.vec4(*self.bounds)
        self._mode = _MODE_INDEX[config.mode]
        self._alloc(obs_buffer, reward_buffer, action_buffer)
        self._final_obs = np.zeros((self.rows, self.obs_dim), np.float32)
        self._truncated = np.zeros(self.rows, bool)
        self._terminated = np.zeros(self.rows, bool)
        wp.launch(spawn.seed_arenas, dim=self.arena_count, inputs=[self.seed, self.first_arena, self.arena_rng],
                  device=self.device)

    # Allocation ----------------------------------------------------------------------------
    def _alloc(self, obs_buffer, reward_buffer, action_buffer) -> None:
        c, A, R, T, O, K = self.config, self.arena_count, self.robot_count, self.task_count, self.config.obstacle_count, self.config.ray_count
        dev = self.device

        def zeros(shape, dtype):
            return wp.zeros(shape, dtype=dtype, device=dev)

        def const(values, dtype):
            return wp.array(np.asarray(values), dtype=dtype, device=dev)

        # Static model: per-type parameters and tables.
        self.type_speed = const(np.array(c.robot_speed, np.float32), float)
        self.type_turn_rate = const(np.radians(np.array(c.robot_turn_rate, np.float64)).astype(np.float32), float)
        self.col_reward = const(np.array(c.col_reward, np.float32), float)
        self.encoding = wp.array(encoding_table(c.encoding, c.type_count), dtype=float, device=dev)
        self.initial_task_label = const(np.array(c.initial_task_labels(), np.int32), wp.int32)
        full = c.ray_fov_deg >= 360.0
        if full:
            self.ray_first, self.ray_spacing = 0.0, 2.0 * math.pi / K
        elif K == 1:
            self.ray_first, self.ray_spacing = 0.0, 0.0
        else:
            fov = math.radians(c.ray_fov_deg)
            self.ray_first, self.ray_spacing = -fov / 2.0, fov / (K - 1)
        self._cast_rays = rays.cast_rays_kernel(K)
        self.ray_angles = (self.ray_first + self.ray_spacing * np.arange(K)).astype(np.float64)
        self.ray_cos = const(np.cos(self.ray_angles).astype(np.float32), float)
        self.ray_sin = const(np.sin(self.ray_angles).astype(np.float32), float)
        types = np.array(c.robot_types(), np.int32)
        self.robot_type = const(np.tile(types, (A, 1)), wp.int32)
        self.robot_radius = const(np.tile(np.array(c.robot_radius, np.float32)[types], (A, 1)), float)
        self.task_radius = const(np.full((A, T), c.task_radius, np.float32), float)
        # Changing state.
        self.arena_rng = zeros(A, wp.uint32)
        self.robot_pos = zeros((A, R), wp.vec2)
        self.robot_heading = zeros((A, R), float)
        self.robot_move = zeros((A, R), wp.vec2)
        self.robot_forward = zeros((A, R), float)
        self.robot_turn = zeros((A, R), float)
        self.robot_engaged = zeros((A, R), wp.int32)
        self.robot_engaged_since = zeros((A, R), wp.int32)
        self.robot_contact = zeros((A, R, T), wp.uint8)
        self.task_pos = zeros((A, T), wp.vec2)
        self.task_label = zeros((A, T), wp.int32)
        self.task_stage_start = zeros((A, T), wp.int32)
        self.obstacle_pos = zeros((A, O), wp.vec2)
        self.obstacle_radius = zeros((A, O), float)
        self.ray_dist = zeros((A, R, K), float)
        self.ray_tag = zeros((A, R, K), wp.int32)
        # Buffers shared with the caller.
        self.obs = self._wrap(obs_buffer, (self.rows, self.obs_dim), np.float32, "obs_buffer")
        self.reward = self._wrap(reward_buffer, (self.rows,), np.float32, "reward_buffer")
        self.actions = self._wrap(action_buffer, (self.rows,), np.int32, "action_buffer")
        self.obs_np, self.reward_np, self.actions_np = _view(self.obs), _view(self.reward), _view(self.actions)
        # Metric counters, accumulated across episodes.
        N = self.type_count
        self.m_reward = zeros(A, wp.float64)
        self.m_right = zeros((A, N), wp.int32)
        self.m_wrong = zeros((A, N), wp.int32)
        self.m_full = zeros(A, wp.int32)
        self.m_delay_sum = zeros((A, N), wp.float64)
        self.m_delay_count = zeros((A, N), wp.int32)
        self.m_wait_sum = zeros((A, N), wp.float64)
        self.m_wait_count = zeros((A, N), wp.int32)
        self.m_steps = zeros(A, wp.int32)
        self.spawn_failures = zeros(A, wp.int32)

    def _wrap(self, buffer, shape, dtype, name) -> wp.array:
        if buffer is None:
            return wp.zeros(shape, dtype=wp.dtype_from_numpy(np.dtype(dtype)), device=self.device)
        if not isinstance(buffer, np.ndarray) or buffer.shape != shape or buffer.dtype != dtype:
            got = (getattr(buffer, "shape", None), getattr(buffer, "dtype", type(buffer).__name__))
            raise ValueError(f"{name} must be a numpy {np.dtype(dtype).name} array of shape {shape}, got {got}")
        if not buffer.flags.c_contiguous:
            raise ValueError(f"{name} must be C-contiguous")
        if self.device.is_cpu:
            return wp.array(buffer, dtype=wp.dtype_from_numpy(np.dtype(dtype)), device=self.device, copy=False)
        raise ValueError(f"{name} can only be given for the cpu device, not {self.device}")

    # Episode control -----------------------------------------------------------------------
    def reset(self) -> np.ndarray:
        """Starts a new episode in every arena; returns the observations (a view, overwritten by `step`)."""
        self._spawn()
        self._observe()
        return self.obs_np

    def _spawn(self) -> None:
        self.episode_step = 0
        c = self.config
        wp.launch(spawn.spawn_arenas, dim=self.arena_count, device=self.device, inputs=[
            self._bounds, c.spawn_margin, c.obstacle_radius_range[0], c.obstacle_radius_range[1],
            self.initial_task_label, 0, self.arena_rng, self.obstacle_pos, self.obstacle_radius,
            self.task_pos, self.task_radius, self.task_label, self.task_stage_start, self.robot_pos,
            self.robot_heading, self.robot_radius, self.robot_engaged, self.robot_engaged_since,
            self.robot_forward, self.robot_turn, self.robot_contact, self.spawn_failures])

    def _observe(self) -> None:
        c, dim2 = self.config, (self.arena_count, self.robot_count)
        wp.launch(motion.write_self_obs, dim=dim2, device=self.device, inputs=[
            self.robot_type, self.robot_heading, self.robot_forward, self.robot_turn, self.encoding, self.obs])
        wp.launch(self._cast_rays, dim=dim2, device=self.device, inputs=[
            self._bounds, self.ray_cos, self.ray_sin, c.ray_length, c.ray_cast_radius, self.robot_pos, self.robot_heading, self.robot_radius,
            self.robot_engaged, self.obstacle_pos, self.obstacle_radius, self.task_pos, self.task_radius,
            self.task_label, c.encoding_width + c.motion_width, c.tag_count, self.ray_dist, self.ray_tag,
            self.obs])

    def step(self, actions=None):
        """Advances every arena by one step.

        actions: integer array [rows] with values in {0, 1, 2} (forward, left, right), or None
        when the caller already wrote them into `action_buffer`. Returns (obs, reward,
        terminated, truncated, info); obs and reward are views of the batch's buffers. After the
        last step of an episode `truncated` is True for every row, obs is the first
        observation of the next episode and info["final_obs"] holds the last one.
        """
        if actions is not None:
            self._set_actions(actions)
        elif not self._actions_valid(self.actions_np):
            self._set_actions(self.actions_np)
        c, dim2 = self.config, (self.arena_count, self.robot_count)
        wp.launch(motion.apply_actions, dim=dim2, device=self.device, inputs=[
            self.actions, self.robot_type, self.robot_engaged, self.type_speed, self.type_turn_rate, c.dt,
            self.robot_heading, self.robot_move, self.robot_turn])
        wp.launch(collision.resolve_collisions, dim=self.arena_count, device=self.device, inputs=[
            self._bounds, self.robot_move, self.robot_radius, self.obstacle_pos, self.obstacle_radius,
            self.task_pos, self.task_radius, self.robot_pos, self.robot_forward])
        wp.launch(tasks.update_tasks, dim=self.arena_count, device=self.device, inputs=[
            self._mode, c.reward_right, c.reward_wrong, self.col_reward, c.col_reward_wrong,
            c.contact_tolerance, c.spawn_margin, self._bounds, self.episode_step, self.initial_task_label,
            self.robot_type, self.robot_pos, self.robot_radius, self.obstacle_pos, self.obstacle_radius,
            self.task_radius, self.arena_rng, self.task_pos, self.task_label, self.task_stage_start,
            self.robot_engaged, self.robot_engaged_since, self.robot_contact, self.reward, self.m_reward,
            self.m_right, self.m_wrong, self.m_full, self.m_delay_sum, self.m_delay_count, self.m_wait_sum,
            self.m_wait_count, self.m_steps, self.spawn_failures])
        self.episode_step += 1
        self._observe()
        info = {}
        truncated = self.episode_step >= c.episode_length
        self._truncated[:] = truncated
        if truncated:
            np.copyto(self._final_obs, self.obs_np)
            info["final_obs"] = self._final_obs
            self._spawn()
            self._observe()
        return self.obs_np, self.reward_np, self._terminated, self._truncated, info

    def _actions_valid(self, actions: np.ndarray) -> bool:
        return actions.size == 0 or (int(actions.min()) >= 0 and int(actions.max()) <= 2)

    def _set_actions(self, actions) -> None:
        actions = np.asarray(actions)
        if actions.shape != (self.rows,):
            raise ValueError(f"actions must have shape ({self.rows},) = arena_count * robot_count, got {actions.shape}")
        if not np.issubdtype(actions.dtype, np.integer):
            raise ValueError(f"actions must have an integer dtype, got {actions.dtype}")
        if not self._actions_valid(actions):
            bad = actions[(actions < 0) | (actions > 2)][0]
            raise ValueError(f"actions must be in {{0, 1, 2}} (forward, left, right), got {bad}")
        if actions is not self.actions_np:
            np.copyto(self.actions_np, actions, casting="unsafe")

    # Read-outs -----------------------------------------------------------------------------
    def state(self) -> dict[str, np.ndarray]:
        """Views (no copies) of the current state; positions in metres, headings in radians."""
        return {
            "robot_pos": _view(self.robot_pos),
            "robot_heading": _view(self.robot_heading),
            "robot_type": _view(self.robot_type),
            "robot_engaged": _view(self.robot_engaged),
            "robot_radius": _view(self.robot_radius),
            "task_pos": _view(self.task_pos),
            "task_label": _view(self.task_label),
            "task_radius": _view(self.task_radius),
            "obstacle_pos": _view(self.obstacle_pos),
            "obstacle_radius": _view(self.obstacle_radius),
            "ray_dist": _view(self.ray_dist),
            "ray_tag": _view(self.ray_tag),
            "arena_bounds": np.array(self.bounds, np.float32),
        }

    def metrics(self, reset: bool = False) -> dict[str, np.ndarray]:
        """Per-arena counters since construction or the last `metrics(reset=True)`.

        cum_reward [A]; right, wrong [A, N] interactions by task label; task_completion [A]
        (= sum of right, the paper's arithmetic); full_completions [A] (whole het tasks, seq
        chains, col tasks); interaction_delay [A, N] mean steps from a stage becoming active to
        its completion (NaN where none completed); waiting [A, N] mean steps an engaged robot
        of each type waited in col (NaN where none); steps [A].
        """
        right = _view(self.m_right).astype(np.int64)
        delay_count = _view(self.m_delay_count)
        wait_count = _view(self.m_wait_count)
        with np.errstate(invalid="ignore", divide="ignore"):
            delay = np.where(delay_count > 0, _view(self.m_delay_sum) / np.maximum(delay_count, 1), np.nan)
            waiting = np.where(wait_count > 0, _view(self.m_wait_sum) / np.maximum(wait_count, 1), np.nan)
        out = {
            "cum_reward": _view(self.m_reward).copy(),
            "right": right,
            "wrong": _view(self.m_wrong).astype(np.int64),
            "task_completion": right.sum(axis=1),
            "full_completions": _view(self.m_full).astype(np.int64),
            "interaction_delay": delay,
            "interaction_count": delay_count.astype(np.int64),
            "waiting": waiting,
            "waiting_count": wait_count.astype(np.int64),
            "steps": _view(self.m_steps).astype(np.int64),
            "spawn_failures": _view(self.spawn_failures).astype(np.int64),
        }
        if reset:
            for array in (self.m_reward, self.m_right, self.m_wrong, self.m_full, self.m_delay_sum,
                          self.m_delay_count, self.m_wait_sum, self.m_wait_count, self.m_steps):
                array.zero_()
        return out
