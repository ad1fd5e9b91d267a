"""Table I scenarios: 12 robots per arena; 1, 2 or 3 types with matching task counts.

Two worlds hold these scenarios (`WORLDS`, chosen by `world(name, ...)` and the CLIs' `--world`):

* `default` (`by_types`): 16 sphere-cast rays, one decision per physics step of dt 0.1 s,
  episodes of 1000 steps;
* `paper_scale` (`paper_scale`): our reading of the paper's Unity set-up
  (docs/paper_scale.md) — the 40 x 40 x 5 grid sensor (Table II's 8,010 inputs), Unity's default
  fixed timestep dt 0.02 s, ML-Agents' default decision period of 5 physics steps, episodes of
  5000 physics steps (1000 decisions). Every other field is the default world's: speeds and turn
  rates are per second and every length is in metres, so one decision is 0.1 s and one episode
  100 s in both worlds and nothing else needs scaling.
"""

from __future__ import annotations

from warp_het.sim.config import ArenaConfig

DEFAULT_WORLD = "default"

PAPER_SCALE = {"sensor": "grid", "dt": 0.02, "decision_period": 5, "episode_length": 5000}
"""What `paper_scale` changes in a Table I preset (grid_shape and cell_size keep their
defaults, 40 x 40 cells of 0.5 m)."""


def one_type(mode: str = ArenaConfig.mode, encoding: str = ArenaConfig.encoding, **overrides) -> ArenaConfig:
    """12 robots of type A and 50 tasks of label A."""
    return ArenaConfig(robots_per_type=(12,), tasks_per_label=(50,), mode=mode, encoding=encoding, **overrides)


def two_type(mode: str = ArenaConfig.mode, encoding: str = ArenaConfig.encoding, **overrides) -> ArenaConfig:
    """6 A + 6 B robots, 25 A + 25 B tasks (Table I)."""
    return ArenaConfig(robots_per_type=(6, 6), tasks_per_label=(25, 25), mode=mode, encoding=encoding, **overrides)


def three_type(mode: str = ArenaConfig.mode, encoding: str = ArenaConfig.encoding, **overrides) -> ArenaConfig:
    """4 A + 4 B + 4 C robots, 20 + 20 + 20 tasks (Table I)."""
    return ArenaConfig(robots_per_type=(4, 4, 4), tasks_per_label=(20, 20, 20), mode=mode, encoding=encoding, **overrides)


PRESETS = {1: one_type, 2: two_type, 3: three_type}


def by_types(types: int, mode: str = ArenaConfig.mode, encoding: str = ArenaConfig.encoding, **overrides) -> ArenaConfig:
    """The Table I preset for 1-3 types; N > 3 types get 4 robots and 20 tasks each."""
    if isinstance(types, bool) or not isinstance(types, int) or types < 1:
        raise ValueError(f"types must be a positive int, got {types!r}")
    if types in PRESETS:
        return PRESETS[types](mode=mode, encoding=encoding, **overrides)
    overrides.setdefault("arena_size", 20.0 * (types / 3) ** 0.5)
    return ArenaConfig(robots_per_type=(4,) * types, tasks_per_label=(20,) * types, mode=mode,
                       encoding=encoding, **overrides)


def paper_scale(types: int, mode: str = ArenaConfig.mode, encoding: str = ArenaConfig.encoding, **overrides) -> ArenaConfig:
    """The Table I preset of `types` types in the paper_scale world (`PAPER_SCALE`; see the module
    docstring); `overrides` win over both (e.g. `grid_shape=(8, 8)` for a quick test)."""
    return by_types(types, mode=mode, encoding=encoding, **{**PAPER_SCALE, **overrides})


WORLDS = {DEFAULT_WORLD: by_types, "paper_scale": paper_scale}
"""World name -> preset function (types, mode, encoding, **overrides) -> ArenaConfig."""


def check_world(name: str, field: str = "world") -> str:
    """`name` if it is a world, else ValueError naming `field`, the value and the allowed worlds."""
    if not isinstance(name, str) or name not in WORLDS:
        raise ValueError(f"{field} must be one of {', '.join(WORLDS)}, got {name!r}")
    return name


def world(name: str, types: int, mode: str = ArenaConfig.mode, encoding: str = ArenaConfig.encoding, **overrides) -> ArenaConfig:
    """The Table I preset of `types` types in world `name` (a key of `WORLDS`)."""
    return WORLDS[check_world(name)](types, mode=mode, encoding=encoding, **overrides)
