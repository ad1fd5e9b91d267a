"""Sensor rays: a fan of sphere-casts per robot, in the style of ML-Agents' RayPerceptionSensor.

A sphere-cast of radius c against a disc of radius q is a thin ray against a disc of radius
q + c, and against a wall is a thin ray against the wall moved inwards by c. Per ray the
output is the tag of the first thing hit, a no-hit flag and the hit distance / ray length.

Culling: a disc further than ray_length + q + c is skipped with one distance test; for the
others only the rays inside the disc's angular span (from its bearing, +-asin((q+c)/dist))
are tested, so the cost is one test per primitive plus one per ray that can actually hit.
A ray that starts inside an inflated disc reports a hit at distance 0.
"""

import warp as wp

wp.set_module_options({"enable_backward": False, "optimization_level": 3})

from .motion import wrap_angle

TAG_WALL = wp.constant(0)
TAG_OBSTACLE = wp.constant(1)
TAG_ROBOT = wp.constant(2)
TAG_ROBOT_ENGAGED = wp.constant(3)
TAG_TASK = wp.constant(4)
NO_TAG = wp.constant(-1)
# Widening of the angular span, so tangent rays reach the exact test despite rounding [rad].
SPAN_SLACK = wp.constant(1.0e-4)


@wp.func
def test_ray(
    d: wp.vec2,
    dist_sq: float,
    inflated: float,
    tag: int,
    k: int,
    cos_h: float,
    sin_h: float,
    ray_cos: wp.array(dtype=float),
    ray_sin: wp.array(dtype=float),
    a: int,
    r: int,
    ray_dist: wp.array3d(dtype=float),
    ray_tag: wp.array3d(dtype=wp.int32),
):
    """Exact thin-ray test of ray k against the inflated disc at offset d (origin outside)."""
    ux = ray_cos[k] * cos_h - ray_sin[k] * sin_h
    uy = ray_sin[k] * cos_h + ray_cos[k] * sin_h
    b = d[0] * ux + d[1] * uy
    if b > 0.0:
        disc = b * b - (dist_sq - inflated * inflated)
        if disc >= 0.0:
            t = b - wp.sqrt(disc)
            if t < ray_dist[a, r, k]:
                ray_dist[a, r, k] = t
                ray_tag[a, r, k] = tag


@wp.func
def cast_disc(
    d: wp.vec2,
    inflated: float,
    tag: int,
    ray_length: float,
    heading: float,
    cos_h: float,
    sin_h: float,
    ray_first: float,
    ray_spacing: float,
    full_circle: int,
    ray_cos: wp.array(dtype=float),
    ray_sin: wp.array(dtype=float),
    a: int,
    r: int,
    ray_dist: wp.array3d(dtype=float),
    ray_tag: wp.array3d(dtype=wp.int32),
):
    """Updates the nearest hit of every ray of robot (a, r) that can hit the disc at offset d."""
    ray_n = ray_cos.shape[0]
    dist_sq = wp.length_sq(d)
    lim = ray_length + inflated
    if dist_sq >= lim * lim:
        return
    if dist_sq <= inflated * inflated:
        for k in range(ray_n):
            if ray_dist[a, r, k] > 0.0:
                ray_dist[a, r, k] = 0.0
                ray_tag[a, r, k] = tag
        return
    dist = wp.sqrt(dist_sq)
    half = wp.asin(wp.min(inflated / dist, 1.0)) + SPAN_SLACK
    # Bearing of the disc measured from the fan's centre line, in [-pi, pi).
    bearing = wrap_angle(wp.atan2(d[1], d[0]) - heading)
    if ray_spacing <= 0.0:
        if wp.abs(bearing) <= half:
            test_ray(d, dist_sq, inflated, tag, 0, cos_h, sin_h, ray_cos, ray_sin, a, r, ray_dist, ray_tag)
        return
    if full_circle == 1:
        lo = int(wp.ceil((bearing - half) / ray_spacing))
        hi = int(wp.floor((bearing + half) / ray_spacing))
        for k in range(lo, hi + 1):
            kk = k % ray_n
            if kk < 0:
                kk = kk + ray_n
            test_ray(d, dist_sq, inflated, tag, kk, cos_h, sin_h, ray_cos, ray_sin, a, r, ray_dist, ray_tag)
        return
    # A partial fan: the span may also appear shifted by a full turn near +-pi.
    for shift in range(-1, 2):
        centre = bearing + float(shift) * 2.0 * wp.pi - ray_first
        lo = wp.max(int(wp.ceil((centre - half) / ray_spacing)), 0)
        hi = wp.min(int(wp.floor((centre + half) / ray_spacing)), ray_n - 1)
        for k in range(lo, hi + 1):
            test_ray(d, dist_sq, inflated, tag, k, cos_h, sin_h, ray_cos, ray_sin, a, r, ray_dist, ray_tag)


@wp.kernel
def cast_rays(
    bounds: wp.vec4,
    ray_cos: wp.array(dtype=float),
    ray_sin: wp.array(dtype=float),
    ray_first: float,
    ray_spacing: float,
    full_circle: int,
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

    ray_cos/ray_sin [K]: ray directions relative to the heading (ray k at ray_first + k *
    ray_spacing [rad]). ray_dist [A, R, K] hit distance [m] (ray_length if none), ray_tag
    [A, R, K] tag or -1. obs[a*R + r, obs_offset:] gets K blocks of (one-hot tag, no-hit, dist / ray_length).
    """
    a, r = wp.tid()
    robot_n = robot_pos.shape[1]
    ray_n = ray_cos.shape[0]
    o = robot_pos[a, r]
    heading = robot_heading[a, r]
    cos_h = wp.cos(heading)
    sin_h = wp.sin(heading)
    # Walls: the box shrunk by the cast radius; the origin is always inside it.
    x_lo = bounds[0] + cast_radius - o[0]
    y_lo = bounds[1] + cast_radius - o[1]
    x_hi = bounds[2] - cast_radius - o[0]
    y_hi = bounds[3] - cast_radius - o[1]
    for k in range(ray_n):
        ux = ray_cos[k] * cos_h - ray_sin[k] * sin_h
        uy = ray_sin[k] * cos_h + ray_cos[k] * sin_h
        t = ray_length
        tag = NO_TAG
        if ux > 0.0:
            t = wp.min(t, x_hi / ux)
        elif ux < 0.0:
            t = wp.min(t, x_lo / ux)
        if uy > 0.0:
            t = wp.min(t, y_hi / uy)
        elif uy < 0.0:
            t = wp.min(t, y_lo / uy)
        if t < ray_length:
            tag = TAG_WALL
        ray_dist[a, r, k] = wp.max(t, 0.0)
        ray_tag[a, r, k] = tag
    for i in range(obstacle_pos.shape[1]):
        cast_disc(obstacle_pos[a, i] - o, obstacle_radius[a, i] + cast_radius, TAG_OBSTACLE, ray_length,
                  heading, cos_h, sin_h, ray_first, ray_spacing, full_circle, ray_cos, ray_sin, a, r,
                  ray_dist, ray_tag)
    for i in range(task_pos.shape[1]):
        cast_disc(task_pos[a, i] - o, task_radius[a, i] + cast_radius, TAG_TASK + task_label[a, i], ray_length,
                  heading, cos_h, sin_h, ray_first, ray_spacing, full_circle, ray_cos, ray_sin, a, r,
                  ray_dist, ray_tag)
    for j in range(robot_n):
        if j != r:
            tag = TAG_ROBOT
            if robot_engaged[a, j] != 0:
                tag = TAG_ROBOT_ENGAGED
            cast_disc(robot_pos[a, j] - o, robot_radius[a, j] + cast_radius, tag, ray_length,
                      heading, cos_h, sin_h, ray_first, ray_spacing, full_circle, ray_cos, ray_sin, a, r,
                      ray_dist, ray_tag)
    row = a * robot_n + r
    width = tag_count + 2
    for k in range(ray_n):
        base = obs_offset + k * width
        tag = ray_tag[a, r, k]
        for j in range(tag_count):
            obs[row, base + j] = 0.0
        if tag >= 0:
            obs[row, base + tag] = 1.0
            obs[row, base + tag_count] = 0.0
        else:
            obs[row, base + tag_count] = 1.0
        obs[row, base + tag_count + 1] = ray_dist[a, r, k] / ray_length
