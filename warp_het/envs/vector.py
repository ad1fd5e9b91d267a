"""gymnasium VectorEnv over an ArenaBatch: one sub-environment per robot, same-step autoreset."""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from warp_het.envs.spaces import (
    RENDER_FPS,
    RENDER_MODES,
    check_render_mode,
    check_seed,
    default_config,
    make_batch,
    observation_space,
    render,
)
from warp_het.sim import presets
from warp_het.sim.config import ArenaConfig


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
        self.config = default_config(config)
        if isinstance(arena_count, bool) or not isinstance(arena_count, (int, np.integer)) or arena_count < 1:
            raise ValueError(f"arena_count must be a positive int, got {arena_count!r}")
        self.arena_count = int(arena_count)
        self._seed = check_seed(seed)
        check_render_mode(render_mode)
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
        self.robot_type = np.tile(np.array(self.config.robot_types(), np.int64), self.arena_count)
        self.arena_index = np.repeat(np.arange(self.arena_count, dtype=np.int64), self.robot_count)
        self.batch = make_batch(self.config, self.arena_count, self._seed)
        self._needs_reset = True
        self._episode_reward = 0.0

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        if self.batch is None:
            raise RuntimeError("the environment is closed")
        if seed is not None:
            if isinstance(seed, (list, tuple, np.ndarray)):
                raise ValueError("seed must be one int for the whole batch (arena a's stream is keyed by "
                                 f"(seed, a)), got a sequence of {len(seed)}")
            self._seed = check_seed(seed)
            super().reset(seed=self._seed)
            self.batch = make_batch(self.config, self.arena_count, self._seed)
        obs = self.batch.reset()
        self._needs_reset = False
        self._episode_reward = 0.0
        infos = {"robot_type": self.robot_type.copy(), "_robot_type": np.ones(self.num_envs, bool),
                 "arena": self.arena_index.copy(), "_arena": np.ones(self.num_envs, bool)}
        return self._view(obs), infos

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
        self._episode_reward += float(np.sum(reward[self.render_arena * self.robot_count:
                                                    (self.render_arena + 1) * self.robot_count], dtype=np.float64))
        infos: dict[str, Any] = {}
        done = np.logical_or(terminated, truncated)
        if done.any():
            final = self.batch.layout.to_dense(info["final_obs"])  # a copy
            final_obs = np.full(self.num_envs, None, dtype=object)
            for i in np.flatnonzero(done):
                final_obs[i] = final[i]
            infos["final_obs"] = final_obs
            infos["_final_obs"] = done.copy()
            infos["final_info"] = {}
            infos["_final_info"] = done.copy()
            self._episode_reward = 0.0
        if self.copy:
            return self._view(obs), reward.astype(np.float64), terminated.copy(), truncated.copy(), infos
        return self._view(obs), reward, terminated, truncated, infos

    def _view(self, obs: np.ndarray) -> np.ndarray:
        """The Box view of the batch's rows: dense [num_envs, obs_dim]. Packed grid rows are
        expanded (always a new array); dense rows are the batch's own unless `copy`."""
        if self.batch.layout.packed:
            return self.batch.layout.to_dense(obs)
        return obs.copy() if self.copy else obs

    def render(self):
        return render(self, self.render_arena, f"arena {self.render_arena}  ")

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
        config = default_config(config)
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
