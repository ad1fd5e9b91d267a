"""ArenaBatch: determinism, arena-split independence, truncation/auto-reset, metrics, buffers,
bad actions, and a Warp debug-mode (bounds-checked) run in a subprocess."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from test_kernels import greedy_actions
from warp_het.sim.arena import ArenaBatch
from warp_het.sim.config import ArenaConfig

ROOT = Path(__file__).resolve().parents[1]


def cfg_for(mode="het", **kw) -> ArenaConfig:
    base = dict(robots_per_type=(2, 2, 2), tasks_per_label=(2, 2, 2), obstacle_count=3, arena_size=8.0,
                obstacle_radius_range=(0.4, 0.8), task_radius=0.5, ray_count=8, mode=mode, episode_length=25)
    base.update(kw)
    return ArenaConfig(**base)


def actions_for(rows: int, steps: int, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).choice(3, size=(steps, rows), p=[0.6, 0.2, 0.2]).astype(np.int32)


def run(batch: ArenaBatch, actions: np.ndarray):
    obs = [batch.reset().copy()]
    rewards, finals = [], []
    for act in actions:
        o, r, term, trunc, info = batch.step(act)
        obs.append(o.copy())
        rewards.append(r.copy())
        finals.append(info["final_obs"].copy() if "final_obs" in info else None)
    return np.stack(obs), np.stack(rewards), finals


def metrics_equal(m1: dict, m2: dict) -> None:
    assert m1.keys() == m2.keys()
    for k in m1:
        np.testing.assert_array_equal(m1[k], m2[k], err_msg=k)


@pytest.mark.parametrize("mode", ["het", "col"])
def test_same_seed_same_trajectory_different_seed_differs(mode):
    cfg = cfg_for(mode)
    acts = actions_for(2 * cfg.robot_count, 60)
    a, b, c = (ArenaBatch(cfg, 2, seed=s) for s in (7, 7, 8))
    obs_a, rew_a, _ = run(a, acts)
    obs_b, rew_b, _ = run(b, acts)
    obs_c, rew_c, _ = run(c, acts)
    np.testing.assert_array_equal(obs_a, obs_b)
    np.testing.assert_array_equal(rew_a, rew_b)
    metrics_equal(a.metrics(), b.metrics())
    for name in ("robot_pos", "task_pos", "obstacle_pos", "task_label", "robot_engaged"):
        np.testing.assert_array_equal(a.state()[name], b.state()[name])
    assert not np.array_equal(obs_a[0], obs_c[0])  # a different layout from the first observation on
    assert not np.array_equal(a.state()["robot_pos"], c.state()["robot_pos"])
    assert np.abs(rew_a).sum() > 0  # something happened


@pytest.mark.parametrize("mode", ["seq", "col"])
def test_batch_equals_the_same_arenas_stepped_alone(mode):
    cfg = cfg_for(mode)
    R, A, steps = cfg.robot_count, 4, 60  # 60 steps: two auto-resets at 25 and 50
    acts = actions_for(A * R, steps, seed=3)
    whole = ArenaBatch(cfg, A, seed=21)
    obs_w, rew_w, fin_w = run(whole, acts)
    m_w = whole.metrics()
    alone = [ArenaBatch(cfg, 1, seed=21, first_arena=i) for i in range(A)]
    for i, single in enumerate(alone):
        rows = slice(i * R, (i + 1) * R)
        obs_s, rew_s, fin_s = run(single, acts[:, rows])
        np.testing.assert_array_equal(obs_s, obs_w[:, rows])
        np.testing.assert_array_equal(rew_s, rew_w[:, rows])
        for fs, fw in zip(fin_s, fin_w):
            assert (fs is None) == (fw is None)
            if fs is not None:
                np.testing.assert_array_equal(fs, fw[rows])
        m_s = single.metrics()
        for k in m_w:
            np.testing.assert_array_equal(m_s[k], m_w[k][i:i + 1], err_msg=k)
    # A batch holding arenas 2..3 reproduces exactly those arenas too.
    tail = ArenaBatch(cfg, 2, seed=21, first_arena=2)
    obs_t, rew_t, _ = run(tail, acts[:, 2 * R:])
    np.testing.assert_array_equal(obs_t, obs_w[:, 2 * R:])
    np.testing.assert_array_equal(rew_t, rew_w[:, 2 * R:])
    assert sum(f is not None for f in fin_w) == 2


def test_truncation_auto_reset_and_metrics_across_episodes():
    cfg = cfg_for("het", episode_length=5)
    batch = ArenaBatch(cfg, 3, seed=2)
    first = batch.reset().copy()
    rng = np.random.default_rng(0)
    E = cfg.encoding_width
    total_reward = np.zeros(3)
    for episode in range(3):
        for t in range(5):
            acts = greedy_actions(batch, rng)
            before = batch.state()["robot_pos"].copy()
            obs, reward, term, trunc, info = batch.step(acts)
            total_reward += reward.reshape(3, -1).sum(axis=1)
            assert term.shape == trunc.shape == (batch.rows,) and not term.any()
            if t < 4:
                assert not trunc.any() and "final_obs" not in info
                continue
            assert trunc.all() and "final_obs" in info
            final = info["final_obs"]
            assert final.shape == obs.shape and not np.shares_memory(final, obs)
            # final_obs is the last step's observation: its turn entries follow the actions taken;
            # obs is the first observation of the new episode: nothing achieved, no turn.
            turn = np.select([acts == 1, acts == 2], [1.0, -1.0], 0.0)
            np.testing.assert_array_equal(final[:, E + 1], turn)
            np.testing.assert_array_equal(obs[:, E:E + 2], 0.0)
            st = batch.state()
            assert not st["robot_engaged"].any()
            assert st["task_label"].tolist() == [cfg.initial_task_labels()] * 3
            assert not np.allclose(st["robot_pos"], before, atol=1e-3)  # re-spawned
            if episode == 0:
                assert not np.array_equal(obs, first)  # a new layout, not a replay of the first
    m = batch.metrics()
    assert m["steps"].tolist() == [15, 15, 15]  # counters run across the auto-resets
    np.testing.assert_allclose(m["cum_reward"], total_reward, atol=1e-5)
    m2 = batch.metrics(reset=True)
    metrics_equal(m, m2)
    z = batch.metrics()
    assert z["steps"].tolist() == [0, 0, 0] and z["cum_reward"].tolist() == [0.0, 0.0, 0.0]
    assert z["right"].sum() == z["wrong"].sum() == z["full_completions"].sum() == 0
    assert np.isnan(z["interaction_delay"]).all() and np.isnan(z["waiting"]).all()
    batch.step(np.zeros(batch.rows, np.int32))
    assert batch.metrics()["steps"].tolist() == [1, 1, 1]


def test_state_views_shapes_and_dtypes():
    cfg = cfg_for("col")
    batch = ArenaBatch(cfg, 3, seed=0)
    batch.reset()
    st = batch.state()
    A, R, T, O, K = 3, cfg.robot_count, cfg.task_count, cfg.obstacle_count, cfg.ray_count
    shapes = {"robot_pos": (A, R, 2), "robot_heading": (A, R), "robot_type": (A, R), "robot_engaged": (A, R),
              "robot_radius": (A, R), "task_pos": (A, T, 2), "task_label": (A, T), "task_radius": (A, T),
              "obstacle_pos": (A, O, 2), "obstacle_radius": (A, O), "ray_dist": (A, R, K), "ray_tag": (A, R, K),
              "arena_bounds": (4,)}
    assert {k: v.shape for k, v in st.items()} == shapes
    for name in ("robot_pos", "robot_heading", "robot_radius", "task_pos", "task_radius", "ray_dist", "arena_bounds"):
        assert st[name].dtype == np.float32, name
    for name in ("robot_type", "robot_engaged", "task_label", "ray_tag"):
        assert st[name].dtype == np.int32, name
    np.testing.assert_array_equal(st["arena_bounds"], [-4, -4, 4, 4])
    np.testing.assert_allclose(st["robot_radius"], 0.3)
    np.testing.assert_allclose(st["task_radius"], 0.5)
    # Views: a write shows up in the next read-out, and the kernels use it.
    st["robot_pos"][0, 0] = (1.5, -2.5)
    assert batch.state()["robot_pos"][0, 0].tolist() == [1.5, -2.5]
    assert batch.obs_np.shape == (A * R, cfg.obs_dim) and batch.obs_np.dtype == np.float32


def test_reset_restarts_the_episode_clock():
    batch = ArenaBatch(cfg_for(episode_length=4), 1, seed=0)
    batch.reset()
    for _ in range(3):
        assert not batch.step(np.zeros(batch.rows, np.int32))[3].any()
    batch.reset()
    for _ in range(3):
        assert not batch.step(np.zeros(batch.rows, np.int32))[3].any()
    assert batch.step(np.zeros(batch.rows, np.int32))[3].all()


def test_caller_buffers_are_written_in_place():
    cfg = cfg_for()
    rows = 2 * cfg.robot_count
    obs = np.zeros((rows, cfg.obs_dim), np.float32)
    rew = np.zeros(rows, np.float32)
    act = np.zeros(rows, np.int32)
    batch = ArenaBatch(cfg, 2, seed=5, obs_buffer=obs, reward_buffer=rew, action_buffer=act)
    ref = ArenaBatch(cfg, 2, seed=5)
    o = batch.reset()
    np.testing.assert_array_equal(obs, ref.reset())
    assert np.shares_memory(o, obs)
    rng = np.random.default_rng(0)
    for _ in range(10):
        act[:] = greedy_actions(batch, rng)
        o, r, *_ = batch.step()  # actions read from the caller's buffer
        o2, r2, *_ = ref.step(act.copy())
        assert np.shares_memory(o, obs) and np.shares_memory(r, rew)
        np.testing.assert_array_equal(obs, o2)
        np.testing.assert_array_equal(rew, r2)
    act[3] = 5
    with pytest.raises(ValueError, match=r"actions must be in \{0, 1, 2\}"):
        batch.step()
    with pytest.raises(ValueError, match="obs_buffer"):
        ArenaBatch(cfg, 2, obs_buffer=np.zeros((rows, cfg.obs_dim + 1), np.float32))
    with pytest.raises(ValueError, match="reward_buffer"):
        ArenaBatch(cfg, 2, reward_buffer=np.zeros(rows, np.float64))
    with pytest.raises(ValueError, match="action_buffer"):
        ArenaBatch(cfg, 2, action_buffer=np.zeros(rows + 1, np.int32))


@pytest.mark.parametrize("bad,match", [
    (lambda n: np.full(n, 3), r"actions must be in \{0, 1, 2\}.*got 3"),
    (lambda n: np.full(n, -1), r"actions must be in \{0, 1, 2\}.*got -1"),
    (lambda n: np.zeros(n + 1, np.int32), r"actions must have shape \(12,\)"),
    (lambda n: np.zeros((n, 1), np.int32), r"actions must have shape \(12,\)"),
    (lambda n: np.zeros(n, np.float32), "actions must have an integer dtype, got float32"),
    (lambda n: np.zeros(n, bool), "actions must have an integer dtype, got bool"),
])
def test_bad_actions_raise_value_error(bad, match):
    batch = ArenaBatch(cfg_for(), 2, seed=0)
    batch.reset()
    before = batch.state()["robot_pos"].copy()
    with pytest.raises(ValueError, match=match):
        batch.step(bad(batch.rows))
    np.testing.assert_array_equal(batch.state()["robot_pos"], before)  # nothing half-done
    batch.step(list(np.ones(batch.rows, int)))  # plain Python ints are fine


@pytest.mark.parametrize("kwargs,match", [
    (dict(arena_count=0), "arena_count must be a positive int"),
    (dict(arena_count=2.0), "arena_count must be a positive int"),
    (dict(arena_count=1, seed=-1), r"seed must be an int in \[0, 2\*\*31\)"),
    (dict(arena_count=1, first_arena=-2), "first_arena must be a non-negative int"),
])
def test_bad_batch_arguments(kwargs, match):
    with pytest.raises(ValueError, match=match):
        ArenaBatch(cfg_for(), **kwargs)
    with pytest.raises(ValueError, match="config must be an ArenaConfig"):
        ArenaBatch({"mode": "het"}, 1)


DEBUG_SCRIPT = textwrap.dedent("""
    import sys
    import warp as wp
    wp.config.mode = "debug"  # bounds-checked kernels: an out-of-bounds index aborts the process
    import numpy as np
    from warp_het.sim.arena import ArenaBatch
    from warp_het.sim.config import ArenaConfig
    if sys.argv[1] == "canary":
        @wp.kernel
        def oob(a: wp.array(dtype=float)):
            i = wp.tid()
            a[i + 1] = 1.0
        wp.launch(oob, dim=4, inputs=[wp.zeros(4, dtype=float, device="cpu")], device="cpu")
        wp.synchronize()
        print("survived")
        sys.exit(0)
    for mode, k, fov in (("col", 8, 360.0), ("seq", 3, 90.0), ("het", 1, 360.0)):
        cfg = ArenaConfig(robots_per_type=(2, 2, 2), tasks_per_label=(2, 2, 2), obstacle_count=3, arena_size=8.0,
                          obstacle_radius_range=(0.4, 0.8), ray_count=k, ray_fov_deg=fov, mode=mode,
                          episode_length=3)
        batch = ArenaBatch(cfg, 2, seed=0, first_arena=5)
        batch.reset()
        rng = np.random.default_rng(0)
        for _ in range(4):  # crosses an auto-reset
            batch.step(rng.integers(0, 3, batch.rows).astype(np.int32))
        assert np.isfinite(batch.obs_np).all()
    print("debug ok")
""")


def test_warp_debug_mode_run_has_no_out_of_bounds_access():
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    out = subprocess.run([sys.executable, "-c", DEBUG_SCRIPT, "sim"], cwd=ROOT, env=env, capture_output=True,
                         text=True, timeout=300)
    assert out.returncode == 0, out.stdout[-2000:] + out.stderr[-2000:]
    assert "debug ok" in out.stdout
    # The canary: debug mode really does kill a process that indexes out of bounds.
    out = subprocess.run([sys.executable, "-c", DEBUG_SCRIPT, "canary"], cwd=ROOT, env=env, capture_output=True,
                         text=True, timeout=300)
    assert out.returncode != 0 and "survived" not in out.stdout
