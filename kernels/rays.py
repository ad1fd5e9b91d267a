"""Sensor rays: a fan of sphere-casts per robot, in the style of ML-Agents' RayPerceptionSensor.

A sphere-cast of radius c against a disc of radius q is a thin ray against a disc of radius
q + c, and against a wall is a thin ray against the wall moved inwards by c. Per ray the
output is the tag of the first thing hit, a no-hit flag and the hit distance / ray length.
A ray that starts inside an inflated disc reports a hit at distance 0.

Speed (Warp's CPU backend runs a launch on one thread, so this loop is the simulator's hot
spot). The kernel is brute force over the rays of every disc in range — no angular culling —
because that is what compiles to straight-line code: the ray count K is a compile-time
constant (one kernel per K, built by `cast_rays_kernel(K)` and cached), the ray directions,
best distances and tags live in fixed-length local vectors (registers/stack, not global
memory), and each ray test is a few multiply-adds and a rarely taken branch. Measured on
the 3-type default (16 rays, 12 robots, 60 tasks, 8 obstacles, 1024 arenas, other core busy):
28.6 ms per launch against 39.1 ms for the previous version, which culled rays by the disc's
angular span with atan2/asin and updated the hits in global arrays (identical outputs). A
fully branchless select (sqrt for every ray) was slower: 51.6 ms. Discs further than
ray_length + q + c are still skipped with one distance test.
"""

import warp as wp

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
    def cast_rays(
        bounds: wp.vec4,
        ray_cos: wp.array(dtype=float),
        ray_sin: wp.array(dtype=float),
        ray_length: float,
        cast_radius: float,
        robot_pos: wp.array2d(dtype=wp.vec2),
        robot_heading: wp.array2d(dtype=float),
        robot_radius: wp.array2d(dtype=float),
        robot_engaged: wp.array2d(dtype=wp.int32),
        obstacle_pos: wp.array2d(dtype=wp.vec2),
        obstacle_radius: wp.array2d(dtype=float),
        task_pos: wp.array2d(dtype=wp.vec2),
        task_radius: wp.array2d(dtype=float),
        task_label: wp.array2d(dtype=wp.int32),
        obs_offset: int,
        tag_count: int,
        ray_dist: wp.array3d(dtype=float),
        ray_tag: wp.array3d(dtype=wp.int32),
        obs: wp.array2d(dtype=float),
    ):
        """Rays of robot (a, r).

        ray_cos/ray_sin [K]: ray directions relative to the heading. ray_dist [A, R, K] hit
        distance [m] (ray_length if none), ray_tag [A, R, K] tag or -1. obs[a*R + r,
        obs_offset:] gets K blocks of (one-hot tag, no-hit flag, dist / ray_length).
        """
        a, r = wp.tid()
        robot_n = robot_pos.shape[1]
        obstacle_n = obstacle_pos.shape[1]
        task_n = task_pos.shape[1]
        o = robot_pos[a, r]
        cos_h = wp.cos(robot_heading[a, r])
        sin_h = wp.sin(robot_heading[a, r])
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
        width = tag_count + 2
        for k in range(K):
            base = obs_offset + k * width
            for j in range(tag_count):
                obs[row, base + j] = wp.where(j == tag[k], 1.0, 0.0)
            obs[row, base + tag_count] = wp.where(tag[k] < 0, 1.0, 0.0)
            obs[row, base + tag_count + 1] = best[k] / ray_length
            ray_dist[a, r, k] = best[k]
            ray_tag[a, r, k] = tag[k]

    _KERNELS[ray_count] = cast_rays
    return cast_rays
