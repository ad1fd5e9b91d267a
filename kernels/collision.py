"""Collision: walls, disc obstacles, tasks (solid discs) and other robots.

Robots of one arena move one after another in slot order (one thread per arena): robot r's
requested move is pushed out of every disc and wall it would overlap, a few passes so it can
slide along contacts; if it still overlaps something it stays where it was. Every other robot
is at a valid spot when robot r moves, so no state after a step has any penetration.
"""

import warp as wp

from .structs import ArenaModel, ArenaState

wp.set_module_options({"enable_backward": False, "optimization_level": 3})

PUSH_PASSES = 3
# Overlap [m] still counted as touching, not penetrating, to absorb float rounding.
OVERLAP_TOLERANCE = wp.constant(1.0e-4)


@wp.func
def push_out(p: wp.vec2, radius: float, center: wp.vec2, other_radius: float) -> wp.vec2:
    """p moved along the centre line until the two discs just touch (p unchanged if apart)."""
    d = p - center
    gap = radius + other_radius
    dist_sq = wp.length_sq(d)
    if dist_sq >= gap * gap:
        return p
    dist = wp.sqrt(dist_sq)
    if dist > 1.0e-9:
        return center + d * (gap / dist)
    return center + wp.vec2(gap, 0.0)


@wp.func
def clamp_to_walls(p: wp.vec2, radius: float, bounds: wp.vec4) -> wp.vec2:
    return wp.vec2(
        wp.clamp(p[0], bounds[0] + radius, bounds[2] - radius),
        wp.clamp(p[1], bounds[1] + radius, bounds[3] - radius),
    )


@wp.func
def disc_overlaps(p: wp.vec2, radius: float, center: wp.vec2, other_radius: float) -> int:
    gap = radius + other_radius - OVERLAP_TOLERANCE
    if wp.length_sq(p - center) < gap * gap:
        return 1
    return 0


@wp.kernel
def resolve_collisions(model: ArenaModel, state: ArenaState):
    """Moves every robot of arena a by its requested move [m], as far as it is free.

    Reads state.robot_move [A, R]; updates state.robot_pos [A, R] in place and writes
    state.robot_forward [A, R], the achieved forward displacement as a fraction of the requested
    one, clamped to [0, 1] (0 when turning, held or blocked).
    """
    a = wp.tid()
    bounds = model.bounds
    robot_radius = model.robot_radius
    task_radius = model.task_radius
    robot_pos = state.robot_pos
    obstacle_pos = state.obstacle_pos
    obstacle_radius = state.obstacle_radius
    task_pos = state.task_pos
    robot_n = robot_pos.shape[1]
    obstacle_n = obstacle_pos.shape[1]
    task_n = task_pos.shape[1]
    for r in range(robot_n):
        move = state.robot_move[a, r]
        move_sq = wp.length_sq(move)
        if move_sq == 0.0:
            state.robot_forward[a, r] = 0.0
            continue
        radius = robot_radius[a, r]
        start = robot_pos[a, r]
        p = start + move
        # Every disc is pushed against (push_out's own distance test is the cheap early exit): a
        # cull by distance from `start` would miss a task that an obstacle's push-out slides p
        # into, and then block the whole move instead of sliding.
        for _pass in range(PUSH_PASSES):
            p = clamp_to_walls(p, radius, bounds)
            for i in range(obstacle_n):
                p = push_out(p, radius, obstacle_pos[a, i], obstacle_radius[a, i])
            for i in range(task_n):
                p = push_out(p, radius, task_pos[a, i], task_radius[a, i])
            for j in range(robot_n):
                if j != r:
                    p = push_out(p, radius, robot_pos[a, j], robot_radius[a, j])
        blocked = int(0)
        if p[0] < bounds[0] + radius - OVERLAP_TOLERANCE or p[0] > bounds[2] - radius + OVERLAP_TOLERANCE:
            blocked = 1
        if p[1] < bounds[1] + radius - OVERLAP_TOLERANCE or p[1] > bounds[3] - radius + OVERLAP_TOLERANCE:
            blocked = 1
        for i in range(obstacle_n):
            blocked = blocked | disc_overlaps(p, radius, obstacle_pos[a, i], obstacle_radius[a, i])
        for i in range(task_n):
            blocked = blocked | disc_overlaps(p, radius, task_pos[a, i], task_radius[a, i])
        for j in range(robot_n):
            if j != r:
                blocked = blocked | disc_overlaps(p, radius, robot_pos[a, j], robot_radius[a, j])
        if blocked == 1:
            p = start
        robot_pos[a, r] = p
        # Push-outs can add a little forward travel (sliding past a disc) or take a hair back
        # (starting in contact): the feature is the achieved fraction, kept in [0, 1].
        state.robot_forward[a, r] = wp.clamp(wp.dot(p - start, move) / move_sq, 0.0, 1.0)
