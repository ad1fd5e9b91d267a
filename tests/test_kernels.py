"""Every kernel of the simulator against the float64 numpy references of sim_reference.py.

States are set up by writing into the batch's state views (`ArenaBatch.state()` returns
writable numpy views of the Warp arrays on the CPU) and then stepping, so the kernels are
exercised exactly as ArenaBatch launches them.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim_reference import (
    Shadow,
    angle_diff,
    cast_rays_ref,
    paper_encoding,
    penetrations,
    ray_obs_block,
)
from warp_het.sim.arena import ArenaBatch
from warp_het.sim.config import TAG_OBSTACLE, TAG_ROBOT, TAG_ROBOT_ENGAGED, TAG_TASK, TAG_WALL, ArenaConfig

TURN = 1  # an action that moves nobody: robots keep their positions, only headings change


def small(**kw) -> ArenaConfig:
    """A crowded 3-type arena: many contacts per step, so every branch of every kernel runs."""
    base = dict(robots_per_type=(2, 2, 2), tasks_per_label=(2, 2, 2), obstacle_count=3, arena_size=8.0,
                obstacle_radius_range=(0.4, 0.8), task_radius=0.5, ray_count=8)
    base.update(kw)
    return ArenaConfig(**base)


def greedy_actions(batch: ArenaBatch, rng: np.random.Generator, explore: float = 0.25) -> np.ndarray:
    """Steer every robot to the nearest task of its own label (seq/col: of any label for half
    the robots, so wrong interactions happen too), with `explore` random actions."""
    st = batch.state()
    R = batch.robot_count
    out = np.zeros(batch.rows, np.int32)
    for a in range(batch.arena_count):
        for r in range(R):
            p, h, t = st["robot_pos"][a, r], st["robot_heading"][a, r], st["robot_type"][a, r]
            d = st["task_pos"][a] - p
            dist = np.linalg.norm(d, axis=1)
            if r % 2 == 0:
                dist = np.where(st["task_label"][a] == t, dist, np.inf)
            if not np.isfinite(dist.min()) or rng.random() < explore:
                out[a * R + r] = rng.choice(3, p=[0.6, 0.2, 0.2])
                continue
            k = int(np.argmin(dist))
            bearing = angle_diff(math.atan2(d[k, 1], d[k, 0]), h)
            out[a * R + r] = 0 if abs(bearing) < 0.35 else (1 if bearing > 0 else 2)
    return out


def check_rays(batch: ArenaBatch, max_ambiguous: float = 0.01) -> int:
    """ray_dist / ray_tag / obs ray blocks of every robot against the float64 reference.

    Mismatches are allowed only on rays the reference marks ambiguous (tangent to within
    1e-4 m, a near-tie of two different things, a hit at the ray length): returns their count.
    """
    cfg, st = batch.config, batch.state()
    R, off, width = batch.robot_count, cfg.encoding_width + cfg.motion_width, cfg.ray_width
    ambiguous = total = 0
    for a in range(batch.arena_count):
        dist, tag, amb = cast_rays_ref(cfg, st, a)
        got_d, got_t = st["ray_dist"][a].astype(np.float64), st["ray_tag"][a]
        bad = (got_t != tag) | (np.abs(got_d - dist) / cfg.ray_length > 1e-4)
        assert not (bad & ~amb).any(), (
            f"arena {a}: rays {np.argwhere(bad & ~amb)[:5].tolist()} got {got_d[bad & ~amb][:5]} "
            f"tags {got_t[bad & ~amb][:5]}, expected {dist[bad & ~amb][:5]} tags {tag[bad & ~amb][:5]}")
        for r in range(R):
            block = batch.obs_np[a * R + r, off:off + cfg.ray_count * width].astype(np.float64)
            # Obs blocks follow the kernel's own ray_dist/ray_tag exactly, and the reference up to 1e-4.
            np.testing.assert_allclose(block, ray_obs_block(cfg, got_d[r], got_t[r]), atol=1e-6)
            ok = ~amb[r]
            ref = ray_obs_block(cfg, dist[r], tag[r]).reshape(-1, width)
            np.testing.assert_allclose(block.reshape(-1, width)[ok], ref[ok], atol=1e-4)
        ambiguous += int(amb.sum())
        total += amb.size
    assert ambiguous <= max_ambiguous * total + 1
    return ambiguous


def check_step(batch: ArenaBatch, shadow: Shadow, actions: np.ndarray, check_ray: bool = False,
               max_ambiguous: float = 0.01) -> dict:
    """Steps batch and shadow from the batch's current geometry; compares every output (the rays
    with `check_rays(batch, max_ambiguous)` when `check_ray`)."""
    cfg, R = batch.config, batch.robot_count
    shadow.load(batch.state())
    exp_reward, respawned, ended = shadow.step(actions)
    obs, reward, terminated, truncated, info = batch.step(actions)
    st = batch.state()
    assert truncated.tolist() == np.repeat(ended, R).tolist() and not terminated.any()
    assert batch.episode_step.tolist() == [ar.episode_step for ar in shadow.arenas]
    np.testing.assert_allclose(reward, exp_reward, atol=1e-6)
    # Arenas the shadow has re-spawned too: the new episode's layout must match exactly.
    compare_layout(st, shadow, np.flatnonzero(ended))
    E = cfg.encoding_width
    for a, ar in enumerate(shadow.arenas):
        if ended[a]:
            continue
        np.testing.assert_allclose(st["robot_pos"][a], ar.robot_pos, atol=1e-4, err_msg=f"arena {a}")
        assert np.abs(angle_diff(st["robot_heading"][a], ar.heading)).max() < 1e-5
        assert (st["robot_engaged"][a] == ar.engaged).all()
        assert (st["task_label"][a] == ar.task_label).all()
        # Respawned tasks land where the reference's copy of the arena's random stream says.
        np.testing.assert_allclose(st["task_pos"][a], ar.task_pos, atol=1e-4)
        rows = slice(a * R, (a + 1) * R)
        np.testing.assert_allclose(obs[rows, :E], np.stack([paper_encoding(cfg.encoding, t, cfg.type_count)
                                                           for t in ar.types]))
        np.testing.assert_allclose(obs[rows, E], ar.forward, atol=1e-4)
        np.testing.assert_array_equal(obs[rows, E + 1], ar.turn)
        np.testing.assert_allclose(obs[rows, E + 2], np.sin(ar.heading), atol=1e-5)
        np.testing.assert_allclose(obs[rows, E + 3], np.cos(ar.heading), atol=1e-5)
        assert max(penetrations(st, a).values()) <= 1e-4
    if check_ray:
        check_rays(batch, max_ambiguous)
    return {"respawned": respawned, "reset": bool(ended.all()), "ended": ended}


def compare_layout(st: dict, shadow: Shadow, arenas=None) -> None:
    for a, ar in enumerate(shadow.arenas):
        if arenas is not None and a not in arenas:
            continue
        np.testing.assert_allclose(st["obstacle_pos"][a], ar.obstacle_pos.reshape(st["obstacle_pos"][a].shape), atol=1e-5)
        np.testing.assert_allclose(st["obstacle_radius"][a], ar.obstacle_radius, atol=1e-6)
        np.testing.assert_allclose(st["task_pos"][a], ar.task_pos, atol=1e-5)
        np.testing.assert_array_equal(st["task_label"][a], ar.task_label)
        np.testing.assert_allclose(st["robot_pos"][a], ar.robot_pos, atol=1e-5)
        assert np.abs(angle_diff(st["robot_heading"][a], ar.heading)).max() < 1e-6
        assert not st["robot_engaged"][a].any()


def compare_metrics(batch: ArenaBatch, shadow: Shadow) -> None:
    m = batch.metrics()
    for a, ar in enumerate(shadow.arenas):
        ref = ar.m
        assert m["right"][a].tolist() == ref["right"].tolist()
        assert m["wrong"][a].tolist() == ref["wrong"].tolist()
        assert m["task_completion"][a] == ref["right"].sum()
        assert m["full_completions"][a] == ref["full"]
        assert m["interaction_count"][a].tolist() == ref["delay_count"].tolist()
        assert m["waiting_count"][a].tolist() == ref["wait_count"].tolist()
        assert m["steps"][a] == ref["steps"]
        assert m["spawn_failures"][a] == ref["spawn_failures"] == 0
        np.testing.assert_allclose(m["cum_reward"][a], ref["cum_reward"], atol=1e-5)
        with np.errstate(invalid="ignore", divide="ignore"):
            delay = np.where(ref["delay_count"] > 0, ref["delay_sum"] / np.maximum(ref["delay_count"], 1), np.nan)
            wait = np.where(ref["wait_count"] > 0, ref["wait_sum"] / np.maximum(ref["wait_count"], 1), np.nan)
        np.testing.assert_allclose(m["interaction_delay"][a], delay, equal_nan=True)
        np.testing.assert_allclose(m["waiting"][a], wait, equal_nan=True)


# ---------------------------------------------------------------------------------------------
# spawn
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("seed,first_arena", [(0, 0), (12345, 7)])
def test_spawn_matches_reference_exactly(seed, first_arena):
    cfg = small(mode="seq")
    batch = ArenaBatch(cfg, 3, seed=seed, first_arena=first_arena)
    shadow = Shadow(cfg, 3, seed=seed, first_arena=first_arena)
    batch.reset()
    shadow.reset()
    st = batch.state()
    compare_layout(st, shadow)
    assert st["task_label"].tolist() == [[0] * 6] * 3  # seq: every chain starts at stage A
    lo, hi = cfg.obstacle_radius_range
    assert ((st["obstacle_radius"] >= lo) & (st["obstacle_radius"] <= hi)).all()
    assert ((st["robot_heading"] >= -math.pi) & (st["robot_heading"] <= math.pi)).all()
    # Everything keeps the spawn margin from everything else and from the walls.
    m = cfg.spawn_margin - 1e-5
    for a in range(3):
        c = np.concatenate([st["obstacle_pos"][a], st["task_pos"][a], st["robot_pos"][a]]).astype(np.float64)
        q = np.concatenate([st["obstacle_radius"][a], st["task_radius"][a], st["robot_radius"][a]]).astype(np.float64)
        gap = np.linalg.norm(c[:, None] - c[None], axis=2) - q[:, None] - q[None]
        np.fill_diagonal(gap, np.inf)
        assert gap.min() >= m
        assert (np.abs(c).max(axis=1) + q).max() <= cfg.arena_size / 2 - m
    assert batch.metrics()["spawn_failures"].tolist() == [0, 0, 0]


def test_het_spawn_labels_are_fixed_per_slot():
    cfg = small()
    batch = ArenaBatch(cfg, 2, seed=3)
    batch.reset()
    assert batch.state()["task_label"].tolist() == [[0, 0, 1, 1, 2, 2]] * 2
    assert batch.state()["robot_type"].tolist() == [[0, 0, 1, 1, 2, 2]] * 2


# ---------------------------------------------------------------------------------------------
# motion: apply_actions and write_self_obs
# ---------------------------------------------------------------------------------------------
def open_floor(types=(2, 2), **kw) -> ArenaConfig:
    base = dict(robots_per_type=types, tasks_per_label=(1,) * len(types), obstacle_count=0, arena_size=12.0,
                ray_count=4)
    base.update(kw)
    return ArenaConfig(**base)


def park_tasks(st, a):
    """Tasks into the corners, far from the robots placed near the centre."""
    T = st["task_pos"].shape[1]
    for k in range(T):
        st["task_pos"][a, k] = [(-5.0 + 10.0 * (k % 2)), (-5.0 + 10.0 * ((k // 2) % 2))]


def test_apply_actions_differential_drive_per_type():
    cfg = open_floor(types=(2, 2), robot_speed=(1.0, 2.5), robot_turn_rate=(90.0, 30.0), dt=0.2, mode="col")
    batch = ArenaBatch(cfg, 2, seed=1)
    batch.reset()
    st = batch.state()
    headings = np.array([[0.3, -2.0, 3.1, -3.1], [1.0, 0.0, -0.5, -3.1]], np.float32)
    for a in range(2):
        park_tasks(st, a)
        st["robot_pos"][a] = [[-2.0, -2.0], [2.0, -2.0], [-2.0, 2.0], [2.0, 2.0]]
        st["robot_heading"][a] = headings[a]
    st["robot_engaged"][1, 1] = 1  # held at task 0: ignores its action (a task far away; no contact needed)
    start = st["robot_pos"].astype(np.float64).copy()
    actions = np.array([0, 1, 1, 0, 1, 0, 0, 2], np.int32)
    obs, *_ = batch.step(actions)
    st = batch.state()
    speed = np.array([1.0, 1.0, 2.5, 2.5])
    rate = np.radians([90.0, 90.0, 30.0, 30.0])
    E = cfg.encoding_width
    for a in range(2):
        for r in range(4):
            act, h0, eng = actions[a * 4 + r], float(headings[a, r]), (a, r) == (1, 1)
            move = 0.0 if eng or act != 0 else speed[r] * 0.2
            turn = 0.0 if eng else {0: 0.0, 1: 1.0, 2: -1.0}[act]
            exp_pos = start[a, r] + move * np.array([math.cos(h0), math.sin(h0)])
            exp_h = h0 + turn * rate[r] * 0.2
            np.testing.assert_allclose(st["robot_pos"][a, r], exp_pos, atol=1e-5)
            assert abs(angle_diff(st["robot_heading"][a, r], exp_h)) < 1e-5
            assert -math.pi <= st["robot_heading"][a, r] < math.pi  # wrapped
            row = obs[a * 4 + r]
            assert row[E] == pytest.approx(1.0 if move else 0.0, abs=1e-5)  # achieved / requested forward
            assert row[E + 1] == turn
            assert row[E + 2] == pytest.approx(math.sin(exp_h), abs=1e-5)
            assert row[E + 3] == pytest.approx(math.cos(exp_h), abs=1e-5)
    # Wrap-around both ways: 3.1 + 6 deg crosses +pi, -3.1 - 6 deg crosses -pi.
    assert st["robot_heading"][0, 2] == pytest.approx(3.1 + math.radians(6.0) - 2 * math.pi, abs=1e-5)
    assert st["robot_heading"][1, 3] == pytest.approx(-3.1 - math.radians(6.0) + 2 * math.pi, abs=1e-5)


@pytest.mark.parametrize("kind", ["ste", "ohe", "none", "ohe_centered", "ohe_scaled"])
def test_write_self_obs_encoding_rows(kind):
    cfg = open_floor(types=(1, 1, 1), encoding=kind)
    batch = ArenaBatch(cfg, 1, seed=0)
    obs = batch.reset()
    E = cfg.encoding_width
    assert E == 1 + 3 + 3
    expected = np.stack([paper_encoding(kind, t, 3) for t in range(3)])
    np.testing.assert_allclose(obs[:, :E], expected, rtol=0, atol=1e-7)  # 1/3 rounds in float32
    # Own motion after a reset: nothing achieved yet, heading as sin/cos.
    h = batch.state()["robot_heading"][0]
    np.testing.assert_array_equal(obs[:, E:E + 2], 0.0)
    np.testing.assert_allclose(obs[:, E + 2], np.sin(h), atol=1e-6)
    np.testing.assert_allclose(obs[:, E + 3], np.cos(h), atol=1e-6)


# ---------------------------------------------------------------------------------------------
# collision
# ---------------------------------------------------------------------------------------------
def test_collision_crafted_contacts():
    """Head-on into an obstacle, into a wall, into a robot, into a task, sliding at a glance."""
    cfg = open_floor(types=(5,), obstacle_count=2, robot_speed=2.0, dt=0.1, obstacle_radius_range=(0.5, 0.5),
                     tasks_per_label=(2,))
    batch = ArenaBatch(cfg, 1, seed=0)
    batch.reset()
    st = batch.state()
    st["obstacle_pos"][0] = [[0.0, 0.0], [0.0, 4.0]]
    st["obstacle_radius"][0] = [0.5, 0.5]
    st["task_pos"][0] = [[-4.0, -4.0], [4.0, 4.0]]
    gap = 0.05
    st["robot_pos"][0] = [
        [-(0.8 + gap), 0.0],       # 0: head-on into obstacle 0 (wants 0.2, can do 0.05)
        [6.0 - 0.3 - 0.1, -3.0],   # 1: into the east wall (0.1 of room)
        [-4.0, 3.0],               # 2: forward into robot 3
        [-4.0 + 0.6 + 0.08, 3.0],  # 3: turns
        [-4.0 + 0.7 + 0.02, -4.0 + 0.3], # 4: glancing the task at (-4, -4) from above-right
    ]
    st["robot_heading"][0] = [0.0, 0.0, 0.0, 0.0, math.pi]
    batch.step(np.array([0, 0, 0, 1, 0], np.int32))
    st = batch.state()
    p = st["robot_pos"][0].astype(np.float64)
    np.testing.assert_allclose(p[0], [-0.8, 0.0], atol=1e-5)
    np.testing.assert_allclose(p[1], [5.7, -3.0], atol=1e-5)
    np.testing.assert_allclose(p[2], [-4.0 + 0.08, 3.0], atol=1e-5)
    # Robot 4 slides around the task: it ends touching it, moved partly along -x.
    d = np.linalg.norm(p[4] - [-4.0, -4.0])
    assert d == pytest.approx(0.7, abs=1e-4)
    assert p[4, 0] < -4.0 + 0.72 - 0.05 and p[4, 1] > -3.7 + 0.03
    E = cfg.encoding_width
    np.testing.assert_allclose(batch.obs_np[:5, E], [0.25, 0.5, 0.4, 0.0, (-3.28 - p[4, 0]) / 0.2], atol=1e-4)
    assert max(penetrations(st, 0).values()) <= 1e-4


def test_collision_corner_and_slot_order():
    """A robot squeezed into a corner stays inside; two robots driving at each other: the first
    (slot order) takes the free space, the second stops against it."""
    cfg = open_floor(types=(3,), obstacle_count=0, robot_speed=3.0, dt=0.1, tasks_per_label=(1,))
    batch = ArenaBatch(cfg, 1, seed=0)
    batch.reset()
    st = batch.state()
    st["task_pos"][0] = [[5.0, -5.0]]
    st["robot_pos"][0] = [[-5.6, -5.6], [0.0, 0.0], [1.0, 0.0]]
    st["robot_heading"][0] = [-3 * math.pi / 4, 0.0, math.pi]
    batch.step(np.array([0, 0, 0], np.int32))
    p = batch.state()["robot_pos"][0].astype(np.float64)
    np.testing.assert_allclose(p[0], [-5.7, -5.7], atol=1e-5)  # clamped into the corner
    np.testing.assert_allclose(p[1], [0.3, 0.0], atol=1e-5)    # full 0.3 m move: touching robot 2
    np.testing.assert_allclose(p[2], [0.9, 0.0], atol=1e-5)    # 0.1 m until it touches robot 1
    assert max(penetrations(batch.state(), 0).values()) <= 1e-4


def test_collision_slides_into_a_task_pushed_there_by_an_obstacle():
    """Regression: the kernel used to skip tasks further than |move| + radii from the start.
    An obstacle's push-out can carry the robot a few mm beyond |move|, into such a task; the
    final overlap check then blocked the whole move. Now it slides, touching both."""
    cfg = open_floor(types=(1, 1), tasks_per_label=(0, 1), obstacle_count=1, robot_speed=4.5, dt=0.1,
                     obstacle_radius_range=(0.5, 0.6))
    batch = ArenaBatch(cfg, 1, seed=0)
    batch.reset()
    st = batch.state()
    obstacle, q, task = (0.4320677493577273, -0.7939612167174357), 0.5516015028371762, (1.1409014308465881, 0.1451686436259836)
    st["obstacle_pos"][0, 0], st["obstacle_radius"][0, 0], st["task_pos"][0, 0] = obstacle, q, task
    st["robot_pos"][0] = [(0.0, 0.0), (-4.0, -4.0)]
    st["robot_heading"][0] = [0.0, 0.0]
    batch.step(np.array([0, TURN], np.int32))
    p = batch.state()["robot_pos"][0, 0].astype(np.float64)
    np.testing.assert_allclose(p, [0.44641056, 0.05751921], atol=1e-4)
    assert np.linalg.norm(p - obstacle) == pytest.approx(0.3 + q, abs=1e-4)
    assert np.linalg.norm(p - task) >= 0.7 - 1e-4
    assert batch.obs_np[0, cfg.encoding_width] > 0.9
    assert max(penetrations(batch.state(), 0).values()) <= 1e-4


# ---------------------------------------------------------------------------------------------
# full steps against the reference: motion + collision + tasks (+ respawn) + own-motion obs
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("mode", ["het", "seq", "col"])
def test_steps_match_reference(mode):
    types = (2, 2) if mode == "col" else (2, 2, 2)
    cfg = small(mode=mode, robots_per_type=types, tasks_per_label=(3,) * len(types), episode_length=150)
    A = 3
    batch = ArenaBatch(cfg, A, seed=11, first_arena=1)
    shadow = Shadow(cfg, A, seed=11, first_arena=1)
    batch.reset()
    shadow.reset()
    compare_layout(batch.state(), shadow)
    rng = np.random.default_rng(5)
    resets = respawns = 0
    for step in range(200):
        out = check_step(batch, shadow, greedy_actions(batch, rng), check_ray=step % 15 == 0)
        resets += out["reset"]
        respawns += sum(len(r) for r in out["respawned"])
    compare_metrics(batch, shadow)
    m = batch.metrics()
    # The run must have exercised the interesting branches.
    assert resets == 1 and respawns >= 3
    assert m["right"].sum() >= 20 and m["wrong"].sum() >= 10 and m["full_completions"].sum() >= 4
    if mode == "col":
        assert m["waiting_count"].sum() >= 5
    if mode == "seq":
        assert m["right"][:, 1:].sum() >= 3  # later stages of the chains were done too


@pytest.mark.parametrize("mode", ["seq", "col"])
def test_staggered_episodes_match_reference(mode):
    """With episode offsets every arena runs its own clock: per-row truncation, per-arena
    re-spawns and delays counted in the arena's own steps follow the reference."""
    types = (2, 2)
    cfg = small(mode=mode, robots_per_type=types, tasks_per_label=(3,) * len(types), episode_length=12)
    A = 4
    batch = ArenaBatch(cfg, A, seed=7, first_arena=3, episode_offsets=True)
    shadow = Shadow(cfg, A, seed=7, first_arena=3, episode_offsets=True)
    batch.reset()
    shadow.reset()
    compare_layout(batch.state(), shadow)
    starts = batch.episode_step
    assert starts.tolist() == shadow.offsets and len(set(starts.tolist())) == A  # 4 different offsets
    rng = np.random.default_rng(3)
    ends = np.zeros(A, int)
    for step in range(40):
        out = check_step(batch, shadow, greedy_actions(batch, rng), check_ray=step % 10 == 0)
        assert out["ended"].sum() <= 1  # 4 arenas on 12 offsets spread by the golden ratio: one at a time
        ends += out["ended"]
    compare_metrics(batch, shadow)
    # First episode: 12 - offset steps, then one per 12 steps.
    assert ends.tolist() == [1 + (40 - (12 - int(o))) // 12 for o in starts]
    assert batch.metrics()["interaction_count"].sum() >= 5  # delays (in own steps) were compared


@pytest.mark.parametrize("types,mode", [(1, "het"), (2, "col"), (3, "seq"), (5, "col")])
def test_table_i_presets_match_reference(types, mode):
    """The full-size presets (20 m, 8 obstacles, 50-60 tasks, 16 rays; N = 5 beyond the paper),
    across an auto-reset."""
    from warp_het.sim import presets

    cfg = presets.by_types(types, mode=mode, episode_length=40)
    batch = ArenaBatch(cfg, 2, seed=types)
    shadow = Shadow(cfg, 2, seed=types)
    batch.reset()
    shadow.reset()
    compare_layout(batch.state(), shadow)
    rng = np.random.default_rng(types)
    for step in range(50):
        check_step(batch, shadow, greedy_actions(batch, rng), check_ray=step in (0, 45))
    compare_metrics(batch, shadow)
    assert batch.metrics()["right"].sum() >= 3


# ---------------------------------------------------------------------------------------------
# rays
# ---------------------------------------------------------------------------------------------
def scatter(batch: ArenaBatch, rng: np.random.Generator, overlap: bool = False) -> None:
    """Random geometry in every arena (freely overlapping if asked, else non-overlapping), random
    headings, task labels and engagement flags."""
    st = batch.state()
    half = batch.config.arena_size / 2
    for a in range(batch.arena_count):
        placed: list = []
        for name in ("obstacle", "task", "robot"):
            pos, rad = st[f"{name}_pos"][a], st[f"{name}_radius"][a]
            for i in range(len(rad)):
                q = float(rad[i])
                for _ in range(500):
                    p = rng.uniform(-half + q, half - q, 2)
                    if overlap or all(np.linalg.norm(p - c) >= q + qc for c, qc in placed):
                        break
                pos[i] = p
                placed.append((p, q))
    st["robot_heading"][...] = rng.uniform(-math.pi, math.pi, st["robot_heading"].shape)
    st["robot_engaged"][...] = (rng.random(st["robot_engaged"].shape) < 0.3).astype(np.int32)
    st["task_label"][...] = rng.integers(0, batch.type_count, st["task_label"].shape)


@pytest.mark.parametrize("fov,rays", [(360.0, 16), (120.0, 5), (90.0, 1)])
def test_rays_match_reference_random_arenas(fov, rays):
    # col mode keeps engaged flags as written (engaged robots are only released by a completion).
    cfg = small(mode="col", ray_fov_deg=fov, ray_count=rays, ray_length=5.0, ray_cast_radius=0.15)
    batch = ArenaBatch(cfg, 4, seed=2)
    batch.reset()
    rng = np.random.default_rng(rays)
    tags_seen = set()
    amb = 0
    for trial in range(6):
        scatter(batch, rng, overlap=trial % 2 == 1)
        batch.step(np.full(batch.rows, TURN, np.int32))  # nobody moves; rays cast from the new state
        amb += check_rays(batch, max_ambiguous=0.1 if trial % 2 else 0.01)
        tags_seen |= set(np.unique(batch.state()["ray_tag"]).tolist())
    expected = {-1, TAG_WALL, TAG_OBSTACLE, TAG_ROBOT, TAG_ROBOT_ENGAGED} | {TAG_TASK + i for i in range(3)}
    if rays >= 5:
        assert tags_seen == expected


def test_rays_match_reference_after_real_steps():
    cfg = small(ray_count=16)
    batch = ArenaBatch(cfg, 3, seed=9)
    batch.reset()
    rng = np.random.default_rng(0)
    check_rays(batch)
    for _ in range(10):
        batch.step(greedy_actions(batch, rng))
    check_rays(batch)


def analytic_batch(ray_count=4, **kw):
    """The casting robot (slot 1, type B) at the origin heading +x; one obstacle, one task
    (label A: the caster touching it is a wrong interaction, which changes nothing) and the
    other robot (slot 0), each placed by `place_and_cast`. 10 m arena, cast radius 0.2."""
    base = dict(robots_per_type=(1, 1), tasks_per_label=(1, 0), obstacle_count=1, arena_size=10.0,
                ray_count=ray_count, ray_length=8.0, ray_cast_radius=0.2, obstacle_radius_range=(0.5, 0.5),
                robot_turn_rate=1e-4, mode="col")
    base.update(kw)
    cfg = ArenaConfig(**base)
    batch = ArenaBatch(cfg, 1, seed=0)
    batch.reset()
    return batch


def place_and_cast(batch, robot0=(0.0, 0.0), obstacle=(0.0, -3.5), task=(-3.5, 3.5), robot1=(3.5, 3.5)):
    st = batch.state()
    st["robot_pos"][0] = [robot1, robot0]
    st["robot_heading"][0] = [math.pi / 2, 0.0]
    st["obstacle_pos"][0, 0] = obstacle
    st["obstacle_radius"][0, 0] = 0.5
    st["task_pos"][0, 0] = task
    batch.step(np.full(batch.rows, TURN, np.int32))  # a 1e-5 deg turn: the geometry is as placed
    st = batch.state()
    return st["ray_dist"][0, 1].astype(np.float64), st["ray_tag"][0, 1], batch.obs_np[1].astype(np.float64)


def test_ray_analytic_hit_miss_wall():
    batch = analytic_batch()
    dist, tag, obs = place_and_cast(batch, obstacle=(3.0, 0.0), task=(0.0, 2.5), robot1=(-2.0, 0.0))
    # +x: obstacle, surface at 3 - 0.5, sphere-cast reaches it 0.2 earlier.
    assert tag[0] == TAG_OBSTACLE and dist[0] == pytest.approx(2.3, abs=1e-5)
    # +y: task of label A (tag 4), inflated radius 0.4 + 0.2.
    assert tag[1] == TAG_TASK + 0 and dist[1] == pytest.approx(1.9, abs=1e-5)
    # -x: the other robot (radius 0.3): 2 - 0.5.
    assert tag[2] == TAG_ROBOT and dist[2] == pytest.approx(1.5, abs=1e-5)
    # -y: the wall at -5, moved in by the cast radius.
    assert tag[3] == TAG_WALL and dist[3] == pytest.approx(4.8, abs=1e-5)
    cfg = batch.config
    off, w, n = cfg.encoding_width + cfg.motion_width, cfg.ray_width, cfg.tag_count
    blocks = obs[off:].reshape(4, w)
    for k, t in enumerate(tag):
        onehot = np.zeros(n)
        onehot[t] = 1
        np.testing.assert_array_equal(blocks[k, :n], onehot)
        assert blocks[k, n] == 0.0
        assert blocks[k, n + 1] == pytest.approx(dist[k] / 8.0, abs=1e-6)
    # Engaged robots get their own tag.
    batch.state()["robot_engaged"][0, 0] = 1
    dist, tag, _ = place_and_cast(batch, obstacle=(3.0, 0.0), task=(0.0, 2.5), robot1=(-2.0, 0.0))
    assert tag[2] == TAG_ROBOT_ENGAGED and dist[2] == pytest.approx(1.5, abs=1e-5)


def test_ray_analytic_no_hit_within_length():
    batch = analytic_batch(ray_length=3.0)
    # Everything beyond 3 m of sphere-cast travel, walls at 4.8: all four rays see nothing.
    dist, tag, obs = place_and_cast(batch, obstacle=(3.75, 0.0), task=(0.0, 3.65), robot1=(-3.55, 0.0))
    assert tag.tolist() == [-1, -1, -1, -1]
    np.testing.assert_allclose(dist, 3.0)
    cfg = batch.config
    off, w, n = cfg.encoding_width + cfg.motion_width, cfg.ray_width, cfg.tag_count
    blocks = obs[off:].reshape(4, w)
    np.testing.assert_array_equal(blocks[:, :n], 0.0)
    np.testing.assert_array_equal(blocks[:, n], 1.0)
    np.testing.assert_allclose(blocks[:, n + 1], 1.0)
    # Just inside the length: the obstacle at 3.65 - 0.7 = 2.95 is hit.
    dist, tag, _ = place_and_cast(batch, obstacle=(3.65, 0.0), task=(0.0, 3.65), robot1=(-3.55, 0.0))
    assert tag[0] == TAG_OBSTACLE and dist[0] == pytest.approx(2.95, abs=1e-5)


def test_ray_analytic_tangent_and_grazing():
    batch = analytic_batch()
    q = 0.5 + 0.2  # inflated obstacle radius
    # Grazing 1 mm inside the inflated rim: hit at 3 - sqrt(q^2 - (q - 1e-3)^2).
    dist, tag, _ = place_and_cast(batch, obstacle=(3.0, q - 1e-3))
    assert tag[0] == TAG_OBSTACLE
    assert dist[0] == pytest.approx(3.0 - math.sqrt(q * q - (q - 1e-3) ** 2), abs=1e-4)
    # 1 mm outside: a miss (ray 0 then sees the east wall at 4.8).
    dist, tag, _ = place_and_cast(batch, obstacle=(3.0, q + 1e-3))
    assert tag[0] == TAG_WALL and dist[0] == pytest.approx(4.8, abs=1e-5)
    # Exactly tangent: either answer is right up to rounding, but a hit must be at the tangent point.
    dist, tag, _ = place_and_cast(batch, obstacle=(3.0, q))
    assert (tag[0] == TAG_OBSTACLE and abs(dist[0] - 3.0) < 0.02) or (tag[0] == TAG_WALL and dist[0] == pytest.approx(4.8, abs=1e-5))
    # A disc behind the ray's origin (ray 0 points away from it) is never hit by ray 0.
    dist, tag, _ = place_and_cast(batch, obstacle=(-2.0, 0.0), robot1=(3.5, 3.5))
    assert tag[0] == TAG_WALL and tag[2] == TAG_OBSTACLE and dist[2] == pytest.approx(1.3, abs=1e-5)


def test_ray_analytic_origin_inside_disc():
    batch = analytic_batch()
    # The origin 0.6 from the obstacle centre: inside its inflated (0.7) disc -> every ray hits it at 0.
    dist, tag, obs = place_and_cast(batch, obstacle=(0.6, 0.0))
    assert tag.tolist() == [TAG_OBSTACLE] * 4
    np.testing.assert_array_equal(dist, 0.0)
    cfg = batch.config
    off, w, n = cfg.encoding_width + cfg.motion_width, cfg.ray_width, cfg.tag_count
    blocks = obs[off:].reshape(4, w)
    np.testing.assert_array_equal(blocks[:, TAG_OBSTACLE], 1.0)
    np.testing.assert_array_equal(blocks[:, n:], 0.0)  # no-hit flag 0, distance 0
    # Inside an inflated task disc.
    dist, tag, _ = place_and_cast(batch, task=(0.0, 0.55))
    assert tag.tolist() == [TAG_TASK] * 4 and dist.tolist() == [0.0] * 4


def test_ray_partial_fan_directions():
    # 3 rays over 90 deg: -45, 0, +45 relative to the heading.
    batch = analytic_batch(ray_count=3, ray_fov_deg=90.0)
    s = 3.0 / math.sqrt(2)
    dist, tag, _ = place_and_cast(batch, obstacle=(s, s), task=(s, -s), robot1=(-3.0, 0.0))
    assert tag.tolist() == [TAG_TASK, TAG_WALL, TAG_OBSTACLE]
    assert dist[0] == pytest.approx(3.0 - 0.6, abs=1e-5) and dist[2] == pytest.approx(2.3, abs=1e-5)
    assert dist[1] == pytest.approx(4.8, abs=1e-5)


def test_kernels_take_the_structs_and_few_arguments():
    """Every launch passes the named structs plus its per-step inputs/outputs (no long lists of
    positional arrays that could be swapped silently), and every struct member is allocated."""
    import warp as wp

    from kernels import collision, motion, rays, spawn, tasks
    from kernels.structs import ArenaMetrics, ArenaModel, ArenaState

    kernels = [obj for mod in (collision, motion, spawn, tasks) for obj in vars(mod).values()
               if isinstance(obj, wp.Kernel)] + [rays.cast_rays_kernel(8)]
    assert len(kernels) == 7
    for kernel in kernels:
        args = [(a.label, a.type) for a in kernel.adj.args]
        assert len(args) <= 5, (kernel.key, args)
        assert any(t in (ArenaModel, ArenaState) for _, t in args), kernel.key
    batch = ArenaBatch(small(), 2, seed=0)
    for struct, cls in ((batch.model, ArenaModel), (batch.sim_state, ArenaState), (batch.sim_metrics, ArenaMetrics)):
        for name, var in cls.vars.items():
            value = getattr(struct, name)
            if isinstance(var.type, wp.array):  # an array member (the annotation is a typed empty array)
                assert isinstance(value, wp.array) and value.device.is_cpu, name
                if cls is not ArenaModel:
                    assert value.shape[0] == 2, name  # leading arena axis
