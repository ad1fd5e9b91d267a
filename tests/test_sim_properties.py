"""Hypothesis properties of ArenaBatch over random layouts, crowded contact states and actions.

After every step: no robot inside a wall, obstacle, task or other robot beyond 1e-4 m; ray
distances in [0, 1] of the ray length; every ray block a valid one-hot + no-hit flag; all
observations and rewards finite; the step equal to the float64 reference (sim_reference).
"""

from __future__ import annotations

import math

import numpy as np
from hypothesis import HealthCheck, example, given, settings, strategies as st

from test_kernels import check_step
from sim_reference import Shadow, penetrations
from warp_het.sim.arena import ArenaBatch
from warp_het.sim.config import ArenaConfig

A = 2
CONFIGS = {
    mode: ArenaConfig(robots_per_type=(2, 2, 2), tasks_per_label=(2, 2, 2), obstacle_count=3, arena_size=8.0,
                      obstacle_radius_range=(0.4, 0.8), task_radius=0.5, ray_count=8, mode=mode,
                      robot_speed=(1.5, 3.0, 4.5), episode_length=8)
    for mode in ("het", "seq", "col")
}
ROWS = A * CONFIGS["het"].robot_count
PROPS = settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def check_invariants(batch: ArenaBatch, obs, reward) -> None:
    cfg, st_ = batch.config, batch.state()
    for a in range(batch.arena_count):
        pen = penetrations(st_, a)
        assert max(pen.values()) <= 1e-4, pen
    assert np.isfinite(obs).all() and np.isfinite(reward).all()
    assert np.isfinite(batch.metrics()["cum_reward"]).all()
    d = st_["ray_dist"] / cfg.ray_length
    assert ((d >= 0.0) & (d <= 1.0)).all()
    off, w, n = cfg.encoding_width + cfg.motion_width, cfg.ray_width, cfg.tag_count
    blocks = obs[:, off:].reshape(batch.rows, cfg.ray_count, w)
    assert ((blocks[..., n + 1] >= 0.0) & (blocks[..., n + 1] <= 1.0)).all()
    assert set(np.unique(blocks[..., :n + 1]).tolist()) <= {0.0, 1.0}
    np.testing.assert_array_equal(blocks[..., :n + 1].sum(axis=2), 1.0)
    # No hit <=> full length.
    np.testing.assert_array_equal(blocks[..., n] == 1.0, st_["ray_tag"].reshape(batch.rows, -1) < 0)
    E = cfg.encoding_width
    assert ((obs[:, E] >= 0.0) & (obs[:, E] <= 1.0)).all()  # achieved forward fraction
    assert set(np.unique(obs[:, E + 1]).tolist()) <= {-1.0, 0.0, 1.0}
    np.testing.assert_allclose(obs[:, E + 2] ** 2 + obs[:, E + 3] ** 2, 1.0, atol=1e-5)


def crowd(batch: ArenaBatch, rng: np.random.Generator) -> None:
    """Moves robots into exact contact with walls, obstacles, tasks and each other (no overlap),
    heading into the contact, so that forward actions press and slide."""
    st_ = batch.state()
    half = batch.config.arena_size / 2
    for a in range(batch.arena_count):
        pos, rad = st_["robot_pos"][a], st_["robot_radius"][a]
        discs = [(st_["obstacle_pos"][a, i], st_["obstacle_radius"][a, i]) for i in range(len(st_["obstacle_radius"][a]))]
        discs += [(st_["task_pos"][a, k], st_["task_radius"][a, k]) for k in range(len(st_["task_radius"][a]))]
        for r in range(len(rad)):
            q = float(rad[r])
            for _ in range(40):
                kind = rng.integers(0, 3)
                if kind == 0:  # a wall
                    side = rng.integers(0, 4)
                    along = rng.uniform(-half + q, half - q)
                    edge = (half - q) * (1 if side % 2 else -1)
                    p = np.array([edge, along] if side < 2 else [along, edge])
                    towards = np.array([1.0 if side % 2 else -1.0, 0.0] if side < 2 else [0.0, 1.0 if side % 2 else -1.0])
                else:
                    others = discs + [(pos[j], rad[j]) for j in range(len(rad)) if j != r]
                    c, qc = others[rng.integers(0, len(others))]
                    ang = rng.uniform(-math.pi, math.pi)
                    u = np.array([math.cos(ang), math.sin(ang)])
                    p = np.asarray(c, np.float64) + (q + float(qc) + rng.uniform(0.0, 1e-3)) * u
                    towards = -u
                if np.any(np.abs(p) > half - q):
                    continue
                others = discs + [(pos[j], rad[j]) for j in range(len(rad)) if j != r]
                if all(np.linalg.norm(p - np.asarray(c, np.float64)) >= q + float(qc) - 1e-6 for c, qc in others):
                    pos[r] = p
                    spread = rng.uniform(-0.6, 0.6)
                    st_["robot_heading"][a, r] = math.atan2(towards[1], towards[0]) + spread
                    break


action_lists = st.lists(st.lists(st.sampled_from([0, 0, 0, 1, 2]), min_size=ROWS, max_size=ROWS),
                        min_size=1, max_size=10)


@PROPS
@given(mode=st.sampled_from(["het", "seq", "col"]), seed=st.integers(0, 2**31 - 1), actions=action_lists)
def test_invariants_from_random_layouts(mode, seed, actions):
    batch = ArenaBatch(CONFIGS[mode], A, seed=seed)
    obs = batch.reset()
    check_invariants(batch, obs, np.zeros(batch.rows))
    total = np.zeros(A)
    for act in actions:
        obs, reward, *_ = batch.step(np.array(act, np.int32))
        total += reward.reshape(A, -1).sum(axis=1)
        check_invariants(batch, obs, reward)
    np.testing.assert_allclose(batch.metrics()["cum_reward"], total, atol=1e-4)


@PROPS
@given(mode=st.sampled_from(["het", "seq", "col"]), seed=st.integers(0, 2**31 - 1),
       layout=st.integers(0, 2**32 - 1), actions=action_lists, offsets=st.booleans())
# Crowded robots touch walls, obstacles and each other, and a ray starting at a contact is
# tangent to within 1e-4 m: ambiguous by design, so more of them than in a free arena (this
# example has 2 of its 96 rays ambiguous, above check_rays' default 1% + 1).
@example(mode="het", seed=1446491, layout=58244459,
         actions=[[0] * 12, [0, 0, 0, 0, 1] + [0] * 7, [0, 0, 0, 0, 1] + [0] * 7, [0, 2, 0, 2] + [0] * 8, [0] * 12],
         offsets=False)
def test_crowded_contacts_match_reference_and_keep_invariants(mode, seed, layout, actions, offsets):
    cfg = CONFIGS[mode]
    batch = ArenaBatch(cfg, A, seed=seed, episode_offsets=offsets)
    shadow = Shadow(cfg, A, seed=seed, episode_offsets=offsets)
    batch.reset()
    shadow.reset()
    rng = np.random.default_rng(layout)
    for i, act in enumerate(actions):
        if i % 3 == 0:
            crowd(batch, rng)
        check_step(batch, shadow, np.array(act, np.int32), check_ray=i == len(actions) - 1, max_ambiguous=0.05)
        check_invariants(batch, batch.obs_np, batch.reward_np)
