"""Standard RL interfaces over `ArenaBatch`.

- `HetArenaParallelEnv`: a PettingZoo `ParallelEnv` of ONE arena; one agent per robot
  (`robot_A_0`, ..., names from `ArenaConfig.robot_names()`), `Discrete(3)` actions (forward,
  left, right), one `Box` observation per agent. Episodes end by truncation after
  `config.episode_length` steps; then `agents` is empty until `reset()`.
- `HetArenaVectorEnv`: a gymnasium `VectorEnv` where every robot of every arena is one
  sub-environment (`num_envs = arena_count * robot_count`, rows in `ArenaBatch` order: robot r
  of arena a is row `a * robot_count + r`), so single-agent PPO code (CleanRL style) trains the
  shared policy directly. Autoreset is same-step (`AutoresetMode.SAME_STEP`): at the end of an
  episode the returned observation is already the next episode's first, and the last one is in
  ``infos["final_obs"]`` (object array of rows, mask ``infos["_final_obs"]``), as in gymnasium
  1.x's `SyncVectorEnv` with same-step autoreset.
- Importing this module registers ``"warp_het/Arena-v0"`` with a `vector_entry_point`:
  ``gymnasium.make_vec("warp_het/Arena-v0", num_envs=24, types=2, episode_length=200)``
  (num_envs must be a multiple of the robots per arena; `arena_count=` may be given instead).

Observation bounds (`observation_bounds`), per index block of `config.obs_dim`:
type encoding [-1, 1] (one space for every encoding), forward velocity fraction
[-FORWARD_LIMIT, FORWARD_LIMIT], turn [-1, 1], sin/cos heading [-1, 1], ray one-hot tags,
no-hit flags and normalised distances [0, 1]. The forward feature is the achieved fraction of
the requested move; collision sliding makes it leave [0, 1] a little (seen: -0.16 .. 1.004), so
its bound is wider, and the envs clip it to the bound as a guard so observations always lie
in the space (values inside the bound are never changed).

Both envs copy observations, rewards and flags out of the batch (the batch reuses its buffers),
unless `HetArenaVectorEnv(copy=False)`. `render()` draws the batch's current state: right after
the last step of an episode that is already the auto-reset start of the next one (ArenaBatch
keeps only the final observation, not the final state).
"""

from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space
from pettingzoo import ParallelEnv

from warp_het.sim import presets
from warp_het.sim.config import ArenaConfig

ENV_ID = "warp_het/Arena-v0"
RENDER_MODES = ("rgb_array",)
RENDER_FPS = 10
FORWARD_LIMIT = 2.0
"""Bound of the forward-velocity feature: |achieved / requested forward move| <= this."""

__all__ = [
    "ENV_ID",
    "FORWARD_LIMIT",
    "HetArenaParallelEnv",
    "HetArenaVectorEnv",
    "make_vector_env",
    "observation_bounds",
    "observation_space",
]


def _arena_batch_cls():
    from warp_het.sim.arena import ArenaBatch  # imports warp

    return ArenaBatch


def observation_bounds(config: ArenaConfig) -> tuple[np.ndarray, np.ndarray]:
    """(low, high) float32 [obs_dim] of one robot's observation; layout as in `ArenaConfig.obs_dim`."""
    if not isinstance(config, ArenaConfig):
        raise ValueError(f"config must be an ArenaConfig, got {type(config).__name__}")
    E, M = config.encoding_width, config.motion_width
    low = np.zeros(config.obs_dim, np.float32)
    high = np.ones(config.obs_dim, np.float32)
    low[:E] = -1.0  # ste is +-1, ohe 0/1, none 0: one space shared by every encoding
    low[E:E + M] = -1.0  # forward, turn, sin, cos
    low[E], high[E] = -FORWARD_LIMIT, FORWARD_LIMIT
    return low, high  # rays: one-hot tag, no-hit flag, distance / ray_length, all in [0, 1]


def observation_space(config: ArenaConfig) -> spaces.Box:
    """The Box of one robot's observation."""
    low, high = observation_bounds(config)
    return spaces.Box(low=low, high=high, shape=(config.obs_dim,), dtype=np.float32)


def _check_seed(seed) -> int:
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or not 0 <= seed < 2**31:
        raise ValueError(f"seed must be an int in [0, 2**31), got {seed!r}")
    return int(seed)


def _check_render_mode(render_mode) -> None:
    if render_mode is not None and render_mode not in RENDER_MODES:
        raise ValueError(f"render_mode must be None or one of {list(RENDER_MODES)}, got {render_mode!r}")


def _default_config(config) -> ArenaConfig:
    if config is None:
        return ArenaConfig()
    if not isinstance(config, ArenaConfig):
        raise ValueError(f"config must be an ArenaConfig or None, got {type(config).__name__}")
    return config


def _guard_forward(obs: np.ndarray, column: int) -> None:
    """Clips the forward feature into its bound, in place (a no-op for in-range values)."""
    f = obs[:, column]
    if f.size and (f.min() < -FORWARD_LIMIT or f.max() > FORWARD_LIMIT):
        np.clip(f, -FORWARD_LIMIT, FORWARD_LIMIT, out=f)


def _render(batch, config: ArenaConfig, arena: int, title: str) -> np.ndarray:
    from warp_het.sim.render import render_arena

    return render_arena(batch.state(), arena=arena, labels=config.type_names, title=title,
                        ray_angles=getattr(batch, "ray_angles", None))


# PettingZoo ---------------------------------------------------------------------------------
class HetArenaParallelEnv(ParallelEnv):
    """PettingZoo ParallelEnv of one arena; agents are the arena's robots.

    reset(seed=s) rebuilds the arena with seed s (same seed, same episode); reset() without a
    seed starts the next episode of the current random stream. Each step needs an action for
    every live agent. infos[agent] = {"type": "A", "type_index": 0}. The arena's counters are
    in `metrics()` (they restart when a seed is given to reset).
    """

    metadata = {"render_modes": list(RENDER_MODES), "name": "warp_het_arena_v0", "is_parallelizable": True,
                "render_fps": RENDER_FPS}

    def __init__(self, config: ArenaConfig | None = None, seed: int = 0, render_mode: str | None = None):
        self.config = _default_config(config)
        self._seed = _check_seed(seed)
        _check_render_mode(render_mode)
        self.render_mode = render_mode
        self.possible_agents = self.config.robot_names()
        self.agents = []
        self._types = self.config.robot_types()
        self._type_names = [self.config.type_names[t] for t in self._types]
        self._observation_spaces = {a: observation_space(self.config) for a in self.possible_agents}
        self._action_spaces = {a: spaces.Discrete(3) for a in self.possible_agents}
        self._forward_column = self.config.encoding_width
        self._actions = np.zeros(self.config.robot_count, np.int32)
        self._episode_reward = 0.0
        self.batch = _arena_batch_cls()(self.config, 1, seed=self._seed)
        self._needs_reset = True

    def observation_space(self, agent):
        try:
            return self._observation_spaces[agent]
        except KeyError:
            raise KeyError(f"unknown agent {agent!r}; agents are {self.possible_agents}") from None

    def action_space(self, agent):
        try:
            return self._action_spaces[agent]
        except KeyError:
            raise KeyError(f"unknown agent {agent!r}; agents are {self.possible_agents}") from None

    def _obs_dict(self, obs: np.ndarray) -> dict[str, np.ndarray]:
        obs = np.array(obs, dtype=np.float32, copy=True)
        _guard_forward(obs, self._forward_column)
        return {agent: obs[i] for i, agent in enumerate(self.possible_agents)}

    def _infos(self) -> dict[str, dict[str, Any]]:
        return {agent: {"type": self._type_names[i], "type_index": self._types[i]}
                for i, agent in enumerate(self.possible_agents)}

    def reset(self, seed: int | None = None, options: dict | None = None):
        if self.batch is None:
            raise RuntimeError("the environment is closed")
        if seed is not None:
            self._seed = _check_seed(seed)
            self.batch = _arena_batch_cls()(self.config, 1, seed=self._seed)
        obs = self.batch.reset()
        self.agents = self.possible_agents[:]
        self._episode_reward = 0.0
        self._needs_reset = False
        return self._obs_dict(obs), self._infos()

    def step(self, actions: dict):
        if self.batch is None:
            raise RuntimeError("the environment is closed")
        if self._needs_reset or not self.agents:
            raise RuntimeError("the episode is over (or never started): call reset() before step()")
        if not isinstance(actions, dict):
            raise ValueError(f"actions must be a dict agent -> action, got {type(actions).__name__}")
        unknown = sorted(set(actions) - set(self.possible_agents), key=str)
        if unknown:
            raise ValueError(f"actions for unknown agents {unknown}; agents are {self.agents}")
        missing = [a for a in self.agents if a not in actions]
        if missing:
            raise ValueError(f"actions are missing for live agents {missing}")
        for i, agent in enumerate(self.possible_agents):
            value = np.asarray(actions[agent])
            if value.shape != () or not np.issubdtype(value.dtype, np.integer) or not 0 <= int(value) <= 2:
                raise ValueError(f"action of {agent} must be an int in {{0, 1, 2}} (forward, left, right), "
                                 f"got {actions[agent]!r}")
            self._actions[i] = int(value)
        obs, reward, terminated, truncated, info = self.batch.step(self._actions)
        done = bool(truncated[0]) if len(truncated) else False
        if done:
            obs = info["final_obs"]
        observations = self._obs_dict(obs)
        rewards = {agent: float(reward[i]) for i, agent in enumerate(self.possible_agents)}
        self._episode_reward += float(np.sum(reward, dtype=np.float64))
        terminations = {agent: bool(terminated[i]) for i, agent in enumerate(self.possible_agents)}
        truncations = {agent: bool(truncated[i]) for i, agent in enumerate(self.possible_agents)}
        infos = self._infos()
        if done or any(terminations.values()):
            self.agents = []
            self._needs_reset = True
        return observations, rewards, terminations, truncations, infos

    def render(self):
        if self.render_mode is None:
            gymnasium.logger.warn("render() called without a render_mode; use render_mode='rgb_array'")
            return None
        if self.batch is None:
            raise RuntimeError("the environment is closed")
        step = getattr(self.batch, "episode_step", None)
        return _render(self.batch, self.config, 0, f"step {step}  reward {self._episode_reward:.1f}")

    def metrics(self, reset: bool = False) -> dict[str, np.ndarray]:
        """`ArenaBatch.metrics` of the one arena (arrays with a leading arena axis of 1)."""
        return self.batch.metrics(reset=reset)

    def close(self):
        self.batch = None
        self.agents = []


# Gymnasium vector ---------------------------------------------------------------------------
class HetArenaVectorEnv(VectorEnv):
    """gymnasium VectorEnv: one sub-environment per robot of `arena_count` arenas.

    reset(seed=s) rebuilds the batch with seed s (arena a's stream keyed by (s, a)); reset()
    without a seed starts the next episode of the current streams. step(actions) takes ints
    [num_envs] in {0, 1, 2}. Every sub-env truncates at the same step (lock-step episodes);
    same-step autoreset puts the last observations in infos["final_obs"] / infos["_final_obs"].
    reset infos carry "robot_type" (int [num_envs]) and "arena" (int [num_envs]).
    render() returns one HxWx3 frame of arena `render_arena` (not one frame per sub-env).
    """

    metadata = {"render_modes": list(RENDER_MODES), "render_fps": RENDER_FPS,
                "autoreset_mode": AutoresetMode.SAME_STEP}

    def __init__(self, config: ArenaConfig | None = None, arena_count: int = 1, seed: int = 0,
                 render_mode: str | None = None, copy: bool = True, render_arena: int = 0):
        self.config = _default_config(config)
        if isinstance(arena_count, bool) or not isinstance(arena_count, (int, np.integer)) or arena_count < 1:
            raise ValueError(f"arena_count must be a positive int, got {arena_count!r}")
        self.arena_count = int(arena_count)
        self._seed = _check_seed(seed)
        _check_render_mode(render_mode)
        if isinstance(render_arena, bool) or not isinstance(render_arena, (int, np.integer)) \
                or not 0 <= render_arena < self.arena_count:
            raise ValueError(f"render_arena must be an int in [0, {self.arena_count}), got {render_arena!r}")
        self.render_mode = render_mode
        self.render_arena = int(render_arena)
        self.copy = bool(copy)
        self.robot_count = self.config.robot_count
        self.num_envs = self.arena_count * self.robot_count
        self.single_observation_space = observation_space(self.config)
        self.single_action_space = spaces.Discrete(3)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self._forward_column = self.config.encoding_width
        self.robot_type = np.tile(np.array(self.config.robot_types(), np.int64), self.arena_count)
        self.arena_index = np.repeat(np.arange(self.arena_count, dtype=np.int64), self.robot_count)
        self.batch = _arena_batch_cls()(self.config, self.arena_count, seed=self._seed)
        self._needs_reset = True
        self._episode_reward = 0.0

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        if self.batch is None:
            raise RuntimeError("the environment is closed")
        if seed is not None:
            if isinstance(seed, (list, tuple, np.ndarray)):
                raise ValueError("seed must be one int for the whole batch (arena a's stream is keyed by "
                                 f"(seed, a)), got a sequence of {len(seed)}")
            self._seed = _check_seed(seed)
            super().reset(seed=self._seed)
            self.batch = _arena_batch_cls()(self.config, self.arena_count, seed=self._seed)
        obs = self.batch.reset()
        _guard_forward(obs, self._forward_column)
        self._needs_reset = False
        self._episode_reward = 0.0
        infos = {"robot_type": self.robot_type.copy(), "_robot_type": np.ones(self.num_envs, bool),
                 "arena": self.arena_index.copy(), "_arena": np.ones(self.num_envs, bool)}
        return (obs.copy() if self.copy else obs), infos

    def step(self, actions):
        if self.batch is None:
            raise RuntimeError("the environment is closed")
        if self._needs_reset:
            raise RuntimeError("call reset() before step()")
        actions = np.asarray(actions)
        if actions.shape != (self.num_envs,):
            raise ValueError(f"actions must have shape ({self.num_envs},) = arena_count * robot_count, "
                             f"got {actions.shape}")
        obs, reward, terminated, truncated, info = self.batch.step(actions)
        _guard_forward(obs, self._forward_column)
        self._episode_reward += float(np.sum(reward[self.render_arena * self.robot_count:
                                                    (self.render_arena + 1) * self.robot_count], dtype=np.float64))
        infos: dict[str, Any] = {}
        done = np.logical_or(terminated, truncated)
        if done.any():
            final = np.array(info["final_obs"], np.float32, copy=True)
            _guard_forward(final, self._forward_column)
            final_obs = np.full(self.num_envs, None, dtype=object)
            for i in np.flatnonzero(done):
                final_obs[i] = final[i]
            infos["final_obs"] = final_obs
            infos["_final_obs"] = done.copy()
            infos["final_info"] = {}
            infos["_final_info"] = done.copy()
            self._episode_reward = 0.0
        if self.copy:
            return obs.copy(), reward.astype(np.float64), terminated.copy(), truncated.copy(), infos
        return obs, reward, terminated, truncated, infos

    def render(self):
        if self.render_mode is None:
            gymnasium.logger.warn("render() called without a render_mode; use render_mode='rgb_array'")
            return None
        if self.batch is None:
            raise RuntimeError("the environment is closed")
        step = getattr(self.batch, "episode_step", None)
        title = f"arena {self.render_arena}  step {step}  reward {self._episode_reward:.1f}"
        return _render(self.batch, self.config, self.render_arena, title)

    def metrics(self, reset: bool = False) -> dict[str, np.ndarray]:
        """`ArenaBatch.metrics`: per-arena counters (leading axis arena_count)."""
        if self.batch is None:
            raise RuntimeError("the environment is closed")
        return self.batch.metrics(reset=reset)

    def close_extras(self, **kwargs):
        self.batch = None


def make_vector_env(num_envs: int = 1, config: ArenaConfig | None = None, seed: int = 0,
                    render_mode: str | None = None, arena_count: int | None = None, types: int | None = None,
                    mode: str | None = None, encoding: str | None = None, copy: bool = True,
                    max_episode_steps: int | None = None, **overrides) -> HetArenaVectorEnv:
    """`vector_entry_point` of ``warp_het/Arena-v0``.

    The arena is `config` (default: `presets.by_types(types or 3)`) with `mode`, `encoding`,
    any other ArenaConfig field in `overrides`, and `max_episode_steps` as `episode_length`.
    num_envs counts robots: it must be a positive multiple of the robots per arena, unless
    `arena_count` is given (then num_envs must be 1, the make_vec default, or match it).
    """
    changes = dict(overrides)
    if mode is not None:
        changes["mode"] = mode
    if encoding is not None:
        changes["encoding"] = encoding
    if max_episode_steps is not None:
        changes["episode_length"] = max_episode_steps
    if config is None:
        base = presets.by_types(3 if types is None else types)
        config = base.replace(**changes) if changes else base
    else:
        config = _default_config(config)
        if types is not None and types != config.type_count:
            raise ValueError(f"types={types} contradicts config with {config.type_count} types")
        if changes:
            config = config.replace(**changes)
    R = config.robot_count
    if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
        raise ValueError(f"num_envs must be a positive int, got {num_envs!r}")
    if arena_count is None:
        if num_envs % R != 0:
            raise ValueError(f"num_envs counts robots and must be a multiple of the {R} robots per arena, "
                             f"got {num_envs} (or pass arena_count=)")
        arena_count = num_envs // R
    elif num_envs not in (1, arena_count * R):
        raise ValueError(f"num_envs={num_envs} does not match arena_count={arena_count} x {R} robots per arena")
    return HetArenaVectorEnv(config, arena_count=arena_count, seed=seed, render_mode=render_mode, copy=copy)


if ENV_ID not in gymnasium.registry:
    gymnasium.register(ENV_ID, vector_entry_point="warp_het.envs:make_vector_env")
