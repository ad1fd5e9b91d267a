"""The float64 numpy references of sim_reference.py checked on hand-computed cases, so that a
wrong reference cannot hide a wrong kernel."""

from __future__ import annotations

import math

import numpy as np

from sim_reference import M32, Rng, cast_rays_ref, collision_ref, pcg, rand_init
from warp_het.sim.config import TAG_OBSTACLE, TAG_TASK, TAG_WALL, ArenaConfig


def test_pcg_matches_published_constants():
    # rand_pcg(0): b = 2891336453; hand-computed through the PCG-RXS-M-XS output function.
    b = 2891336453
    c = (((b >> ((b >> 28) + 4)) ^ b) * 277803737) & M32
    assert pcg(0) == ((c >> 22) ^ c) & M32
    rng = Rng(rand_init(3, 7))
    xs = [float(rng.randf()) for _ in range(1000)]
    assert all(0.0 <= x < 1.0 for x in xs)
    assert abs(np.mean(xs) - 0.5) < 0.05


def test_collision_ref_slides_and_blocks():
    bounds = (-5.0, -5.0, 5.0, 5.0)
    # Head-on into an obstacle: stops touching it.
    pos, fwd = collision_ref(bounds, [[0.0, 0.0]], [0.3], [[0.5, 0.0]], [[1.3, 0.0]], [0.5], np.zeros((0, 2)), [])
    assert np.allclose(pos[0], [0.5, 0.0]) and math.isclose(fwd[0], 1.0)
    pos, fwd = collision_ref(bounds, [[0.4, 0.0]], [0.3], [[0.5, 0.0]], [[1.3, 0.0]], [0.5], np.zeros((0, 2)), [])
    assert np.allclose(pos[0], [0.5, 0.0]) and math.isclose(fwd[0], 0.2)
    # Into the wall: clamped.
    pos, fwd = collision_ref(bounds, [[4.5, 0.0]], [0.3], [[0.5, 0.0]], np.zeros((0, 2)), [], np.zeros((0, 2)), [])
    assert np.allclose(pos[0], [4.7, 0.0]) and math.isclose(fwd[0], 0.4)


def test_ray_ref_simple_cases():
    cfg = ArenaConfig(robots_per_type=(1,), tasks_per_label=(1,), obstacle_count=1, arena_size=10.0,
                      ray_count=4, ray_length=8.0, ray_cast_radius=0.2)
    state = {
        "arena_bounds": np.array([-5, -5, 5, 5], np.float32),
        "robot_pos": np.array([[[0.0, 0.0]]]), "robot_heading": np.array([[0.0]]),
        "robot_radius": np.array([[0.3]]), "robot_engaged": np.array([[0]]),
        "obstacle_pos": np.array([[[3.0, 0.0]]]), "obstacle_radius": np.array([[0.5]]),
        "task_pos": np.array([[[0.0, 2.0]]]), "task_radius": np.array([[0.4]]), "task_label": np.array([[0]]),
    }
    d, t, amb = cast_rays_ref(cfg, state, 0)
    assert np.allclose(d[0], [2.3, 1.4, 4.8, 4.8]) and list(t[0]) == [TAG_OBSTACLE, TAG_TASK, TAG_WALL, TAG_WALL]
    assert not amb.any()
