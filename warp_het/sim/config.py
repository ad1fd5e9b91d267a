"""Arena configuration: one frozen dataclass, validated on construction.

Robot types are data: every per-type field is a tuple with one entry per type (a scalar given
for such a field is broadcast to all types). Nothing here assumes N <= 3 types.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass, fields, replace

from warp_het.obs_layout import ObsLayout

MODES = ("het", "seq", "col")
ENCODINGS = ("none", "ohe", "ste", "ohe_centered", "ohe_scaled")
REFERENCE_ENCODING = "ste"
"""The paper's Signed Type Encoding: the default of every setting's encoding and the arm the studies
compare the others with."""
"""Type encodings (warp_het.sim.encoding): the paper's three, then the two ablations of STE =
2 * one-hot - 1 (sign: one-hot - 1/N; scale: 2 * one-hot)."""
SENSORS = ("rays", "grid")

# Ray tags: what the first thing hit by a ray is. Task tags follow: TAG_TASK + label.
TAG_WALL, TAG_OBSTACLE, TAG_ROBOT, TAG_ROBOT_ENGAGED, TAG_TASK = 0, 1, 2, 3, 4
TAG_NAMES = ("wall", "obstacle", "robot", "robot_engaged")

# Grid tags (docs/DESIGN.md §3): per cell a one-hot over [wall/obstacle, robot, task 0, task 1, ...]
# with at least 3 task tags. Where several overlap a cell the one closest to the robot wins
# (ML-Agents' ProcessClosestColliders; kernels/grid.py).
GRID_TAG_WALL, GRID_TAG_ROBOT, GRID_TAG_TASK = 0, 1, 2
GRID_MIN_TASK_TAGS = 3
GRID_MAX_THINGS = 255
# Fields that exist only for the grid sensor: `to_dict` leaves them (and `sensor`) out of a rays
# config, so configs, checkpoints and study keys from before the grid sensor keep their names.
GRID_FIELDS = ("sensor", "grid_shape", "cell_size", "grid_wall_thickness")

# Largest fraction of the arena floor that spawned things (with their margins) may cover;
# beyond it random free-spot placement becomes slow and unreliable.
MAX_FILL_FRACTION = 0.35


def type_name(index: int) -> str:
    """`A`, `B`, ... `Z`, then `T26`, `T27`, ... for larger type counts."""
    return chr(ord("A") + index) if index < 26 else f"T{index}"


@dataclass(frozen=True)
class ArenaConfig:
    """Everything that defines one arena; the batch holds `arena_count` independent copies."""

    robots_per_type: tuple[int, ...] = (4, 4, 4)
    """Robots of each type, e.g. (4, 4, 4) for the paper's 3-type setup (Table I)."""
    tasks_per_label: tuple[int, ...] = (20, 20, 20)
    """Tasks of each label in `het`; in `seq`/`col` the same total, all starting at label 0."""
    mode: str = "het"
    """Task logic: `het` individual, `seq` sequential chain, `col` collaborative (Sec. III.B)."""
    encoding: str = REFERENCE_ENCODING
    """Type encoding in the observation: `none`, `ohe` (one-hot) or `ste` (signed, Eq. 2-4)."""
    arena_size: float = 20.0
    """Side of the square arena [m]; bounds are [-size/2, size/2] on both axes."""
    obstacle_count: int = 8
    """Static disc obstacles per arena, re-placed at every episode reset."""
    obstacle_radius_range: tuple[float, float] = (0.5, 1.2)
    """Obstacle radii are drawn uniformly from this range [m]."""
    robot_radius: tuple[float, ...] | float = 0.3
    """Robot radius per type [m]."""
    robot_speed: tuple[float, ...] | float = 1.5
    """Forward speed per type [m/s]."""
    robot_turn_rate: tuple[float, ...] | float = 180.0
    """Turn rate per type [deg/s]."""
    task_radius: float = 0.4
    """Task radius [m]; tasks are solid discs."""
    dt: float = 0.1
    """Simulation step [s]."""
    episode_length: int = 1000
    """Physics steps (of `dt`) per episode; then truncation and an automatic reset of the arena.
    A multiple of `decision_period`, so an episode holds episode_length / decision_period decisions."""
    decision_period: int = 1
    """Physics steps an action is held for (ML-Agents' DecisionRequester): sensors and the policy
    run once per decision, a decision's reward is the sum over its physics steps, and
    `ArenaBatch.step` is one decision. 1: a decision every physics step."""
    ray_count: int = 16
    """Sensor rays per robot (ML-Agents RayPerceptionSensor style)."""
    ray_fov_deg: float = 360.0
    """Angular span of the ray fan [deg]; 360 spaces the rays evenly around the robot."""
    ray_length: float = 8.0
    """Maximum ray distance [m]; distances in the observation are divided by it."""
    ray_cast_radius: float = 0.2
    """Sphere-cast radius [m], so small things are not missed between rays."""
    sensor: str = "rays"
    """The observation's sensor part: `rays` (sphere-cast fan) or `grid` (ML-Agents GridSensor style)."""
    grid_shape: tuple[int, int] = (40, 40)
    """Grid sensor cells (rows, cols); rows run along the robot's heading, cols to its left."""
    cell_size: float = 0.5
    """Side of one grid cell [m]; 40 x 0.5 m = 20 m, the arena's side, so a robot anywhere sees
    most of the room, and a robot (0.6 m) or task (0.8 m) spans about two cells."""
    grid_wall_thickness: float = 0.5
    """Thickness of the arena's walls as the grid sensor sees them [m]: box colliders just outside
    the bounds, as in a Unity arena (ML-Agents' BoxOverlapChecker tags a cell only where a
    collider overlaps it; nothing is seen beyond the walls). One default cell: a wall shows as a
    line 1-2 cells deep, like a robot or task."""
    contact_tolerance: float = 0.05
    """A robot touches a task when the gap between them is at most this [m]."""
    spawn_margin: float = 0.1
    """Minimum free gap around anything placed at a reset or respawn [m]."""
    reward_right: float = 2.0
    """Reward for completing a task (stage) of the robot's own type (het and seq)."""
    reward_wrong: float = -1.0
    """Reward for touching a task of another type (het and seq)."""
    col_reward: tuple[float, ...] | None = None
    """Reward per robot type when a collaborative task completes; default 2, 4, 6, ... (Sec. III.C)."""
    col_reward_wrong: float = -0.1
    """Reward for touching a collaborative task of another type."""

    def __post_init__(self) -> None:
        n = len(self.robots_per_type) if _is_seq(self.robots_per_type) else 0
        if n < 1:
            raise ValueError(
                f"robots_per_type must be a non-empty tuple of positive ints, got {self.robots_per_type!r}"
            )
        _set(self, "robots_per_type", _int_tuple("robots_per_type", self.robots_per_type, 1))
        if not _is_seq(self.tasks_per_label) or len(self.tasks_per_label) != n:
            raise ValueError(
                f"tasks_per_label must have one entry per robot type ({n}), got {self.tasks_per_label!r}"
            )
        _set(self, "tasks_per_label", _int_tuple("tasks_per_label", self.tasks_per_label, 0))
        if sum(self.tasks_per_label) < 1:
            raise ValueError(f"tasks_per_label must hold at least one task, got {self.tasks_per_label!r}")
        if self.mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, got {self.mode!r}")
        if self.encoding not in ENCODINGS:
            raise ValueError(f"encoding must be one of {ENCODINGS}, got {self.encoding!r}")
        for name in ("robot_radius", "robot_speed", "robot_turn_rate"):
            _set(self, name, _per_type(name, getattr(self, name), n))
        col = self.col_reward if self.col_reward is not None else _default_col_reward(n)
        if not _is_seq(col) or len(col) != n or not all(_is_number(v) and math.isfinite(v) for v in col):
            raise ValueError(
                f"col_reward must be None or one finite number per robot type ({n}), got {self.col_reward!r}"
            )
        _set(self, "col_reward", tuple(float(v) for v in col))
        if self.sensor not in SENSORS:
            raise ValueError(f"sensor must be one of {SENSORS}, got {self.sensor!r}")
        shape = self.grid_shape
        if not _is_seq(shape) or len(shape) != 2 or not all(_is_int(v) and v >= 1 for v in shape):
            raise ValueError(f"grid_shape must be a (rows, cols) pair of positive ints, got {shape!r}")
        _set(self, "grid_shape", (int(shape[0]), int(shape[1])))
        for name in ("arena_size", "task_radius", "dt", "ray_length", "cell_size", "grid_wall_thickness"):
            _positive(name, getattr(self, name))
            _set(self, name, float(getattr(self, name)))
        for name in ("ray_cast_radius", "contact_tolerance", "spawn_margin"):
            _non_negative(name, getattr(self, name))
            _set(self, name, float(getattr(self, name)))
        for name in ("episode_length", "ray_count", "decision_period"):
            value = getattr(self, name)
            if not _is_int(value) or value < 1:
                raise ValueError(f"{name} must be a positive int, got {value!r}")
            _set(self, name, int(value))
        if self.episode_length % self.decision_period:
            raise ValueError(
                f"episode_length {self.episode_length} must be a multiple of decision_period "
                f"{self.decision_period} (an episode ends on a decision)"
            )
        if not _is_int(self.obstacle_count) or self.obstacle_count < 0:
            raise ValueError(f"obstacle_count must be a non-negative int, got {self.obstacle_count!r}")
        _set(self, "obstacle_count", int(self.obstacle_count))
        lo, hi = _pair("obstacle_radius_range", self.obstacle_radius_range)
        if not 0.0 < lo <= hi < math.inf:
            raise ValueError(f"obstacle_radius_range must satisfy 0 < low <= high (finite), got {(lo, hi)!r}")
        _set(self, "obstacle_radius_range", (lo, hi))
        if not _is_number(self.ray_fov_deg) or not 0.0 < self.ray_fov_deg <= 360.0:
            raise ValueError(f"ray_fov_deg must be a number in (0, 360], got {self.ray_fov_deg!r}")
        _set(self, "ray_fov_deg", float(self.ray_fov_deg))
        if self.spawn_margin <= self.contact_tolerance:
            raise ValueError(
                f"spawn_margin must be larger than contact_tolerance {self.contact_tolerance} (a task respawned "
                f"within the tolerance of a robot would count as touched without any move), got {self.spawn_margin!r}"
            )
        if self.ray_cast_radius >= min(self.robot_radius):
            raise ValueError(
                f"ray_cast_radius must be smaller than every robot_radius {self.robot_radius}, "
                f"got {self.ray_cast_radius!r}"
            )
        for name in ("reward_right", "reward_wrong", "col_reward_wrong"):
            value = getattr(self, name)
            if not _is_number(value) or not math.isfinite(value):
                raise ValueError(f"{name} must be a finite number, got {value!r}")
            _set(self, name, float(value))
        things = self.obstacle_count + self.robot_count + self.task_count
        if self.sensor == "grid" and things > GRID_MAX_THINGS:
            raise ValueError(f"the grid sensor sees at most {GRID_MAX_THINGS} obstacles, robots and tasks per arena "
                             f"(one byte per cell names the thing holding it), got {things}")
        self._check_fit()

    def _check_fit(self) -> None:
        m = self.spawn_margin
        biggest = max(self.obstacle_radius_range[1], self.task_radius, max(self.robot_radius))
        if 2.0 * (biggest + m) >= self.arena_size:
            raise ValueError(
                f"arena_size {self.arena_size} is too small for things of radius {biggest}: it must exceed "
                f"2 * (radius + spawn_margin) = {2.0 * (biggest + m):g}"
            )
        area = self.obstacle_count * math.pi * (self.obstacle_radius_range[1] + m) ** 2
        area += self.task_count * math.pi * (self.task_radius + m) ** 2
        area += sum(c * math.pi * (r + m) ** 2 for c, r in zip(self.robots_per_type, self.robot_radius))
        fill = area / self.arena_size**2
        if fill > MAX_FILL_FRACTION:
            raise ValueError(
                f"tasks_per_label {self.tasks_per_label}, robots_per_type {self.robots_per_type} and "
                f"obstacle_count {self.obstacle_count} do not fit: they cover {fill:.0%} of the "
                f"{self.arena_size} m arena, at most {MAX_FILL_FRACTION:.0%} is allowed "
                f"(fewer tasks, robots or obstacles, or a larger arena_size)"
            )

    # Derived sizes -------------------------------------------------------------------------
    @property
    def type_count(self) -> int:
        """Number of robot types N."""
        return len(self.robots_per_type)

    @property
    def robot_count(self) -> int:
        """Robots per arena."""
        return sum(self.robots_per_type)

    @property
    def task_count(self) -> int:
        """Tasks per arena."""
        return sum(self.tasks_per_label)

    @property
    def tag_count(self) -> int:
        """Ray tags: wall, obstacle, robot, engaged robot, then one per task label."""
        return TAG_TASK + self.type_count

    @property
    def encoding_width(self) -> int:
        """Width of the type encoding, 1 + N + 3 (Eq. 2)."""
        return self.type_count + 4

    @property
    def motion_width(self) -> int:
        """Forward fraction, turn, sin and cos of heading (rays); the first three (grid)."""
        return 4 if self.sensor == "rays" else 3

    @property
    def ray_width(self) -> int:
        """Per ray: one-hot tag, no-hit flag, normalised distance."""
        return self.tag_count + 2

    @property
    def grid_tag_count(self) -> int:
        """Grid tags per cell: wall/obstacle, robot, one per task label, at least 3 task tags (5 for N <= 3)."""
        return GRID_TAG_TASK + max(self.type_count, GRID_MIN_TASK_TAGS)

    @property
    def grid_cell_count(self) -> int:
        """Cells of the grid sensor, rows x cols."""
        return self.grid_shape[0] * self.grid_shape[1]

    @property
    def sensor_offset(self) -> int:
        """Column of the first sensor value (ray block or grid cell) in an observation row."""
        return self.encoding_width + self.motion_width

    @property
    def sensor_width(self) -> int:
        """Floats of the sensor part: K ray blocks, or rows x cols x grid tags."""
        if self.sensor == "rays":
            return self.ray_count * self.ray_width
        return self.grid_cell_count * self.grid_tag_count

    @property
    def obs_layout(self) -> ObsLayout:
        """How a row is stored: dense float32 (rays), or packed cell codes (grid; warp_het/obs_layout.py)."""
        if self.sensor == "rays":
            return ObsLayout.dense(self.obs_dim)
        return ObsLayout(dim=self.obs_dim, vector=self.sensor_offset, cells=self.grid_cell_count,
                         tags=self.grid_tag_count)

    @property
    def obs_dim(self) -> int:
        """Observation width, the same for every encoding (3-type: 155 rays, 8,010 grid)."""
        return self.sensor_offset + self.sensor_width

    @property
    def type_names(self) -> tuple[str, ...]:
        return tuple(type_name(i) for i in range(self.type_count))

    def robot_types(self) -> list[int]:
        """Type of each robot slot, robots grouped by type: [0]*n0 + [1]*n1 + ..."""
        return [t for t, c in enumerate(self.robots_per_type) for _ in range(c)]

    def robot_names(self) -> list[str]:
        """`robot_A_0`, `robot_A_1`, ..., `robot_B_0`, ... in robot-slot order."""
        return [f"robot_{type_name(t)}_{i}" for t, c in enumerate(self.robots_per_type) for i in range(c)]

    def initial_task_labels(self) -> list[int]:
        """het: fixed label per slot; seq/col: every chain starts at stage 0."""
        if self.mode == "het":
            return [t for t, c in enumerate(self.tasks_per_label) for _ in range(c)]
        return [0] * self.task_count

    def replace(self, **changes) -> "ArenaConfig":
        """A copy with some fields changed (validated again); unknown fields raise."""
        known = {f.name for f in fields(self)}
        unknown = sorted(set(changes) - known)
        if unknown:
            raise ValueError(f"unknown ArenaConfig field(s) {unknown}; allowed: {sorted(known)}")
        types = changes.get("robots_per_type", self.robots_per_type)
        if _is_seq(types) and len(types) != self.type_count:
            # A new type count: per-type values that were one scalar broadcast (and the default
            # col rewards) follow it; genuinely per-type values must be given again.
            for name in ("robot_radius", "robot_speed", "robot_turn_rate"):
                values = getattr(self, name)
                if name not in changes and len(set(values)) == 1:
                    changes[name] = values[0]
            if "col_reward" not in changes and self.col_reward == _default_col_reward(self.type_count):
                changes["col_reward"] = None
        return replace(self, **changes)

    def to_dict(self) -> dict:
        """Every field; a rays config leaves out the grid-only fields (GRID_FIELDS; they do nothing
        there), so its dict, and every key and checkpoint check built from it, is what it was
        before they existed; `decision_period` is left out when it is 1 for the same reason."""
        skip = GRID_FIELDS if self.sensor == "rays" else ()
        if self.decision_period == 1:  # likewise: configs from before decision periods keep their dicts
            skip += ("decision_period",)
        return {f.name: getattr(self, f.name) for f in fields(self) if f.name not in skip}


def _default_col_reward(n: int) -> tuple[float, ...]:
    """+2 (A), +4 (B), +6 (C), ... (Sec. III.C)."""
    return tuple(2.0 * (i + 1) for i in range(n))


def _set(obj, name, value):
    object.__setattr__(obj, name, value)


def _is_seq(value) -> bool:
    return isinstance(value, (tuple, list))


def _is_number(value) -> bool:
    """A real number (numpy scalars included), but not a bool and not a string."""
    return isinstance(value, numbers.Real) and not isinstance(value, bool)


def _is_int(value) -> bool:
    return isinstance(value, numbers.Integral) and not isinstance(value, bool)


def _int_tuple(name, values, minimum):
    out = []
    for v in values:
        if not _is_int(v) or v < minimum:
            kind = "positive" if minimum > 0 else "non-negative"
            raise ValueError(f"{name} must hold {kind} ints, got {tuple(values)!r}")
        out.append(int(v))
    return tuple(out)


def _per_type(name, value, n):
    values = tuple(value) if _is_seq(value) else (value,) * n
    if len(values) != n:
        raise ValueError(f"{name} must be a number or one entry per robot type ({n}), got {value!r}")
    if not all(_is_number(v) for v in values):
        raise ValueError(f"{name} must hold numbers, got {value!r}")
    values = tuple(float(v) for v in values)
    if not all(math.isfinite(v) and v > 0 for v in values):
        raise ValueError(f"{name} must be positive, got {value!r}")
    return values


def _pair(name, value):
    if not _is_seq(value) or len(value) != 2 or not all(_is_number(v) for v in value):
        raise ValueError(f"{name} must be a (low, high) pair of numbers, got {value!r}")
    return float(value[0]), float(value[1])


def _positive(name, value):
    if not _is_number(value) or not math.isfinite(value) or value <= 0:
        raise ValueError(f"{name} must be a positive number, got {value!r}")


def _non_negative(name, value):
    if not _is_number(value) or not math.isfinite(value) or value < 0:
        raise ValueError(f"{name} must be a non-negative number, got {value!r}")
