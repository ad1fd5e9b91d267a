"""Table I scenarios: 12 robots per arena; 1, 2 or 3 types with matching task counts."""

from __future__ import annotations

from warp_het.sim.config import ArenaConfig


def one_type(mode: str = "het", encoding: str = "ste", **overrides) -> ArenaConfig:
    """12 robots of type A and 50 tasks of label A."""
    return ArenaConfig(robots_per_type=(12,), tasks_per_label=(50,), mode=mode, encoding=encoding, **overrides)


def two_type(mode: str = "het", encoding: str = "ste", **overrides) -> ArenaConfig:
    """6 A + 6 B robots, 25 A + 25 B tasks (Table I)."""
    return ArenaConfig(robots_per_type=(6, 6), tasks_per_label=(25, 25), mode=mode, encoding=encoding, **overrides)


def three_type(mode: str = "het", encoding: str = "ste", **overrides) -> ArenaConfig:
    """4 A + 4 B + 4 C robots, 20 + 20 + 20 tasks (Table I)."""
    return ArenaConfig(robots_per_type=(4, 4, 4), tasks_per_label=(20, 20, 20), mode=mode, encoding=encoding, **overrides)


PRESETS = {1: one_type, 2: two_type, 3: three_type}


def by_types(types: int, mode: str = "het", encoding: str = "ste", **overrides) -> ArenaConfig:
    """The Table I preset for 1-3 types; N > 3 types get 4 robots and 20 tasks each."""
    if isinstance(types, bool) or not isinstance(types, int) or types < 1:
        raise ValueError(f"types must be a positive int, got {types!r}")
    if types in PRESETS:
        return PRESETS[types](mode=mode, encoding=encoding, **overrides)
    overrides.setdefault("arena_size", 20.0 * (types / 3) ** 0.5)
    return ArenaConfig(robots_per_type=(4,) * types, tasks_per_label=(20,) * types, mode=mode,
                       encoding=encoding, **overrides)
