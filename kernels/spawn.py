"""Spawn: free-spot placement of obstacles, tasks and robots.

Every arena owns one random stream, `state.rng[a]`, seeded from (seed, global arena id): an
arena's layouts do not depend on how many arenas share its batch. All placement for an arena
runs in that arena's thread, so the stream is consumed in a fixed order.
"""

import warp as wp

from .structs import ArenaMetrics, ArenaModel, ArenaState

wp.set_module_options({"enable_backward": False, "optimization_level": 3})

# Attempts per item before giving up; the config caps the fill fraction so that a failure is
# astronomically unlikely, and a failure is counted (never silently overlapping).
SPAWN_ATTEMPTS = 2000


@wp.kernel
def seed_arenas(seed: int, first_arena: int, state: ArenaState):
    """state.rng [A]: the random stream of arena `first_arena + a` under `seed`."""
    a = wp.tid()
    state.rng[a] = wp.rand_init(seed, first_arena + a)


@wp.func
def draw(rng: wp.array(dtype=wp.uint32), a: int) -> float:
    """One uniform float in [0, 1) from arena a's stream rng[a] (advanced in place)."""
    stream = rng[a]
    x = wp.randf(stream)
    rng[a] = stream
    return x


@wp.func
def spot_is_free(
    p: wp.vec2,
    radius: float,
    a: int,
    model: ArenaModel,
    state: ArenaState,
    obstacle_n: int,
    task_n: int,
    skip_task: int,
    robot_n: int,
) -> int:
    """1 if a disc of `radius` [m] at p keeps the spawn margin from the first obstacle_n
    obstacles, task_n tasks (except skip_task) and robot_n robots of arena a."""
    margin = model.spawn_margin
    for i in range(obstacle_n):
        gap = radius + state.obstacle_radius[a, i] + margin
        if wp.length_sq(p - state.obstacle_pos[a, i]) < gap * gap:
            return 0
    for i in range(task_n):
        if i != skip_task:
            gap = radius + model.task_radius[a, i] + margin
            if wp.length_sq(p - state.task_pos[a, i]) < gap * gap:
                return 0
    for i in range(robot_n):
        gap = radius + model.robot_radius[a, i] + margin
        if wp.length_sq(p - state.robot_pos[a, i]) < gap * gap:
            return 0
    return 1


@wp.func
def find_free_spot(
    radius: float,
    a: int,
    model: ArenaModel,
    state: ArenaState,
    metrics: ArenaMetrics,
    obstacle_n: int,
    task_n: int,
    skip_task: int,
    robot_n: int,
) -> wp.vec2:
    """A uniformly random point [m] inside the walls where a disc of `radius` is free (see
    spot_is_free); draws from state.rng[a]; counts a failure in metrics.spawn_failures[a]."""
    bounds = model.bounds
    margin = model.spawn_margin
    lo_x = bounds[0] + radius + margin
    lo_y = bounds[1] + radius + margin
    span_x = bounds[2] - bounds[0] - 2.0 * (radius + margin)
    span_y = bounds[3] - bounds[1] - 2.0 * (radius + margin)
    p = wp.vec2(0.0, 0.0)
    for attempt in range(SPAWN_ATTEMPTS):
        p = wp.vec2(lo_x + span_x * draw(state.rng, a), lo_y + span_y * draw(state.rng, a))
        if spot_is_free(p, radius, a, model, state, obstacle_n, task_n, skip_task, robot_n) == 1:
            return p
    metrics.spawn_failures[a] = metrics.spawn_failures[a] + 1
    return p


@wp.kernel
def spawn_arenas(model: ArenaModel, from_step: int, start_step: wp.array(dtype=wp.int32), state: ArenaState,
                 metrics: ArenaMetrics):
    """New episode in arena a if state.episode_step[a] >= from_step (0: every arena; the episode
    length: the arenas whose episode just ended): obstacles, then tasks, then robots, each at a
    free spot. Arenas below from_step are left untouched.

    start_step [A]: the step arena a's new episode starts at (its episode_step and the stage
    start of every task). Writes the obstacles, tasks and robots of `state` for arena a and
    clears engagements and contacts.
    """
    a = wp.tid()
    if state.episode_step[a] < from_step:
        return
    episode_step = start_step[a]
    state.episode_step[a] = episode_step
    obstacle_n = state.obstacle_pos.shape[1]
    task_n = state.task_pos.shape[1]
    robot_n = state.robot_pos.shape[1]
    radius_lo = model.obstacle_radius_lo
    radius_hi = model.obstacle_radius_hi
    for i in range(obstacle_n):
        radius = radius_lo + (radius_hi - radius_lo) * draw(state.rng, a)
        state.obstacle_radius[a, i] = radius
        state.obstacle_pos[a, i] = find_free_spot(radius, a, model, state, metrics, i, 0, -1, 0)
    for i in range(task_n):
        state.task_pos[a, i] = find_free_spot(model.task_radius[a, i], a, model, state, metrics, obstacle_n, i, -1, 0)
        state.task_label[a, i] = model.initial_task_label[i]
        state.task_stage_start[a, i] = episode_step
    for i in range(robot_n):
        state.robot_pos[a, i] = find_free_spot(model.robot_radius[a, i], a, model, state, metrics, obstacle_n,
                                               task_n, -1, i)
        state.robot_heading[a, i] = (2.0 * draw(state.rng, a) - 1.0) * wp.pi
        state.robot_engaged[a, i] = 0
        state.robot_engaged_since[a, i] = 0
        state.robot_forward[a, i] = 0.0
        state.robot_turn[a, i] = 0.0
        for k in range(task_n):
            state.robot_contact[a, i, k] = wp.uint8(0)
