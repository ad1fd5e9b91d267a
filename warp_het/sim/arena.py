"""ArenaBatch: many independent arenas stepped together by the Warp kernels in `kernels/`.

One step is one decision: `config.decision_period` (k) physics steps of three launches over all
arenas each — actions -> requested moves (A x R), collisions (A), task logic + counters +
respawns (A) — then the observation: own-motion features (A x R), rays or grid (A x R). Each launch
takes the batch's `ArenaModel` (static), `ArenaState` (changing) and / or `ArenaMetrics`
(counters) plus that step's inputs and outputs. Each arena counts its own episode step
in physics steps (`state.episode_step`); an arena whose step reaches the episode length is truncated and
re-spawned inside `step` (one masked spawn launch). Without `episode_offsets` every arena starts
at step 0 and all end together; with them the arenas' first episodes start at staggered steps.
"""

from __future__ import annotations

import os
import warnings

import numpy as np
import warp as wp

from warp_het.sim import model as sim_model
from warp_het.sim.config import ArenaConfig
from warp_het.validation import check_int

from kernels import collision, grid, motion, rays, spawn, tasks

# Warp views of output / action buffers, kept per data pointer; past this many the cache restarts.
_WRAPPER_CACHE_SIZE = 4096

GRID_NATIVE_ENV = "WARP_HET_GRID_NATIVE"
"""Environment switch of the grid sensor's native wall ranges (kernels/grid_band.cpp): `0` (or
`false`, `off`, `no`) launches the plain Warp walk without trying the native code; unset, empty or
`1` (`true`, `on`, `yes`) tries it. Read once per process, at the first grid batch."""
_NATIVE_WORDS = {"1": True, "true": True, "on": True, "yes": True, "": True,
                 "0": False, "false": False, "off": False, "no": False}
_grid_writers: list = []
"""[kernel] once `grid_writer()` has chosen this process's grid kernel."""


def grid_writer():
    """The grid kernel every grid batch of this process launches (chosen once): kernels/grid.py's
    `write_grid_kernel()` with the native wall ranges of kernels/grid_band.cpp, compiled and loaded
    here; or, where GRID_NATIVE_ENV is 0 or that code does not compile or load (one RuntimeWarning
    naming the switch), `write_grid_kernel(None)`, the plain Warp walk (the same cells, slower)."""
    if not _grid_writers:
        _grid_writers.append(_choose_grid_writer())
    return _grid_writers[0]


def _choose_grid_writer():
    word = os.environ.get(GRID_NATIVE_ENV, "").strip().lower()
    if word not in _NATIVE_WORDS:
        raise ValueError(f"{GRID_NATIVE_ENV} must be 1 or 0 (true/false, on/off, yes/no), got "
                         f"{os.environ[GRID_NATIVE_ENV]!r}")
    if not _NATIVE_WORDS[word]:
        return grid.write_grid_kernel(None)
    try:
        kernel = grid.write_grid_kernel(grid.BAND_SOURCE)
        wp.load_module(kernel.module, device=sim_model.DEVICE)
        return kernel
    except Exception as error:  # a compile error (a Warp release that changed its C++ types), a missing file, ...
        reason = " ".join(str(error).split())[:200] or type(error).__name__
        warnings.warn(f"warp_het: the grid sensor's native wall ranges (kernels/grid_band.cpp) did not compile "
                      f"({reason}); the grid uses the plain Warp walk instead (the same cells, slower); "
                      f"{GRID_NATIVE_ENV}=0 chooses it without trying", RuntimeWarning, stacklevel=4)
        return grid.write_grid_kernel(None)


class ArenaBatch:
    """`arena_count` arenas of one `ArenaConfig`, on the CPU (Warp's CPU backend).

    Observations are float32 [arena_count * robot_count, obs_width], row `a * robot_count + r`
    is robot r of arena a (`layout.to_dense(obs)`: the policy's input, [rows, obs_dim]; they are
    the same for the rays, and packed cell codes for the grid, warp_het/obs_layout.py); actions are
    integers of the same row order. Arena a's random stream
    is keyed by (seed, first_arena + a), so a batch holding arenas 8..15 of a run reproduces
    exactly those arenas of a batch holding 0..15.

    Episodes: each arena ends its episode when its own step reaches `config.episode_length`
    and is re-spawned at step 0. `episode_offsets` (default off): `reset()` starts arena a at
    step `model.episode_offsets(seed, first_arena + a, ...)` in [0, episode_length) — a hash of
    (seed, global arena id), so a split batch staggers its arenas like the whole one — making
    its first episode shorter and the arenas' ends spread out (training batches use it; see
    `EnvRunner`); off, every arena starts at 0 and the whole batch ends in the same step.

    Outputs: `step`, `reset` and `observe` write observations (and `step` rewards) into the
    arrays given as `obs_out` / `reward_out` (e.g. this step's slice of a shared rollout
    memory), or, when none is given, into the batch's own buffers `obs_np` (float32
    [rows, obs_width]) and `reward_np` (float32 [rows]), which later calls overwrite.

    Data: `model` (ArenaModel), `sim_state` (ArenaState) and `sim_metrics` (ArenaMetrics) are
    the Warp structs the kernels take; `state_dict()` / `load_state_dict()` save and restore
    the changing part.
    """

    def __init__(self, config: ArenaConfig, arena_count: int, seed: int = 0, first_arena: int = 0,
                 episode_offsets: bool = False):
        if not isinstance(config, ArenaConfig):
            raise ValueError(f"config must be an ArenaConfig, got {type(config).__name__}")
        sim_model.init_warp_on_cpu()  # before this batch's first Warp call: quiet, once per process
        self.config = config
        self.arena_count = check_int("arena_count", arena_count, 1)
        self.seed = check_int("seed", seed, 0, 2**31)
        self.first_arena = check_int("first_arena", first_arena, 0)
        self.robot_count = config.robot_count
        self.task_count = config.task_count
        self.type_count = config.type_count
        self.rows = self.arena_count * self.robot_count
        self.obs_dim = config.obs_dim
        """Width of the policy's input vector (Table II's 8,010 for a 3-type grid)."""
        self.layout = config.obs_layout
        """How a row is stored (warp_het/obs_layout.py): dense for rays, packed cell codes for the grid."""
        self.obs_width = self.layout.width
        """float32 words per stored observation row (obs_dim for rays, 410 for a 3-type grid)."""
        if not isinstance(episode_offsets, (bool, np.bool_)):
            raise ValueError(f"episode_offsets must be a bool, got {episode_offsets!r}")
        self.episode_offsets = bool(episode_offsets)
        half = config.arena_size / 2.0
        self.bounds = (-half, -half, half, half)
        self.ray_angles = sim_model.ray_angles(config)
        """float64 [K] ray angles [rad] relative to the heading."""
        self.model = sim_model.build_model(config, self.arena_count)
        self.sim_state = sim_model.build_state(config, self.arena_count)
        self.sim_metrics = sim_model.build_metrics(config, self.arena_count)
        self._cast_rays = rays.cast_rays_kernel(config.ray_count)
        self._grid = config.sensor == "grid"  # then the rays are not cast (state ray_* stay as they were)
        self._write_grid = grid_writer() if self._grid else None
        """The grid kernel (`grid_writer()`: native wall ranges, or the plain walk where they do not compile)."""
        self._grid_owner = wp.empty((self.rows, config.grid_cell_count + 1) if self._grid else (0, 0),
                                    dtype=wp.uint8, device=sim_model.DEVICE)
        """Grid scratch [rows, cells + 1]: which thing holds each set cell (kernels/grid.py); never zeroed."""
        self._grid_things = wp.empty((arena_count, config.obstacle_count + config.robot_count + config.task_count)
                                     if self._grid else (0, 0), dtype=wp.vec4, device=sim_model.DEVICE)
        """Grid scratch [arenas, things]: each disc's (x, y, radius, tag), packed per observation (kernels/grid.py)."""
        self._grid_held = wp.empty((self.rows, grid.GRID_HELD_CAP) if self._grid else (0, 0), dtype=wp.uint16,
                                   device=sim_model.DEVICE)
        """Grid scratch [rows, GRID_HELD_CAP]: the wall band's cells a disc holds (kernels/grid.py)."""
        self.obs_np = np.zeros((self.rows, self.obs_width), np.float32)
        self.reward_np = np.zeros(self.rows, np.float32)
        self._actions = np.zeros(self.rows, np.int32)
        self._final_obs = np.zeros((self.rows, self.obs_width), np.float32)
        self._truncated = np.zeros(self.rows, bool)
        self._terminated = np.zeros(self.rows, bool)
        self._wrappers: dict[tuple, wp.array] = {}
        period = config.decision_period
        # Offsets are whole decisions, so every episode ends on a decision (k = 1: as before).
        offsets = (sim_model.episode_offsets(self.seed, self.first_arena, self.arena_count,
                                             config.episode_length // period) * np.int32(period)
                   if self.episode_offsets else np.zeros(self.arena_count, np.int32))
        self._start_reset = wp.array(offsets, dtype=wp.int32, device=sim_model.DEVICE)
        """[A] step each arena starts at in `reset()` (its offset, or 0)."""
        self._start_zero = wp.zeros(self.arena_count, dtype=wp.int32, device=sim_model.DEVICE)
        """[A] step an auto-reset starts at (0)."""
        self._step_reward = wp.zeros(self.rows, dtype=wp.float32, device=sim_model.DEVICE)
        """[rows] one physics step's reward when decision_period > 1 (summed into the decision's)."""
        self._episode_step_np = self.sim_state.episode_step.numpy()  # a view: the kernels' counter
        self._launch(spawn.seed_arenas, self.arena_count, self.seed, self.first_arena, self.sim_state)

    # Buffers -------------------------------------------------------------------------------
    def _wrap(self, array: np.ndarray, codes: str = "") -> wp.array:
        """A Warp view of a checked C-contiguous numpy array, cached by (pointer, shape, dtype);
        with `codes="bytes"`, the uint8 [rows, cells] view of the cell codes of packed rows
        `array`.

        The view does not own or keep alive the memory: it is only launched while `array`
        (or a later array with the same pointer, shape and dtype, i.e. the same memory) is
        held by the caller, so a fixed set of buffers costs one dict lookup per step.
        """
        key = (array.ctypes.data, array.shape, array.dtype.str, codes)
        wrapped = self._wrappers.get(key)
        if wrapped is None:
            if len(self._wrappers) >= _WRAPPER_CACHE_SIZE:
                self._wrappers.clear()
            if codes:
                wrapped = wp.array(ptr=array.ctypes.data + self.layout.code_offset, dtype=wp.uint8,
                                   shape=(self.rows, self.layout.cells), strides=(array.strides[0], 1),
                                   device=sim_model.DEVICE)
            else:
                wrapped = wp.array(ptr=array.ctypes.data, dtype=wp.dtype_from_numpy(array.dtype), shape=array.shape,
                                   device=sim_model.DEVICE)
            self._wrappers[key] = wrapped
        return wrapped

    def _out(self, array, name: str, shape: tuple[int, ...], default: np.ndarray) -> np.ndarray:
        if array is None:
            return default
        if (not isinstance(array, np.ndarray) or array.shape != shape or array.dtype != np.float32
                or not array.flags.c_contiguous or not array.flags.writeable):
            got = (f"{type(array).__name__}" if not isinstance(array, np.ndarray) else
                   f"{array.dtype} {array.shape}" + ("" if array.flags.c_contiguous else " not C-contiguous")
                   + ("" if array.flags.writeable else " read-only"))
            raise ValueError(f"{name} must be a writeable C-contiguous float32 numpy array of shape {shape}, "
                             f"got {got}")
        return array

    @staticmethod
    def _launch(kernel, dim, *inputs) -> None:
        wp.launch(kernel, dim=dim, inputs=list(inputs), device=sim_model.DEVICE)

    # Episode control -----------------------------------------------------------------------
    @property
    def episode_step(self) -> np.ndarray:
        """int32 [A] (a copy): each arena's index of its next step in its episode."""
        return self._episode_step_np.copy()

    def reset(self, obs_out: np.ndarray | None = None) -> np.ndarray:
        """Starts a new episode in every arena (at its offset with `episode_offsets`, else at
        step 0); returns its first observation (`obs_out`, or the batch's own `obs_np`)."""
        obs = self._out(obs_out, "obs_out", (self.rows, self.obs_width), self.obs_np)
        self._launch(spawn.spawn_arenas, self.arena_count, self.model, 0, self._start_reset, self.sim_state,
                     self.sim_metrics)
        self._observe(obs)
        return obs

    def observe(self, obs_out: np.ndarray | None = None) -> np.ndarray:
        """Writes the observation of the current state (e.g. after `load_state_dict`) into
        `obs_out` or `obs_np` and returns it; recomputes the rays, changes nothing else."""
        obs = self._out(obs_out, "obs_out", (self.rows, self.obs_width), self.obs_np)
        self._observe(obs)
        return obs

    def _observe(self, obs: np.ndarray, from_step: int = 0) -> None:
        """Observations of the arenas whose episode step is >= from_step (0: all) into obs."""
        dim2, obs_wp = (self.arena_count, self.robot_count), self._wrap(obs)
        self._launch(motion.write_self_obs, dim2, self.model, self.sim_state, from_step, obs_wp)
        if self._grid:
            # The grid kernel writes only the set cells: zero the code bytes of the rows it writes.
            vector = self.layout.vector
            if from_step:
                obs.reshape(self.arena_count, self.robot_count, -1)[
                    self._episode_step_np >= from_step, :, vector:] = 0.0
            else:
                obs[:, vector:] = 0.0
            self._launch(grid.pack_things, self._grid_things.shape, self.model, self.sim_state, self._grid_things)
            self._launch(self._write_grid, dim2, self.model, self.sim_state, self._grid_things, from_step,
                         self._wrap(obs, "bytes"), self._grid_owner, self._grid_held)
        else:
            self._launch(self._cast_rays, dim2, self.model, self.sim_state, from_step, obs_wp)

    def step(self, actions, obs_out: np.ndarray | None = None, reward_out: np.ndarray | None = None):
        """Advances every arena by one decision: `config.decision_period` physics steps with the
        same actions, then one observation.

        A decision's reward is the sum of its physics steps' rewards; the counters (`metrics`)
        and the episode clock count physics steps. A budget of agent-steps counted in calls of
        `step` (rows x calls) therefore counts decisions, as ML-Agents' `max_steps` does.

        actions: integers [rows] in {0, 1, 2} (forward, left, right); a C-contiguous int32
        array is read in place, anything else is copied. obs_out (float32 [rows, obs_width]) and
        reward_out (float32 [rows]): C-contiguous arrays the step writes into, or None for the
        batch's own `obs_np` / `reward_np`. Returns (obs, reward, terminated, truncated, info)
        with obs and reward those arrays. `truncated` (bool [rows], batch-owned) is True for the
        rows of the arenas whose episode ended with this step; their rows of obs are the first
        observation of their next episode. When any arena ended, info["final_obs"] (a
        batch-owned float32 [rows, obs_width], overwritten at the next episode end) holds the last
        observation of the finished episodes in those arenas' rows (only those rows are
        computed: its other rows hold older observations, not to be used).
        """
        action_array = self._check_actions(actions)
        obs = self._out(obs_out, "obs_out", (self.rows, self.obs_width), self.obs_np)
        reward = self._out(reward_out, "reward_out", (self.rows,), self.reward_np)
        dim2 = (self.arena_count, self.robot_count)
        actions_wp, reward_wp = self._wrap(action_array), self._wrap(reward)
        period = self.config.decision_period
        # k = 1: the step's reward is the decision's; else each step's goes to a scratch array
        # and update_tasks sums them into the decision's.
        step_reward = reward_wp if period == 1 else self._step_reward
        for _ in range(period):
            self._launch(motion.apply_actions, dim2, self.model, actions_wp, self.sim_state)
            self._launch(collision.resolve_collisions, self.arena_count, self.model, self.sim_state)
            self._launch(tasks.update_tasks, self.arena_count, self.model, self.sim_state, self.sim_metrics,
                         step_reward, reward_wp)
        length = self.config.episode_length
        ended = self._episode_step_np >= length
        self._truncated.reshape(self.arena_count, self.robot_count)[:] = ended[:, None]
        info = {}
        if ended.any():
            self._observe(self._final_obs, from_step=length)  # only the arenas that ended
            info["final_obs"] = self._final_obs
            self._launch(spawn.spawn_arenas, self.arena_count, self.model, length, self._start_zero, self.sim_state,
                         self.sim_metrics)
        self._observe(obs)
        return obs, reward, self._terminated, self._truncated, info

    def _check_actions(self, actions) -> np.ndarray:
        """The actions as a C-contiguous int32 [rows] array (the caller's, or a copy), validated."""
        actions = np.asarray(actions)
        if actions.shape != (self.rows,):
            raise ValueError(f"actions must have shape ({self.rows},) = arena_count * robot_count, got {actions.shape}")
        if not np.issubdtype(actions.dtype, np.integer):
            raise ValueError(f"actions must have an integer dtype, got {actions.dtype}")
        if actions.size and (int(actions.min()) < 0 or int(actions.max()) > 2):
            bad = actions[(actions < 0) | (actions > 2)][0]
            raise ValueError(f"actions must be in {{0, 1, 2}} (forward, left, right), got {bad}")
        if actions.dtype == np.int32 and actions.flags.c_contiguous:
            return actions
        np.copyto(self._actions, actions, casting="unsafe")
        return self._actions

    # Checkpoints ---------------------------------------------------------------------------
    def state_dict(self) -> dict[str, np.ndarray]:
        """Copies of everything that changes while stepping: every `state.<member>` of the
        ArenaState (each arena's step in `state.episode_step`, int32 [A]) and every
        `metrics.<member>` counter.

        The static model is not included (it follows from the config); observations are not
        included (they are a function of the state: `observe()`).
        """
        return sim_model.save_arrays(sim_model.checkpoint_arrays(self.sim_state, self.sim_metrics))

    def load_state_dict(self, state: dict) -> None:
        """Restores a `state_dict()` of a batch with the same config and arena count.

        A state dict of the batch-wide episode clock (before per-arena episodes) has one int
        `episode_step` instead of `state.episode_step`: every arena gets that step.
        Raises ValueError naming any missing or unexpected entry, or one of the wrong shape or
        dtype, or an episode step outside [0, episode_length) or not on a decision, before anything is changed. Then
        recomputes the current observation into `obs_np` (the next `step` continues exactly as
        the saved batch would have).
        """
        if not isinstance(state, dict):
            raise ValueError(f"state_dict must be a dict, got {type(state).__name__}")
        arrays = sim_model.checkpoint_arrays(self.sim_state, self.sim_metrics)
        length = self.config.episode_length
        if "episode_step" in state and "state.episode_step" not in state:  # the batch-wide clock
            step = np.asarray(state["episode_step"])
            if (step.size != 1 or not np.issubdtype(step.dtype, np.integer)
                    or not 0 <= int(step.reshape(-1)[0]) < length):
                raise ValueError(f"state_dict['episode_step'] must be one int in [0, {length}), "
                                 f"got {state['episode_step']!r}")
            state = {k: v for k, v in state.items() if k != "episode_step"}
            state["state.episode_step"] = np.full(self.arena_count, int(step.reshape(-1)[0]), np.int32)
        missing = sorted(set(arrays) - set(state))
        unexpected = sorted(set(state) - set(arrays))
        if missing or unexpected:
            raise ValueError(f"state_dict does not match this batch: missing {missing}, unexpected {unexpected}")
        steps = state["state.episode_step"]
        if isinstance(steps, np.ndarray) and steps.size and not ((steps >= 0) & (steps < length)).all():
            raise ValueError(f"state_dict['state.episode_step'] must be in [0, {length}), got {steps!r}")
        period = self.config.decision_period
        if (isinstance(steps, np.ndarray) and steps.size and np.issubdtype(steps.dtype, np.integer)
                and (steps % period).any()):
            raise ValueError(f"state_dict['state.episode_step'] must be multiples of decision_period {period} "
                             f"(a decision boundary), got {steps!r}")
        sim_model.load_arrays(arrays, {name: state[name] for name in arrays}, "state_dict")
        self.observe()

    # Read-outs -----------------------------------------------------------------------------
    def state(self) -> dict[str, np.ndarray]:
        """numpy views (no copies) of the current state's CPU arrays: writing into them changes
        the state the next launch sees. Positions [m] (vec2 as [..., 2]), headings [rad]."""
        s, m = self.sim_state, self.model
        return {
            "robot_pos": s.robot_pos.numpy(),
            "robot_heading": s.robot_heading.numpy(),
            "robot_type": m.robot_type.numpy(),
            "robot_engaged": s.robot_engaged.numpy(),
            "robot_radius": m.robot_radius.numpy(),
            "task_pos": s.task_pos.numpy(),
            "task_label": s.task_label.numpy(),
            "task_radius": m.task_radius.numpy(),
            "obstacle_pos": s.obstacle_pos.numpy(),
            "obstacle_radius": s.obstacle_radius.numpy(),
            "ray_dist": s.ray_dist.numpy(),
            "ray_tag": s.ray_tag.numpy(),
            "arena_bounds": np.array(self.bounds, np.float32),
        }

    def metrics(self, reset: bool = False) -> dict[str, np.ndarray]:
        """Per-arena counters since construction or the last `metrics(reset=True)` (copies).

        cum_reward [A]; right, wrong [A, N] interactions by task label; task_completion [A]
        (= sum of right, the paper's arithmetic); full_completions [A] (whole het tasks, seq
        chains, col tasks); interaction_delay [A, N] mean steps from a stage becoming active to
        its completion (NaN where none completed); waiting [A, N] mean steps an engaged robot
        of each type waited in col (NaN where none); steps [A] physics steps; decisions [A]
        (= steps / decision_period: `step` calls); spawn_failures [A] (never reset). Delays and
        waiting count physics steps (times `config.dt` in seconds).
        """
        m = self.sim_metrics
        right = m.right.numpy().astype(np.int64)
        delay_count = m.delay_count.numpy()
        wait_count = m.wait_count.numpy()
        with np.errstate(invalid="ignore", divide="ignore"):
            delay = np.where(delay_count > 0, m.delay_sum.numpy() / np.maximum(delay_count, 1), np.nan)
            waiting = np.where(wait_count > 0, m.wait_sum.numpy() / np.maximum(wait_count, 1), np.nan)
        out = {
            "cum_reward": m.cum_reward.numpy().copy(),
            "right": right,
            "wrong": m.wrong.numpy().astype(np.int64),
            "task_completion": right.sum(axis=1),
            "full_completions": m.full_completions.numpy().astype(np.int64),
            "interaction_delay": delay,
            "interaction_count": delay_count.astype(np.int64),
            "waiting": waiting,
            "waiting_count": wait_count.astype(np.int64),
            "steps": m.steps.numpy().astype(np.int64),
            # metrics(reset=True) runs between decisions, so steps is a whole number of decisions.
            "decisions": m.steps.numpy().astype(np.int64) // self.config.decision_period,
            "spawn_failures": m.spawn_failures.numpy().astype(np.int64),
        }
        if reset:
            for name in sim_model.RESETTABLE_METRICS:
                getattr(m, name).zero_()
        return out
