"""Spawn: free-spot placement of obstacles, tasks and robots.

Every arena owns one random stream, `arena_rng[a]`, seeded from (seed, global arena id): an
arena's layouts do not depend on how many arenas share its batch. All placement for an arena
runs in that arena's thread, so the stream is consumed in a fixed order.
"""

import warp as wp

wp.set_module_options({"enable_backward": False, "optimization_level": 3})

# Attempts per item before giving up; the config caps the fill fraction so that a failure is
# astronomically unlikely, and a failure is counted (never silently overlapping).
SPAWN_ATTEMPTS = 2000


@wp.kernel
def seed_arenas(seed: int, first_arena: int, arena_rng: wp.array(dtype=wp.uint32)):
    """arena_rng [A]: the random stream of arena `first_arena + a` under `seed`."""
    a = wp.tid()
    arena_rng[a] = wp.rand_init(seed, first_arena + a)


@wp.func
def draw(arena_rng: wp.array(dtype=wp.uint32), a: int) -> float:
    """One uniform float in [0, 1) from arena a's stream."""
    state = arena_rng[a]
    x = wp.randf(state)
    arena_rng[a] = state
    return x


@wp.func
def spot_is_free(
    p: wp.vec2,
    radius: float,
    margin: float,
    a: int,
    obstacle_pos: wp.array2d(dtype=wp.vec2),
    obstacle_radius: wp.array2d(dtype=float),
    obstacle_n: int,
    task_pos: wp.array2d(dtype=wp.vec2),
    task_radius: wp.array2d(dtype=float),
    task_n: int,
    skip_task: int,
    robot_pos: wp.array2d(dtype=wp.vec2),
    robot_radius: wp.array2d(dtype=float),
    robot_n: int,
) -> int:
    """1 if a disc at p keeps `margin` from the first obstacle_n / task_n / robot_n items."""
    for i in range(obstacle_n):
        gap = radius + obstacle_radius[a, i] + margin
        if wp.length_sq(p - obstacle_pos[a, i]) < gap * gap:
            return 0
    for i in range(task_n):
        if i != skip_task:
            gap = radius + task_radius[a, i] + margin
            if wp.length_sq(p - task_pos[a, i]) < gap * gap:
                return 0
    for i in range(robot_n):
        gap = radius + robot_radius[a, i] + margin
        if wp.length_sq(p - robot_pos[a, i]) < gap * gap:
            return 0
    return 1


@wp.func
def find_free_spot(
    radius: float,
    margin: float,
    bounds: wp.vec4,
    a: int,
    arena_rng: wp.array(dtype=wp.uint32),
    obstacle_pos: wp.array2d(dtype=wp.vec2),
    obstacle_radius: wp.array2d(dtype=float),
    obstacle_n: int,
    task_pos: wp.array2d(dtype=wp.vec2),
    task_radius: wp.array2d(dtype=float),
    task_n: int,
    skip_task: int,
    robot_pos: wp.array2d(dtype=wp.vec2),
    robot_radius: wp.array2d(dtype=float),
    robot_n: int,
    spawn_failures: wp.array(dtype=wp.int32),
) -> wp.vec2:
    """A uniformly random point inside the walls where a disc of `radius` is free."""
    lo_x = bounds[0] + radius + margin
    lo_y = bounds[1] + radius + margin
    span_x = bounds[2] - bounds[0] - 2.0 * (radius + margin)
    span_y = bounds[3] - bounds[1] - 2.0 * (radius + margin)
    p = wp.vec2(0.0, 0.0)
    for attempt in range(SPAWN_ATTEMPTS):
        p = wp.vec2(lo_x + span_x * draw(arena_rng, a), lo_y + span_y * draw(arena_rng, a))
        if spot_is_free(p, radius, margin, a, obstacle_pos, obstacle_radius, obstacle_n, task_pos,
                        task_radius, task_n, skip_task, robot_pos, robot_radius, robot_n) == 1:
            return p
    spawn_failures[a] = spawn_failures[a] + 1
    return p


@wp.kernel
def spawn_arenas(
    bounds: wp.vec4,
    margin: float,
    obstacle_radius_lo: float,
    obstacle_radius_hi: float,
    initial_task_label: wp.array(dtype=wp.int32),
    episode_step: int,
    arena_rng: wp.array(dtype=wp.uint32),
    obstacle_pos: wp.array2d(dtype=wp.vec2),
    obstacle_radius: wp.array2d(dtype=float),
    task_pos: wp.array2d(dtype=wp.vec2),
    task_radius: wp.array2d(dtype=float),
    task_label: wp.array2d(dtype=wp.int32),
    task_stage_start: wp.array2d(dtype=wp.int32),
    robot_pos: wp.array2d(dtype=wp.vec2),
    robot_heading: wp.array2d(dtype=float),
    robot_radius: wp.array2d(dtype=float),
    robot_engaged: wp.array2d(dtype=wp.int32),
    robot_engaged_since: wp.array2d(dtype=wp.int32),
    robot_forward: wp.array2d(dtype=float),
    robot_turn: wp.array2d(dtype=float),
    robot_contact: wp.array3d(dtype=wp.uint8),
    spawn_failures: wp.array(dtype=wp.int32),
):
    """New episode in arena a: obstacles, then tasks, then robots, each at a free spot."""
    a = wp.tid()
    obstacle_n = obstacle_pos.shape[1]
    task_n = task_pos.shape[1]
    robot_n = robot_pos.shape[1]
    for i in range(obstacle_n):
        radius = obstacle_radius_lo + (obstacle_radius_hi - obstacle_radius_lo) * draw(arena_rng, a)
        obstacle_radius[a, i] = radius
        obstacle_pos[a, i] = find_free_spot(radius, margin, bounds, a, arena_rng, obstacle_pos,
                                            obstacle_radius, i, task_pos, task_radius, 0, -1,
                                            robot_pos, robot_radius, 0, spawn_failures)
    for i in range(task_n):
        task_pos[a, i] = find_free_spot(task_radius[a, i], margin, bounds, a, arena_rng, obstacle_pos,
                                        obstacle_radius, obstacle_n, task_pos, task_radius, i, -1,
                                        robot_pos, robot_radius, 0, spawn_failures)
        task_label[a, i] = initial_task_label[i]
        task_stage_start[a, i] = episode_step
    for i in range(robot_n):
        robot_pos[a, i] = find_free_spot(robot_radius[a, i], margin, bounds, a, arena_rng, obstacle_pos,
                                         obstacle_radius, obstacle_n, task_pos, task_radius, task_n, -1,
                                         robot_pos, robot_radius, i, spawn_failures)
        robot_heading[a, i] = (2.0 * draw(arena_rng, a) - 1.0) * wp.pi
        robot_engaged[a, i] = 0
        robot_engaged_since[a, i] = 0
        robot_forward[a, i] = 0.0
        robot_turn[a, i] = 0.0
        for k in range(task_n):
            robot_contact[a, i, k] = wp.uint8(0)
