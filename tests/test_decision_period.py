"""ArenaConfig.decision_period (ML-Agents' DecisionRequester): one `ArenaBatch.step` is k physics
steps with the same actions, the decision's reward their sum, one observation per decision;
episodes count physics steps and end on a decision."""

from __future__ import annotations

import numpy as np
import pytest

from sim_reference import Shadow
from test_arena import cfg_for
from test_kernels import check_step, greedy_actions
from warp_het.curriculum.stages import evaluation_table
from warp_het.rl.metrics import metric_rows, summarize_metrics
from warp_het.sim.arena import ArenaBatch
from warp_het.sim.config import ArenaConfig
from warp_het.sim.model import episode_offsets

K = 5


def test_period_one_is_the_default_config_and_steps_like_the_reference():
    cfg = cfg_for("col", episode_length=6, decision_period=1)
    assert cfg == cfg_for("col", episode_length=6)
    assert "decision_period" not in cfg.to_dict()  # study keys of today's configs are unchanged
    assert cfg.replace(decision_period=2).to_dict()["decision_period"] == 2
    batch, shadow = ArenaBatch(cfg, 2, seed=5), Shadow(cfg, 2, seed=5)
    batch.reset()
    shadow.reset()
    rng = np.random.default_rng(0)
    ends = [check_step(batch, shadow, greedy_actions(batch, rng))["ended"].all() for _ in range(8)]
    assert ends == [False] * 5 + [True] + [False] * 2
    m = batch.metrics()
    np.testing.assert_array_equal(m["decisions"], m["steps"])
    np.testing.assert_array_equal(m["steps"], [8, 8])


@pytest.mark.parametrize("mode, sensor", [("het", "rays"), ("seq", "rays"), ("col", "rays"), ("col", "grid")])
def test_a_decision_is_k_physics_steps_of_the_same_action(mode, sensor):
    """A k = 5 batch against a k = 1 batch of the same seed stepping each action 5 times:
    the same states, observations, episode ends and counters; rewards summed exactly."""
    extra = dict(sensor="grid", grid_shape=(6, 6)) if sensor == "grid" else {}
    cfg1 = cfg_for(mode, episode_length=4 * K, **extra)
    b1, bk = ArenaBatch(cfg1, 3, seed=2), ArenaBatch(cfg1.replace(decision_period=K), 3, seed=2)
    np.testing.assert_array_equal(bk.reset(), b1.reset())
    rng = np.random.default_rng(1)
    total, ended = 0.0, 0
    for decision in range(10):
        act = greedy_actions(bk, rng)
        obs, reward, _, truncated, info = bk.step(act)
        summed, trunc1 = np.zeros(b1.rows, np.float32), np.zeros(b1.rows, bool)
        for _ in range(K):
            assert not trunc1.any()  # an episode never ends inside a decision
            o1, r1, _, t1, i1 = b1.step(act)
            summed += r1
            trunc1 |= t1
        np.testing.assert_array_equal(obs, o1, err_msg=f"decision {decision}")
        np.testing.assert_array_equal(reward, summed)
        np.testing.assert_array_equal(truncated, trunc1)
        if truncated.any():
            ended += 1
            np.testing.assert_array_equal(info["final_obs"][truncated], i1["final_obs"][truncated])
        for name, value in b1.state().items():
            np.testing.assert_array_equal(bk.state()[name], value, err_msg=name)
        np.testing.assert_array_equal(bk.episode_step, b1.episode_step)
        total += float(np.abs(reward).sum())
    assert total > 0.0 and ended == 2  # real rewards; episodes end after decisions 4 and 8
    mk, m1 = bk.metrics(), b1.metrics()
    for name in m1:
        if name != "decisions":
            np.testing.assert_array_equal(mk[name], m1[name], err_msg=name)
    np.testing.assert_array_equal(mk["steps"], [10 * K] * 3)
    np.testing.assert_array_equal(mk["decisions"], [10] * 3)
    np.testing.assert_array_equal(m1["decisions"], [10 * K] * 3)


def test_observations_are_taken_only_at_decisions():
    """Moving the robots by hand between decisions: the observation is of the state after the
    decision's k physics steps, computed once (equal to `observe()` of that state)."""
    cfg = cfg_for("het", episode_length=4 * K, decision_period=K)
    batch = ArenaBatch(cfg, 2, seed=3)
    batch.reset()
    rng = np.random.default_rng(4)
    for _ in range(3):
        obs = batch.step(greedy_actions(batch, rng))[0].copy()
        np.testing.assert_array_equal(obs, batch.observe(np.empty_like(obs)))
        assert (batch.episode_step % K == 0).all()


def test_staggered_episodes_end_on_decision_boundaries():
    A, L = 8, 4 * K
    cfg = cfg_for("seq", episode_length=L, decision_period=K)
    batch = ArenaBatch(cfg, A, seed=9, episode_offsets=True)
    batch.reset()
    start = episode_offsets(9, 0, A, L // K) * K
    np.testing.assert_array_equal(batch.episode_step, start)
    assert len(set(start.tolist())) > 1  # staggered
    rng = np.random.default_rng(0)
    ends = []
    for _ in range(9):
        truncated = batch.step(rng.integers(0, 3, batch.rows))[3]
        ends.append(truncated.reshape(A, -1)[:, 0].copy())
        assert (batch.episode_step % K == 0).all()
    ends = np.array(ends)  # [decision, arena]
    first = (L - start) // K - 1  # decision index of each arena's first end
    for a in range(A):
        np.testing.assert_array_equal(np.flatnonzero(ends[:, a]), np.arange(first[a], 9, L // K))
    state = batch.state_dict()
    state["state.episode_step"] = state["state.episode_step"] + 1
    with pytest.raises(ValueError, match="decision_period 5"):
        batch.load_state_dict(state)


def test_rates_per_decision_and_per_physics_step_differ_by_k():
    cfg = cfg_for("col", episode_length=4 * K, decision_period=K)
    batch = ArenaBatch(cfg, 3, seed=6)
    batch.reset()
    rng = np.random.default_rng(2)
    for _ in range(12):
        batch.step(greedy_actions(batch, rng))
    m = batch.metrics()
    rows = {r.key: r for r in metric_rows(m, cfg.type_names, dt=cfg.dt)}
    reward = m["cum_reward"].astype(np.float64)
    assert np.abs(reward).sum() > 0
    per_decision, per_step = rows["cum_reward_per_1000_decisions"], rows["cum_reward_per_1000_steps"]
    assert per_decision.unit == "per 1000 decisions" and per_step.unit == "per 1000 physics steps"
    assert per_decision.mean == pytest.approx((reward * 1000.0 / 12).mean())
    assert per_step.mean == pytest.approx((reward * 1000.0 / (12 * K)).mean())
    for key in ("right_per_1000_decisions_A", "task_completion_per_1000_decisions",
                "full_completions_per_1000_decisions"):
        assert rows[key].mean == pytest.approx(K * rows[key.replace("decisions", "steps")].mean)
    assert "cum_reward_per_1000" not in rows
    assert rows["interaction_delay_A"].unit == "physics steps"
    if np.isfinite(rows["interaction_delay_A"].mean):
        assert rows["interaction_delay_A_s"].mean == pytest.approx(rows["interaction_delay_A"].mean * cfg.dt)
    summary = summarize_metrics(m, cfg.type_names)
    assert summary["cum_reward_per_1000"] == summary["cum_reward_per_1000_decisions"]
    table = evaluation_table(m, cfg)
    assert table["summary"]["cum_reward"] == per_decision.mean
    assert table["summary"]["steps_per_arena"] == 12 * K and table["summary"]["decisions_per_arena"] == 12
    # k = 1 (or counters without `decisions`): today's rows, keys and units.
    m1 = dict(m, decisions=m["steps"])
    plain = {r.key: r for r in metric_rows(m1, cfg.type_names)}
    assert plain["cum_reward_per_1000"].unit == "per 1000 steps"
    assert plain["cum_reward_per_1000"].mean == pytest.approx(per_step.mean)
    assert not any(k.endswith(("_decisions", "_steps")) for k in plain)
    without = {k: v for k, v in m1.items() if k != "decisions"}
    assert metric_rows(without, cfg.type_names) == list(plain.values())


@pytest.mark.parametrize("changes, match", [
    (dict(decision_period=0), "decision_period must be a positive int, got 0"),
    (dict(decision_period=-1), "decision_period must be a positive int, got -1"),
    (dict(decision_period=2.0), "decision_period must be a positive int, got 2.0"),
    (dict(decision_period=True), "decision_period must be a positive int, got True"),
    (dict(decision_period=3, episode_length=20), "episode_length 20 must be a multiple of decision_period 3"),
])
def test_bad_decision_periods_name_the_field(changes, match):
    with pytest.raises(ValueError, match=match):
        ArenaConfig(**changes)
