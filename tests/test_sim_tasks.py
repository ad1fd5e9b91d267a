"""Scripted task logic: contact onset, het / seq chains / col engagement, exact rewards and counters.

Robots are placed by writing into `ArenaBatch.state()` views and stepped with "turn" actions
(which move nobody), so each step is exactly one contact situation.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from test_kernels import greedy_actions
from warp_het.sim.arena import ArenaBatch
from warp_het.sim.config import ArenaConfig

TURN = 1
FAR = [(-4.0, -4.0), (4.0, -4.0), (-4.0, 4.0), (4.0, 4.0), (0.0, -4.0)]
TOUCH = 0.3 + 0.4 + 0.01  # robot radius + task radius + a gap inside the 0.05 contact tolerance


def one_task(mode: str, robots=(1, 1, 1), tasks: int = 1, **kw) -> ArenaBatch:
    """One arena, no obstacles, task 0 at the origin (further tasks parked in a corner row)."""
    cfg = ArenaConfig(robots_per_type=robots, tasks_per_label=(tasks,) + (0,) * (len(robots) - 1), mode=mode,
                      obstacle_count=0, arena_size=10.0, ray_count=4, **kw)
    batch = ArenaBatch(cfg, 1, seed=4)
    batch.reset()
    st = batch.state()
    st["task_pos"][0, 0] = (0.0, 0.0)
    for k in range(1, tasks):
        st["task_pos"][0, k] = (-4.0 + 1.0 * k, 4.2)
    for r in range(batch.robot_count):
        st["robot_pos"][0, r] = FAR[r]
    return batch


def touch(batch: ArenaBatch, r: int, angle_deg: float, gap: float = 0.01) -> None:
    a = math.radians(angle_deg)
    c = batch.state()["task_pos"][0, 0].astype(np.float64)
    batch.state()["robot_pos"][0, r] = c + (0.7 + gap) * np.array([math.cos(a), math.sin(a)])


def away(batch: ArenaBatch, r: int) -> None:
    batch.state()["robot_pos"][0, r] = FAR[r]


def step(batch: ArenaBatch, actions=None) -> np.ndarray:
    acts = np.full(batch.rows, TURN, np.int32) if actions is None else np.asarray(actions, np.int32)
    return batch.step(acts)[1].astype(np.float64).copy()


def test_contact_onset_with_tolerance_and_pressing_is_one_interaction():
    batch = one_task("het", robots=(1, 1))
    touch(batch, 1, 0.0, gap=0.06)  # robot B (wrong type), beyond the 0.05 tolerance
    assert step(batch).tolist() == [0.0, 0.0]
    touch(batch, 1, 0.0, gap=0.04)  # now within it: one wrong interaction
    assert step(batch).tolist() == [0.0, -1.0]
    for _ in range(3):  # still touching: no new interaction
        assert step(batch).tolist() == [0.0, 0.0]
    # Pressing forward into the task: pushed back to contact every step, still one contact.
    batch.state()["robot_heading"][0, 1] = math.pi
    for _ in range(3):
        assert step(batch, [TURN, 0]).tolist() == [0.0, 0.0]
    away(batch, 1)
    step(batch)
    touch(batch, 1, 90.0)  # leaving and touching again: a second interaction
    assert step(batch).tolist() == [0.0, -1.0]
    m = batch.metrics()
    assert m["wrong"].tolist() == [[2, 0]] and m["right"].tolist() == [[0, 0]]
    assert m["cum_reward"].tolist() == [-2.0]
    assert batch.state()["task_pos"][0, 0].tolist() == [0.0, 0.0]  # wrong-type tasks stay


def test_het_driving_into_own_task_completes_and_respawns():
    batch = one_task("het", robots=(1, 1))
    st = batch.state()
    st["robot_pos"][0, 0] = (-(0.7 + 0.3), 0.0)  # 0.3 m gap, facing the task, 0.15 m per step
    st["robot_heading"][0, 0] = 0.0
    assert step(batch, [0, TURN]).tolist() == [0.0, 0.0]  # gap 0.15: not touching yet
    assert step(batch, [0, TURN]).tolist() == [2.0, 0.0]  # contact: +2, the task completes
    st = batch.state()
    assert st["task_pos"][0, 0].tolist() != [0.0, 0.0] and st["task_label"][0, 0] == 0
    gap = np.linalg.norm(st["task_pos"][0, 0] - st["robot_pos"][0], axis=1) - 0.7
    assert gap.min() >= batch.config.spawn_margin - 1e-5  # respawned at a free spot
    m = batch.metrics()
    assert m["right"].tolist() == [[1, 0]] and m["full_completions"].tolist() == [1]
    assert m["task_completion"].tolist() == [1] and m["cum_reward"].tolist() == [2.0]
    assert m["interaction_delay"][0, 0] == 1.0  # stage active from step 0, completed at step 1


def test_seq_chain_a_b_c():
    batch = one_task("seq", robots=(1, 1, 1))
    st = batch.state()
    touch(batch, 0, 0.0)  # A at stage A: +2, the label advances in place
    assert step(batch).tolist() == [2.0, 0.0, 0.0]
    assert st["task_label"][0, 0] == 1 and st["task_pos"][0, 0].tolist() == [0.0, 0.0]
    assert step(batch).tolist() == [0.0, 0.0, 0.0]  # A still pressing: nothing
    touch(batch, 2, 240.0)  # C at stage B: wrong, -1, nothing changes
    assert step(batch).tolist() == [0.0, 0.0, -1.0]
    assert st["task_label"][0, 0] == 1
    touch(batch, 1, 120.0)  # B at stage B: +2, on to stage C
    assert step(batch).tolist() == [0.0, 2.0, 0.0]
    assert st["task_label"][0, 0] == 2 and st["task_pos"][0, 0].tolist() == [0.0, 0.0]
    # C is still touching from its wrong interaction: contact onset only, so it must come back.
    away(batch, 2)
    assert step(batch).tolist() == [0.0, 0.0, 0.0]
    touch(batch, 2, 240.0)
    assert step(batch).tolist() == [0.0, 0.0, 2.0]  # last stage: the chain completes...
    assert st["task_label"][0, 0] == 0  # ...and respawns at stage A somewhere free
    assert st["task_pos"][0, 0].tolist() != [0.0, 0.0]
    m = batch.metrics()
    assert m["right"].tolist() == [[1, 1, 1]] and m["wrong"].tolist() == [[0, 1, 0]]
    assert m["full_completions"].tolist() == [1] and m["task_completion"].tolist() == [3]
    assert m["cum_reward"].tolist() == [5.0]
    # Stage A done at step 0 (active since 0), B at step 3 (active since 0), C at 5 (since 3).
    assert m["interaction_delay"].tolist() == [[0.0, 3.0, 2.0]]
    assert m["waiting_count"].tolist() == [[0, 0, 0]]


@pytest.mark.parametrize("col_reward,wrong", [(None, -0.1), ((1.0, 10.0, 100.0), -0.5)])
def test_col_engage_hold_release(col_reward, wrong):
    kw = {} if col_reward is None else {"col_reward": col_reward, "col_reward_wrong": wrong}
    batch = one_task("col", robots=(2, 1, 1), **kw)  # slots: A0, A1, B, C
    pay = (2.0, 4.0, 6.0) if col_reward is None else col_reward
    st = batch.state()
    touch(batch, 0, 0.0)  # A0 engages: no reward yet, the label advances, A0 is held
    assert step(batch).tolist() == [0.0] * 4
    assert st["robot_engaged"][0].tolist() == [1, 0, 0, 0] and st["task_label"][0, 0] == 1
    held_pos, held_h = st["robot_pos"][0, 0].copy(), float(st["robot_heading"][0, 0])
    st["robot_heading"][0, 0] = 0.0  # facing away from the task: forward would move it
    held_h = 0.0
    for action in (0, 1, 2):  # the held robot ignores every action
        step(batch, [action, TURN, TURN, TURN])
        assert st["robot_pos"][0, 0].tolist() == held_pos.tolist()
        assert float(st["robot_heading"][0, 0]) == held_h
    assert batch.obs_np[0, batch.config.encoding_width:batch.config.encoding_width + 2].tolist() == [0.0, 0.0]
    touch(batch, 1, 90.0)  # A1 at stage B: wrong
    assert step(batch) == pytest.approx([0.0, wrong, 0.0, 0.0])
    touch(batch, 2, 180.0)  # B engages at step 5
    assert step(batch).tolist() == [0.0] * 4
    assert st["robot_engaged"][0].tolist() == [1, 0, 1, 0] and st["task_label"][0, 0] == 2
    touch(batch, 3, 270.0)  # C arrives at step 6: the task completes, everyone is paid and released
    assert step(batch) == pytest.approx([pay[0], 0.0, pay[1], pay[2]])
    assert st["robot_engaged"][0].tolist() == [0, 0, 0, 0]
    assert st["task_label"][0, 0] == 0 and st["task_pos"][0, 0].tolist() != [0.0, 0.0]
    m = batch.metrics()
    assert m["right"].tolist() == [[1, 1, 1]] and m["wrong"].tolist() == [[0, 1, 0]]
    assert m["full_completions"].tolist() == [1]
    assert m["cum_reward"][0] == pytest.approx(sum(pay) + wrong, abs=1e-6)
    assert m["waiting"].tolist() == [[6.0, 1.0, 0.0]] and m["waiting_count"].tolist() == [[1, 1, 1]]
    assert m["interaction_delay"].tolist() == [[0.0, 5.0, 1.0]]
    # Released: A0 drives away again.
    step(batch, [0, TURN, TURN, TURN])
    assert st["robot_pos"][0, 0, 0] == pytest.approx(held_pos[0] + 0.15, abs=1e-5)


def test_col_engaged_robot_does_not_interact_and_two_type_chain():
    batch = one_task("col", robots=(1, 1), tasks=2)
    cfg = batch.config
    st = batch.state()
    touch(batch, 0, 0.0)
    step(batch)
    assert st["robot_engaged"][0].tolist() == [1, 0]
    # Task 1 (stage A) is moved against the held robot: no interaction while held.
    st["task_pos"][0, 1] = st["robot_pos"][0, 0] + np.array([0.71, 0.0], np.float32)
    assert step(batch).tolist() == [0.0, 0.0]
    assert st["task_label"][0].tolist() == [1, 0] and st["robot_engaged"][0].tolist() == [1, 0]
    touch(batch, 1, 180.0)
    assert step(batch).tolist() == [2.0, 4.0]  # 2-type: A +2, B +4 (defaults 2, 4, ...)
    assert cfg.col_reward == (2.0, 4.0)
    m = batch.metrics()
    assert m["full_completions"].tolist() == [1] and m["waiting"].tolist() == [[2.0, 0.0]]


def test_col_single_type_completes_at_once():
    batch = one_task("col", robots=(2,))
    touch(batch, 0, 0.0)
    assert step(batch).tolist() == [2.0, 0.0]
    assert batch.state()["robot_engaged"][0].tolist() == [0, 0]
    assert batch.metrics()["waiting"].tolist() == [[0.0]]


@pytest.mark.parametrize("right,wrong", [(2.0, -1.0), (3.0, -0.5)])
def test_het_cum_reward_is_right_minus_wrong(right, wrong):
    cfg = ArenaConfig(robots_per_type=(3, 3), tasks_per_label=(4, 4), obstacle_count=2, arena_size=9.0,
                      ray_count=4, reward_right=right, reward_wrong=wrong, episode_length=150)
    batch = ArenaBatch(cfg, 4, seed=8)
    batch.reset()
    rng = np.random.default_rng(1)
    total = np.zeros(4)
    for _ in range(400):
        _, reward, *_ = batch.step(greedy_actions(batch, rng))
        total += reward.reshape(4, -1).sum(axis=1)
    m = batch.metrics()
    assert (m["right"].sum() >= 40) and (m["wrong"].sum() >= 20)
    np.testing.assert_allclose(m["cum_reward"], right * m["right"].sum(axis=1) + wrong * m["wrong"].sum(axis=1),
                               atol=1e-6)
    np.testing.assert_allclose(m["cum_reward"], total, atol=1e-4)
    assert m["task_completion"].tolist() == m["right"].sum(axis=1).tolist()
    assert m["full_completions"].tolist() == m["right"].sum(axis=1).tolist()  # het: every right completes
    assert m["steps"].tolist() == [400] * 4
