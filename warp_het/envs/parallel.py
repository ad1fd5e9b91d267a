"""PettingZoo ParallelEnv of one arena: one agent per robot, Discrete(3) actions, one Box observation each."""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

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
from warp_het.sim.config import ArenaConfig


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
        self.config = default_config(config)
        self._seed = check_seed(seed)
        check_render_mode(render_mode)
        self.render_mode = render_mode
        self.possible_agents = self.config.robot_names()
        self.agents = []
        self._types = self.config.robot_types()
        self._type_names = [self.config.type_names[t] for t in self._types]
        self._observation_spaces = {a: observation_space(self.config) for a in self.possible_agents}
        self._action_spaces = {a: spaces.Discrete(3) for a in self.possible_agents}
        self._actions = np.zeros(self.config.robot_count, np.int32)
        self._episode_reward = 0.0
        self.batch = make_batch(self.config, 1, self._seed)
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
        obs = self.batch.layout.to_dense(obs)  # a copy; the Box view of packed grid rows
        return {agent: obs[i] for i, agent in enumerate(self.possible_agents)}

    def _infos(self) -> dict[str, dict[str, Any]]:
        return {agent: {"type": self._type_names[i], "type_index": self._types[i]}
                for i, agent in enumerate(self.possible_agents)}

    def reset(self, seed: int | None = None, options: dict | None = None):
        if self.batch is None:
            raise RuntimeError("the environment is closed")
        if seed is not None:
            self._seed = check_seed(seed)
            self.batch = make_batch(self.config, 1, self._seed)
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
        return render(self, 0, "")

    def metrics(self, reset: bool = False) -> dict[str, np.ndarray]:
        """`ArenaBatch.metrics` of the one arena (arrays with a leading arena axis of 1)."""
        return self.batch.metrics(reset=reset)

    def close(self):
        self.batch = None
        self.agents = []
