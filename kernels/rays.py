"""Sensor rays: a fan of sphere-casts per robot, in the style of ML-Agents' RayPerceptionSensor.

A sphere-cast of radius c against a disc of radius q is a thin ray against a disc of radius
q + c, and against a wall is a thin ray against the wall moved inwards by c. Per ray the
output is the tag of the first thing hit, a no-hit flag and the hit distance / ray length.
A ray that starts inside an inflated disc reports a hit at distance 0.

The ray kernel is the simulator's hot spot (Warp's CPU backend runs a launch on one thread).
It is brute force over every disc in range, without angular culling, because that compiles to
straight-line code: the ray count K is a compile-time constant (one kernel per K, built by
`cast_rays_kernel(K)` and cached), ray directions, best distances and tags live in fixed-length
local vectors, and each ray test is a few multiply-adds and a rarely taken branch. Discs
further than ray_length + q + c are skipped with one distance test.
"""

import warp as wp

from .structs import ArenaModel, ArenaState

wp.set_module_options({"enable_backward": False, "optimization_level": 3})

TAG_WALL = wp.constant(0)
TAG_OBSTACLE = wp.constant(1)
TAG_ROBOT = wp.constant(2)
TAG_ROBOT_ENGAGED = wp.constant(3)
TAG_TASK = wp.constant(4)
NO_TAG = wp.constant(-1)

_KERNELS: dict = {}


def cast_rays_kernel(ray_count: int):
    """The ray kernel for `ray_count` rays per robot (compiled once per count, then cached)."""
    if ray_count in _KERNELS:
        return _KERNELS[ray_count]
    K = int(ray_count)
    vec_f = wp.types.vector(length=K, dtype=float)
    vec_i = wp.types.vector(length=K, dtype=wp.int32)

    @wp.kernel(module="unique")
    def cast_rays(model: ArenaModel, state: ArenaState, from_step: int, obs: wp.array2d(dtype=float)):
        """Rays of robot (a, r), in the arenas whose episode step is >= from_step (see write_self_obs).

        Writes state.ray_dist [A, R, K] hit distance [m] (ray_length if none), state.ray_tag
        [A, R, K] tag or -1, and obs[a*R + r, ray_obs_offset:] (obs: float32 [A*R, obs_dim]):
        K blocks of (one-hot tag, no-hit flag, dist / ray_length).
        """
        a, r = wp.tid()
        if state.episode_step[a] < from_step:
            return
        bounds = model.bounds
        ray_cos = model.ray_cos
        ray_sin = model.ray_sin
        ray_length = model.ray_length
        cast_radius = model.ray_cast_radius
        robot_radius = model.robot_radius
        task_radius = model.task_radius
        robot_pos = state.robot_pos
        robot_engaged = state.robot_engaged
        obstacle_pos = state.obstacle_pos
        obstacle_radius = state.obstacle_radius
        task_pos = state.task_pos
        task_label = state.task_label
        robot_n = robot_pos.shape[1]
        obstacle_n = obstacle_pos.shape[1]
        task_n = task_pos.shape[1]
        o = robot_pos[a, r]
        cos_h = wp.cos(state.robot_heading[a, r])
        sin_h = wp.sin(state.robot_heading[a, r])
        # Walls: the box shrunk by the cast radius; the origin is always inside it.
        x_lo = bounds[0] + cast_radius - o[0]
        y_lo = bounds[1] + cast_radius - o[1]
        x_hi = bounds[2] - cast_radius - o[0]
        y_hi = bounds[3] - cast_radius - o[1]
        ux = vec_f()
        uy = vec_f()
        best = vec_f()
        tag = vec_i()
        for k in range(K):
            cx = ray_cos[k] * cos_h - ray_sin[k] * sin_h
            cy = ray_sin[k] * cos_h + ray_cos[k] * sin_h
            ux[k] = cx
            uy[k] = cy
            t = ray_length
            if cx > 0.0:
                t = wp.min(t, x_hi / cx)
            elif cx < 0.0:
                t = wp.min(t, x_lo / cx)
            if cy > 0.0:
                t = wp.min(t, y_hi / cy)
            elif cy < 0.0:
                t = wp.min(t, y_lo / cy)
            tag[k] = wp.where(t < ray_length, TAG_WALL, NO_TAG)
            best[k] = wp.max(t, 0.0)
        # Every disc (obstacles, tasks, other robots) in one loop, so the ray test exists once.
        for i in range(obstacle_n + task_n + robot_n):
            p = wp.vec2()
            q = float(0.0)
            disc_tag = int(0)
            if i < obstacle_n:
                p = obstacle_pos[a, i]
                q = obstacle_radius[a, i]
                disc_tag = TAG_OBSTACLE
            elif i < obstacle_n + task_n:
                j = i - obstacle_n
                p = task_pos[a, j]
                q = task_radius[a, j]
                disc_tag = TAG_TASK + task_label[a, j]
            else:
                j = i - obstacle_n - task_n
                if j == r:
                    continue
                p = robot_pos[a, j]
                q = robot_radius[a, j]
                disc_tag = wp.where(robot_engaged[a, j] != 0, TAG_ROBOT_ENGAGED, TAG_ROBOT)
            dx = p[0] - o[0]
            dy = p[1] - o[1]
            inflated = q + cast_radius
            dist_sq = dx * dx + dy * dy
            lim = ray_length + inflated
            if dist_sq >= lim * lim:
                continue
            c = dist_sq - inflated * inflated
            if c <= 0.0:
                # The origin is inside the inflated disc: every ray hits it at distance 0.
                for k in range(K):
                    tag[k] = wp.where(best[k] > 0.0, disc_tag, tag[k])
                    best[k] = 0.0
                continue
            for k in range(K):
                b = dx * ux[k] + dy * uy[k]
                disc = b * b - c
                if disc >= 0.0 and b > 0.0:
                    t = b - wp.sqrt(disc)
                    if t < best[k]:
                        best[k] = t
                        tag[k] = disc_tag
        row = a * robot_n + r
        obs_offset = model.ray_obs_offset
        tag_count = model.tag_count
        width = tag_count + 2
        for k in range(K):
            base = obs_offset + k * width
            for j in range(tag_count):
                obs[row, base + j] = wp.where(j == tag[k], 1.0, 0.0)
            obs[row, base + tag_count] = wp.where(tag[k] < 0, 1.0, 0.0)
            obs[row, base + tag_count + 1] = best[k] / ray_length
            state.ray_dist[a, r, k] = best[k]
            state.ray_tag[a, r, k] = tag[k]

    _KERNELS[ray_count] = cast_rays
    return cast_rays
