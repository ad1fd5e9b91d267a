"""The observation space of one robot, and the argument checks and rendering both arena envs share."""

from __future__ import annotations

import gymnasium
import numpy as np
from gymnasium import spaces

from warp_het.sim.config import ArenaConfig

RENDER_MODES = ("rgb_array",)
RENDER_FPS = 10


def observation_bounds(config: ArenaConfig) -> tuple[np.ndarray, np.ndarray]:
    """(low, high) float32 [obs_dim] of one robot's observation (layout: docs/DESIGN.md §3, `ArenaConfig.obs_dim`).

    Type encoding [-1, 1] (one space for every encoding: ste is +-1, ohe 0/1, none 0); forward
    fraction [0, 1] (the collision kernel clamps it); turn, sin and cos of the heading [-1, 1]
    (the grid sensor has no cos); ray one-hot tags, no-hit flags and distances / ray_length, or
    the grid's one-hot cells [0, 1].
    """
    if not isinstance(config, ArenaConfig):
        raise ValueError(f"config must be an ArenaConfig, got {type(config).__name__}")
    E, M = config.encoding_width, config.motion_width
    low = np.zeros(config.obs_dim, np.float32)
    high = np.ones(config.obs_dim, np.float32)
    low[:E] = -1.0
    low[E + 1:E + M] = -1.0
    return low, high


def observation_space(config: ArenaConfig) -> spaces.Box:
    """The Box of one robot's observation."""
    low, high = observation_bounds(config)
    return spaces.Box(low=low, high=high, shape=(config.obs_dim,), dtype=np.float32)


def check_seed(seed) -> int:
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or not 0 <= seed < 2**31:
        raise ValueError(f"seed must be an int in [0, 2**31), got {seed!r}")
    return int(seed)


def check_render_mode(render_mode) -> None:
    if render_mode is not None and render_mode not in RENDER_MODES:
        raise ValueError(f"render_mode must be None or one of {list(RENDER_MODES)}, got {render_mode!r}")


def default_config(config) -> ArenaConfig:
    """`config`, or the default ArenaConfig for None."""
    if config is None:
        return ArenaConfig()
    if not isinstance(config, ArenaConfig):
        raise ValueError(f"config must be an ArenaConfig or None, got {type(config).__name__}")
    return config


def make_batch(config: ArenaConfig, arena_count: int, seed: int):
    """An ArenaBatch (imported here, so importing the envs does not load Warp)."""
    from warp_het.sim.arena import ArenaBatch

    return ArenaBatch(config, arena_count, seed=seed)


def render(env, arena: int, title: str) -> np.ndarray | None:
    """`env.render()` of both faces: an HxWx3 uint8 frame of one arena of the env's batch
    (None, with gymnasium's warning, without a render mode)."""
    from warp_het.sim.render import render_arena

    if env.render_mode is None:
        gymnasium.logger.warn("render() called without a render_mode; use render_mode='rgb_array'")
        return None
    if env.batch is None:
        raise RuntimeError("the environment is closed")
    batch, config = env.batch, env.config
    title = f"{title}step {int(batch.episode_step[arena])}  reward {env._episode_reward:.1f}"
    return render_arena(batch.state(), arena=arena, labels=config.type_names, title=title,
                        ray_angles=batch.ray_angles)
