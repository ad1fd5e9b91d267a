"""ArenaBatch: determinism, arena-split independence, truncation/auto-reset, metrics, out-buffers,
state_dict round trips, bad actions, and a Warp debug-mode (bounds-checked) run in a subprocess."""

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


def test_out_buffers_give_exactly_what_the_own_buffers_give():
    """Stepping into a rollout-style memory (a different slice each step) == stepping into the
    batch's own buffers, across auto-resets; the returned obs / reward are the given slices."""
    cfg = cfg_for("col", episode_length=7)
    T, rows = 4, 2 * cfg.robot_count
    obs_mem = np.full((T, rows, cfg.obs_dim), -9.0, np.float32)
    rew_mem = np.full((T, rows), -9.0, np.float32)
    batch, ref = ArenaBatch(cfg, 2, seed=5), ArenaBatch(cfg, 2, seed=5)
    slot = obs_mem[0]
    first = batch.reset(obs_out=slot)
    assert first is slot
    np.testing.assert_array_equal(first, ref.reset())
    own_before = batch.obs_np.copy()
    acts = actions_for(rows, 20, seed=3)
    act_slots = np.zeros((T, rows), np.int32)  # actions read in place, from T fixed slots too
    cached, resets = [], 0
    for t, act in enumerate(acts):
        act_slots[t % T] = act
        act = act_slots[t % T]
        obs_slot, reward_slot = obs_mem[t % T], rew_mem[t % T]  # new view objects, same memory each cycle
        o, r, term, trunc, info = batch.step(act, obs_out=obs_slot, reward_out=reward_slot)
        o2, r2, term2, trunc2, info2 = ref.step(act)
        assert o is obs_slot and r is reward_slot
        np.testing.assert_array_equal(o, o2)
        np.testing.assert_array_equal(r, r2)
        np.testing.assert_array_equal(trunc, trunc2)
        assert info.keys() == info2.keys()
        if "final_obs" in info:
            np.testing.assert_array_equal(info["final_obs"], info2["final_obs"])
            assert not np.array_equal(info["final_obs"], o)  # the finished episode's, not the new one's
            resets += 1
        cached.append(len(batch._wrappers))
    assert resets == 2  # after steps 7 and 14
    metrics_equal(batch.metrics(), ref.metrics())
    np.testing.assert_array_equal(batch.obs_np, own_before)  # the own buffer was not written
    # A fixed set of slices: one Warp view each (obs, reward, action slots + the final-obs buffer), no more.
    assert set(cached[7:]) == {3 * T + 1}


def test_actions_of_any_integer_dtype_and_layout_give_the_same_step():
    cfg = cfg_for()
    rows = 2 * cfg.robot_count
    acts = actions_for(rows, 6, seed=1)
    outs = []
    for convert in (lambda a: a, lambda a: a.astype(np.int64), lambda a: np.repeat(a, 2)[::2],
                    lambda a: [int(x) for x in a]):
        batch = ArenaBatch(cfg, 2, seed=2)
        batch.reset()
        outs.append([batch.step(convert(a))[0].copy() for a in acts])
    for other in outs[1:]:
        np.testing.assert_array_equal(np.stack(outs[0]), np.stack(other))


@pytest.mark.parametrize("field,make,expected", [
    ("obs_out", lambda rows, dim: np.zeros((rows, dim + 1), np.float32), r"\(12, 83\), got float32 \(12, 84\)"),
    ("obs_out", lambda rows, dim: np.zeros((rows, dim), np.float64), r"\(12, 83\), got float64 \(12, 83\)"),
    ("obs_out", lambda rows, dim: np.zeros((rows, 2 * dim), np.float32)[:, ::2],
     r"\(12, 83\), got float32 \(12, 83\) not C-contiguous"),
    ("reward_out", lambda rows, dim: np.zeros(rows + 1, np.float32), r"\(12,\), got float32 \(13,\)"),
    ("reward_out", lambda rows, dim: np.zeros(rows, np.float32).tolist(), r"\(12,\), got list"),
    ("reward_out", lambda rows, dim: np.broadcast_to(np.float32(0), (rows,)),
     r"\(12,\), got float32 \(12,\)( not C-contiguous)? read-only"),
])
def test_bad_out_buffers_name_the_field_and_the_shape(field, make, expected):
    batch = ArenaBatch(cfg_for(), 2, seed=0)
    batch.reset()
    before = batch.state()["robot_pos"].copy()
    assert (batch.rows, batch.obs_dim) == (12, 83)
    with pytest.raises(ValueError, match=f"{field} must be a writeable C-contiguous float32 numpy array of shape "
                                         + expected):
        batch.step(np.zeros(batch.rows, np.int32), **{field: make(batch.rows, batch.obs_dim)})
    np.testing.assert_array_equal(batch.state()["robot_pos"], before)  # nothing half-done


def _continue(batch: ArenaBatch, acts: np.ndarray) -> tuple:
    obs, rewards, finals = [], [], []
    for act in acts:
        o, r, _, trunc, info = batch.step(act)
        obs.append(o.copy())
        rewards.append(r.copy())
        finals.append(info["final_obs"].copy() if "final_obs" in info else None)
    return np.stack(obs), np.stack(rewards), finals, batch.metrics()


@pytest.mark.parametrize("mode", ["seq", "col"])
def test_state_dict_round_trip_continues_exactly(mode):
    """step, save, step k more, load, step k more: identical obs / rewards / final obs / metrics,
    also in a fresh batch (of another seed) loading the same state; the k steps cross a reset."""
    cfg = cfg_for(mode, episode_length=9)
    rows, k = 3 * cfg.robot_count, 12
    batch = ArenaBatch(cfg, 3, seed=4, first_arena=2)
    batch.reset()
    for act in actions_for(rows, 5, seed=8):
        batch.step(act)
    saved = batch.state_dict()
    obs_at_save = batch.obs_np.copy()
    assert saved["state.episode_step"].tolist() == [5] * 3 and saved["state.episode_step"].dtype == np.int32
    assert "episode_step" not in saved
    assert "state.rng" in saved and "metrics.right" in saved and "state.robot_contact" in saved
    acts = actions_for(rows, k, seed=9)
    first = _continue(batch, acts)
    for target in (batch, ArenaBatch(cfg, 3, seed=99)):
        target.load_state_dict(saved)
        np.testing.assert_array_equal(target.obs_np, obs_at_save)  # the current observation, recomputed
        again = _continue(target, acts)
        np.testing.assert_array_equal(first[0], again[0])
        np.testing.assert_array_equal(first[1], again[1])
        assert [f is None for f in first[2]] == [f is None for f in again[2]] and first[2][3] is not None
        for f1, f2 in zip(first[2], again[2]):
            if f1 is not None:
                np.testing.assert_array_equal(f1, f2)
        metrics_equal(first[3], again[3])
    # Copies, not views: stepping never changes a saved dict.
    assert saved["state.episode_step"].tolist() == [5] * 3
    assert not np.array_equal(saved["state.robot_pos"], batch.state()["robot_pos"])


def test_load_state_dict_names_what_is_wrong_and_changes_nothing():
    cfg = cfg_for()
    batch = ArenaBatch(cfg, 2, seed=0)
    batch.reset()
    good = batch.state_dict()
    other = ArenaBatch(cfg, 3, seed=0)
    other.reset()
    before = other.state_dict()
    legacy = {k: v for k, v in before.items() if k != "state.episode_step"}  # the batch-wide clock's format
    cases = [
        ({k: v for k, v in good.items() if k != "state.rng"}, r"missing \['state.rng'\], unexpected \[\]"),
        ({**good, "robot_pos": good["state.robot_pos"]}, r"missing \[\], unexpected \['robot_pos'\]"),
        ({k: v for k, v in good.items() if k != "state.episode_step"}, r"missing \['state.episode_step'\]"),
        (good, r"state_dict\['state.rng'\] must be uint32 of shape \(3,\), got uint32 of shape \(2,\)"),
        (before | {"metrics.right": before["metrics.right"].astype(np.int64)},
         r"state_dict\['metrics.right'\] must be int32 of shape \(3, 3\), got int64 of shape \(3, 3\)"),
        (before | {"state.episode_step": np.array([0, 25, 1], np.int32)},
         r"state_dict\['state.episode_step'\] must be in \[0, 25\)"),
        (before | {"state.episode_step": np.zeros(3, np.int64)},
         r"state_dict\['state.episode_step'\] must be int32 of shape \(3,\)"),
        (legacy | {"episode_step": np.array(25)}, r"state_dict\['episode_step'\] must be one int in \[0, 25\)"),
        (legacy | {"episode_step": 2.0}, r"state_dict\['episode_step'\] must be one int"),
    ]
    for bad, match in cases:
        with pytest.raises(ValueError, match=match):
            other.load_state_dict(bad)
    with pytest.raises(ValueError, match="state_dict must be a dict, got list"):
        other.load_state_dict([])
    after = other.state_dict()
    for name in before:
        np.testing.assert_array_equal(after[name], before[name], err_msg=name)
    other.load_state_dict(legacy | {"episode_step": np.array([3])})  # a packed one-element array is fine
    assert other.episode_step.tolist() == [3, 3, 3]  # broadcast to every arena
    other.load_state_dict(legacy | {"episode_step": np.int64(24)})
    assert other.episode_step.tolist() == [24] * 3
    assert other.step(np.zeros(other.rows, np.int32))[3].all()  # the next step ends every episode
    assert other.episode_step.tolist() == [0] * 3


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
    (dict(arena_count=0), "arena_count must be an int >= 1, got 0"),
    (dict(arena_count=2.0), "arena_count must be an int >= 1, got 2.0"),
    (dict(arena_count=1, seed=-1), r"seed must be an int in \[0, 2\*\*31\)"),
    (dict(arena_count=1, seed=2**31), r"seed must be an int in \[0, 2\*\*31\), got 2147483648"),
    (dict(arena_count=True), "arena_count must be an int >= 1, got True"),
    (dict(arena_count=1, first_arena=-2), "first_arena must be an int >= 0, got -2"),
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
        obs = np.zeros((batch.rows, batch.obs_dim), np.float32)
        reward = np.zeros(batch.rows, np.float32)
        for _ in range(4):  # crosses an auto-reset; caller buffers too
            batch.step(rng.integers(0, 3, batch.rows).astype(np.int32))
            batch.step(rng.integers(0, 3, batch.rows).astype(np.int32), obs_out=obs, reward_out=reward)
        batch.load_state_dict(batch.state_dict())
        assert np.isfinite(batch.obs_np).all() and np.isfinite(obs).all()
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


# ---------------------------------------------------------------------------------------------
# Unsynchronised episodes (episode_offsets)
# ---------------------------------------------------------------------------------------------
def test_episode_offsets_stagger_ends_after_the_first_episode():
    """64 arenas, episode_length 50: first episodes last 50 - offset steps, spread over [1, 50];
    afterwards every arena ends once per 50 steps and no step ends more than 2 of them.

    Bound: the offsets of N consecutive arenas are a golden-ratio sequence, whose points keep a
    gap >= 1 / (sqrt(5) N) (three-distance theorem), so at most floor(sqrt(5) * 64 / 50) + 1 = 3
    share a step; this seed gives ceil(64 / 50) = 2 (as every seed / first arena checked)."""
    from warp_het.sim.model import episode_offsets

    L, A = 50, 64
    cfg = cfg_for("het", robots_per_type=(1, 1), tasks_per_label=(1, 1), obstacle_count=1, ray_count=4,
                  episode_length=L)
    batch = ArenaBatch(cfg, A, seed=5, episode_offsets=True)
    batch.reset()
    offsets = episode_offsets(5, 0, A, L)
    assert batch.episode_step.tolist() == offsets.tolist()
    assert offsets.min() >= 0 and offsets.max() < L
    zeros = np.zeros(batch.rows, np.int32)
    first_end = np.full(A, -1)
    per_step = []
    for t in range(3 * L):
        _, _, _, trunc, info = batch.step(zeros)
        ended = trunc.reshape(A, -1)
        assert (ended == ended[:, :1]).all()  # whole arenas
        ended = ended[:, 0]
        assert ("final_obs" in info) == bool(ended.any())
        first_end[(first_end < 0) & ended] = t
        if t >= L:
            per_step.append(int(ended.sum()))
    lengths = first_end + 1
    assert lengths.tolist() == (L - offsets).tolist()
    assert lengths.min() == 1 and lengths.max() == L and len(set(lengths.tolist())) >= 40  # spread over [1, 50]
    assert sum(per_step[:L]) == A and max(per_step) == 2 and min(per_step) >= 1
    # without offsets all 64 arenas would end in one step of every 50
    plain = ArenaBatch(cfg, A, seed=5)
    plain.reset()
    assert plain.episode_step.tolist() == [0] * A
    assert sum(bool(plain.step(zeros)[3].all()) for _ in range(L)) == 1


def test_episode_offsets_depend_only_on_seed_and_global_arena_id():
    """Arenas 8..15 of a split batch start where those arenas of the whole batch start and
    step identically (offsets do not touch the random streams); another seed moves them."""
    cfg = cfg_for("col", episode_length=20)
    whole = ArenaBatch(cfg, 16, seed=3, episode_offsets=True)
    part = ArenaBatch(cfg, 8, seed=3, first_arena=8, episode_offsets=True)
    whole.reset(), part.reset()
    assert part.episode_step.tolist() == whole.episode_step[8:].tolist()
    assert whole.episode_step.tolist() != ArenaBatch(cfg, 16, seed=4, episode_offsets=True).episode_step.tolist()
    R = cfg.robot_count
    acts = actions_for(16 * R, 30, seed=1)
    for act in acts:
        o_w, r_w, _, t_w, _ = whole.step(act)
        o_p, r_p, _, t_p, _ = part.step(act[8 * R:])
        np.testing.assert_array_equal(o_p, o_w[8 * R:])
        np.testing.assert_array_equal(r_p, r_w[8 * R:])
        np.testing.assert_array_equal(t_p, t_w[8 * R:])
    # Layouts at reset are those of a batch without offsets: the same random streams.
    plain = ArenaBatch(cfg, 16, seed=3)
    plain.reset()
    again = ArenaBatch(cfg, 16, seed=3, episode_offsets=True)
    again.reset()
    np.testing.assert_array_equal(plain.state()["robot_pos"], again.state()["robot_pos"])
    with pytest.raises(ValueError, match="episode_offsets must be a bool, got 1"):
        ArenaBatch(cfg, 2, episode_offsets=1)


def test_per_arena_truncation_final_obs_and_round_trip():
    """Only the ended arenas' rows truncate and re-spawn; final_obs holds their last observation
    (only those rows are computed); a state_dict taken mid-way continues exactly, also in a batch built
    without offsets (the clocks are in the state)."""
    cfg = cfg_for("seq", episode_length=9)
    A, R = 3, cfg.robot_count
    batch = ArenaBatch(cfg, A, seed=2, episode_offsets=True)
    batch.reset()
    assert len(set(batch.episode_step.tolist())) == A
    saved, seen_partial = None, False
    acts = actions_for(A * R, 20, seed=4)
    record = []
    for t, act in enumerate(acts):
        if t == 6:
            saved = batch.state_dict()
        before = batch.state()["robot_pos"].copy()
        steps_before = batch.episode_step
        obs, _, _, trunc, info = batch.step(act)
        ended = steps_before + 1 >= 9
        assert trunc.tolist() == np.repeat(ended, R).tolist()
        if ended.any() and not ended.all():
            seen_partial = True
            rows = np.repeat(ended, R)
            assert not np.array_equal(info["final_obs"][rows], obs[rows])
            after = batch.state()["robot_pos"]
            keep = ~ended
            assert not np.allclose(after[ended], before[ended], atol=1e-3)  # re-spawned
            assert np.abs(after[keep] - before[keep]).max() < 1.0  # moved one step at most
            assert batch.episode_step[ended].tolist() == [0] * int(ended.sum())
        if t >= 6:
            record.append((obs.copy(), trunc.copy()))
    assert seen_partial
    other = ArenaBatch(cfg, A, seed=99)
    other.load_state_dict(saved)
    for (obs, trunc), act in zip(record, acts[6:]):
        o, _, _, tr, _ = other.step(act)
        np.testing.assert_array_equal(o, obs)
        np.testing.assert_array_equal(tr, trunc)
