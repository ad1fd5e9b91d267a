"""The Warp structs every kernel takes: ArenaModel (static), ArenaState (changing), ArenaMetrics (counters).

A batch holds A arenas of R robots, T tasks, O obstacles, K rays, N robot types and a grid of
G = rows x cols cells. Arrays are
indexed [arena, item]; rows of the observation and reward are `a * R + r`. The structs only
bundle arrays and parameters for a launch: they are filled by `warp_het.sim.model`.
"""

import warp as wp

wp.set_module_options({"enable_backward": False, "optimization_level": 3})


@wp.struct
class ArenaModel:
    """Parameters that never change after construction (lengths [m], angles [rad], times [s])."""

    bounds: wp.vec4
    """Walls (x_lo, y_lo, x_hi, y_hi) [m]."""
    dt: float
    """Step [s]."""
    mode: int
    """Task logic: 0 het, 1 seq, 2 col (tasks.MODE_*)."""
    decision_period: int
    """Physics steps per decision: update_tasks sums a decision's rewards over them."""
    type_speed: wp.array(dtype=float)
    """[N] forward speed [m/s]."""
    type_turn_rate: wp.array(dtype=float)
    """[N] turn rate [rad/s]."""
    robot_type: wp.array2d(dtype=wp.int32)
    """[A, R] type index of each robot slot."""
    robot_radius: wp.array2d(dtype=float)
    """[A, R] robot radius [m]."""
    task_radius: wp.array2d(dtype=float)
    """[A, T] task radius [m]."""
    initial_task_label: wp.array(dtype=wp.int32)
    """[T] label of each task slot at a (re)spawn."""
    reward_right: float
    """het / seq reward for a task (stage) of the robot's own type."""
    reward_wrong: float
    """het / seq reward for touching a task of another type."""
    col_reward: wp.array(dtype=float)
    """[N] col reward per robot type when a collaborative task completes."""
    col_reward_wrong: float
    """col reward for touching a task of another type."""
    contact_tolerance: float
    """Gap [m] up to which a robot touches a task."""
    spawn_margin: float
    """Free gap [m] kept around anything placed at a reset or respawn."""
    obstacle_radius_lo: float
    """Smallest obstacle radius [m]."""
    obstacle_radius_hi: float
    """Largest obstacle radius [m]."""
    encoding_table: wp.array2d(dtype=float)
    """[N, E] type encoding of each robot type."""
    ray_cos: wp.array(dtype=float)
    """[K] cosine of each ray's angle relative to the heading."""
    ray_sin: wp.array(dtype=float)
    """[K] sine of each ray's angle relative to the heading."""
    ray_length: float
    """Longest ray distance [m]."""
    ray_cast_radius: float
    """Sphere-cast radius [m]."""
    ray_obs_offset: int
    """Column of the first ray block in an observation row (E + 4)."""
    tag_count: int
    """Ray tags one-hot encoded per ray (4 + N)."""
    motion_width: int
    """Own-motion features written after the type encoding: 4 (rays) or 3 (grid: no cos)."""
    grid_rows: int
    """Grid sensor cells along the heading."""
    grid_cols: int
    """Grid sensor cells across the heading (towards the robot's left)."""
    grid_cell_size: float
    """Side of one grid cell [m]."""
    grid_wall_thickness: float
    """Thickness of the walls the grid sees, a band just outside `bounds` [m]."""


@wp.struct
class ArenaState:
    """Everything that changes while the arenas are stepped."""

    rng: wp.array(dtype=wp.uint32)
    """[A] each arena's random stream."""
    episode_step: wp.array(dtype=wp.int32)
    """[A] index of the arena's next step in its episode (its start offset at a reset, 0 at an
    auto-reset); the arena's episode ends when it reaches the episode length."""
    robot_pos: wp.array2d(dtype=wp.vec2)
    """[A, R] position [m]."""
    robot_heading: wp.array2d(dtype=float)
    """[A, R] heading [rad] in [-pi, pi)."""
    robot_move: wp.array2d(dtype=wp.vec2)
    """[A, R] forward move [m] requested by this step's action (collision input)."""
    robot_forward: wp.array2d(dtype=float)
    """[A, R] achieved fraction of the requested forward move, in [0, 1]."""
    robot_turn: wp.array2d(dtype=float)
    """[A, R] this step's turn: +1 left, -1 right, 0."""
    robot_engaged: wp.array2d(dtype=wp.int32)
    """[A, R] 1 + index of the task a robot is held at (col), 0 when free."""
    robot_engaged_since: wp.array2d(dtype=wp.int32)
    """[A, R] episode step (the arena's) at which the robot engaged."""
    robot_contact: wp.array3d(dtype=wp.uint8)
    """[A, R, T] 1 where robot r touched task k after the last step."""
    task_pos: wp.array2d(dtype=wp.vec2)
    """[A, T] position [m]."""
    task_label: wp.array2d(dtype=wp.int32)
    """[A, T] the robot type the task's current stage needs (-1 within a step: completed)."""
    task_stage_start: wp.array2d(dtype=wp.int32)
    """[A, T] episode step (the arena's) at which the current stage became active."""
    obstacle_pos: wp.array2d(dtype=wp.vec2)
    """[A, O] position [m]."""
    obstacle_radius: wp.array2d(dtype=float)
    """[A, O] radius [m]."""
    ray_dist: wp.array3d(dtype=float)
    """[A, R, K] hit distance [m] of each ray (ray_length when nothing is hit)."""
    ray_tag: wp.array3d(dtype=wp.int32)
    """[A, R, K] tag of the first thing hit, -1 for none."""


@wp.struct
class ArenaMetrics:
    """Per-arena counters, accumulated across episodes until read out and zeroed."""

    cum_reward: wp.array(dtype=wp.float64)
    """[A] sum of every robot's reward."""
    right: wp.array2d(dtype=wp.int32)
    """[A, N] interactions of the right type, by task label."""
    wrong: wp.array2d(dtype=wp.int32)
    """[A, N] interactions of a wrong type, by task label."""
    full_completions: wp.array(dtype=wp.int32)
    """[A] whole het tasks, seq chains and col tasks completed."""
    delay_sum: wp.array2d(dtype=wp.float64)
    """[A, N] steps from a stage becoming active to its completion, summed by label."""
    delay_count: wp.array2d(dtype=wp.int32)
    """[A, N] stages completed, by label."""
    wait_sum: wp.array2d(dtype=wp.float64)
    """[A, N] steps engaged robots waited in col, summed by robot type."""
    wait_count: wp.array2d(dtype=wp.int32)
    """[A, N] engagements released, by robot type."""
    steps: wp.array(dtype=wp.int32)
    """[A] physics steps taken (decisions x decision_period)."""
    spawn_failures: wp.array(dtype=wp.int32)
    """[A] placements that found no free spot (never expected; counted, never hidden)."""
