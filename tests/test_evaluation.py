"""The one evaluation: the same checkpoint and seed give the identical table through
`Algorithm.evaluate` (split among runners), `evaluate_policy` and `python -m pipelines.evaluate`;
training metrics and tables share one aggregation."""

from __future__ import annotations

import io
import json
import math

import numpy as np
import pytest
import torch

from pipelines import evaluate as evaluate_cli
from warp_het.curriculum.stages import evaluation_table
from warp_het.training.algorithm import PPOConfig
from warp_het.training.evaluation import UniformPolicy, action_uniforms, evaluate_policy
from warp_het.rl.metrics import metric_rows, summarize_metrics
from warp_het.rl.policy import PolicyConfig, SharedPolicy, sample_actions
from warp_het.sim import presets

ARENA = presets.two_type(ray_count=8, episode_length=50)


def test_one_checkpoint_one_table_every_way(tmp_path):
    config = (PPOConfig().environment(config=ARENA, arena_count=4, seed=3)
              .env_runners(num_env_runners=2, backend="inline", rollout_length=8)
              .training(minibatch_count=2, hidden_sizes=(32,)))
    with config.build() as algo:
        algo.train()
        path = algo.save(tmp_path / "ckpt")
        by_runners = algo.evaluate(steps=200, arena_count=4, seed=11)
        direct, _ = evaluate_policy(algo.policy, ARENA, arena_count=4, steps=200, seed=11)
    for key in ("cum_reward", "right", "wrong", "interaction_delay", "steps"):
        np.testing.assert_array_equal(by_runners[key], direct[key], err_msg=key)
    out = io.StringIO()
    assert evaluate_cli.main([str(path), "--seed", "11", "--arenas", "4", "--steps", "200",
                              "--json", str(tmp_path / "t.json")], out=out) == 0
    from_cli = json.loads((tmp_path / "t.json").read_text())
    expected = json.loads(json.dumps(evaluation_table(by_runners, ARENA), default=float).replace("NaN", "null"))
    assert from_cli["rows"] == expected["rows"] and from_cli["summary"] == expected["summary"]
    reward = summarize_metrics(by_runners, ARENA.type_names)["cum_reward_per_1000"]
    assert f"| cumulative reward | {reward:.1f} |" in out.getvalue()


def test_uniforms_do_not_depend_on_the_split():
    whole = action_uniforms(5, 0, 6, 12, 7)
    parts = np.concatenate([action_uniforms(5, 0, 2, 12, 7), action_uniforms(5, 2, 4, 12, 7)])
    np.testing.assert_array_equal(whole, parts)
    assert whole.min() >= 0.0 and whole.max() < 1.0
    assert not np.array_equal(whole, action_uniforms(5, 0, 6, 12, 8))  # a new draw per step
    assert not np.array_equal(whole, action_uniforms(6, 0, 6, 12, 7))  # and per seed
    many = action_uniforms(0, 0, 1000, 12, 0)  # uniform: the mean and a tail frequency
    assert abs(many.mean() - 0.5) < 0.01 and abs((many < 0.1).mean() - 0.1) < 0.01


def test_sampled_actions_follow_the_policy():
    logits = torch.log(torch.tensor([[0.2, 0.5, 0.3]])).repeat(20_000, 1)
    actions, _ = sample_actions(logits, torch.from_numpy(action_uniforms(1, 0, 20_000, 1, 0)))
    freq = np.bincount(actions.numpy(), minlength=3) / 20_000
    np.testing.assert_allclose(freq, [0.2, 0.5, 0.3], atol=0.015)


def test_evaluation_draws_with_the_one_sampler_on_heads_inference(monkeypatch):
    """Evaluation runs `heads_inference` (never the autograd `heads`, whatever the grad mode)
    and `sample_actions` on its (seed, arena, robot, step) uniforms: a recorded run replays
    step by step; the uniform policy goes the same way."""
    import warp_het.training.evaluation as evaluation

    torch.manual_seed(0)
    policy = SharedPolicy(ARENA.obs_layout, PolicyConfig(hidden_sizes=(16,)))
    with torch.no_grad():
        policy.policy_head.weight.normal_(0, 0.5)
    calls = []

    def recording(logits, uniforms):
        out = sample_actions(logits, uniforms)
        calls.append((logits.clone(), uniforms.clone(), out[0].clone()))
        return out

    def autograd_heads(obs):
        raise AssertionError("evaluation ran the autograd heads")

    monkeypatch.setattr(evaluation, "sample_actions", recording)
    monkeypatch.setattr(policy, "heads", autograd_heads)
    metrics, _ = evaluate_policy(policy, ARENA, arena_count=2, steps=3, seed=4, first_arena=1)
    assert metrics["steps"].tolist() == [3, 3] and len(calls) == 3
    for step, (logits, uniforms, actions) in enumerate(calls):
        assert torch.equal(uniforms, torch.from_numpy(action_uniforms(4, 1, 2, ARENA.robot_count, step)))
        assert torch.equal(actions, sample_actions(logits, uniforms)[0])
    calls.clear()
    evaluate_policy(UniformPolicy(3), ARENA, arena_count=2, steps=2, seed=4)
    assert len(calls) == 2 and all(not logits.any() for logits, _, _ in calls)


def per_arena_counters():
    return {
        "steps": np.array([500, 500]),
        "cum_reward": np.array([10.0, 30.0]),
        "right": np.array([[4, 1], [6, 3]]),
        "wrong": np.array([[1, 0], [1, 2]]),
        "task_completion": np.array([5, 9]),
        "full_completions": np.array([5, 9]),
        "interaction_delay": np.array([[10.0, np.nan], [40.0, 20.0]]),
        "interaction_count": np.array([[1, 0], [3, 1]]),
        "waiting": np.array([[np.nan, np.nan], [np.nan, np.nan]]),
        "waiting_count": np.array([[0, 0], [0, 0]]),
    }


def test_training_metrics_and_tables_are_one_aggregation():
    counters = per_arena_counters()
    summary = summarize_metrics(counters, ("A", "B"))
    assert summary["cum_reward_per_1000"] == 40.0  # (20 + 60) / 2
    assert summary["right_per_1000_A"] == 10.0 and summary["wrong_per_1000_B"] == 2.0
    assert summary["interaction_delay_A"] == 32.5  # (10 + 3 * 40) / 4 completions, not (10 + 40) / 2
    assert summary["interaction_delay_B"] == 20.0
    assert math.isnan(summary["waiting_A"])
    assert summary["right_wrong_ratio"] == 14 / 4
    table = evaluation_table(counters, ARENA.replace(mode="het"))
    by_name = {row["metric"]: row for row in table["rows"]}
    rows = {row.metric: row for row in metric_rows(counters, ("A", "B"), dt=ARENA.dt)}
    for name, row in by_name.items():
        assert row["mean"] == pytest.approx(rows[name].mean, nan_ok=True), name
    assert by_name["interaction delay A"]["mean"] == summary["interaction_delay_A"]
    assert by_name["interaction delay A (s)"]["mean"] == pytest.approx(32.5 * ARENA.dt)
    assert by_name["interaction delay A"]["std"] == pytest.approx(np.std([10.0, 40.0], ddof=1))
    assert "waiting A" not in by_name  # waiting rows only in col
    assert table["summary"]["cum_reward"] == summary["cum_reward_per_1000"]


def test_evaluation_arenas_start_together_while_training_arenas_are_staggered(monkeypatch):
    """Evaluation batches have no episode offsets (every arena at step 0, ending together);
    the training runners' batches do."""
    from warp_het.rl.policy import PolicyConfig, SharedPolicy
    from warp_het.training.runners.runner import EnvRunner
    from warp_het.sim.arena import ArenaBatch

    starts = []
    reset = ArenaBatch.reset

    def recording_reset(self, *args, **kwargs):
        out = reset(self, *args, **kwargs)
        starts.append(self.episode_step)
        return out

    monkeypatch.setattr(ArenaBatch, "reset", recording_reset)
    policy = SharedPolicy(ARENA.obs_dim, PolicyConfig(hidden_sizes=(16,)))
    metrics, _ = evaluate_policy(policy, ARENA, arena_count=6, steps=3, seed=2, first_arena=5)
    assert starts[-1].tolist() == [0] * 6 and metrics["steps"].tolist() == [3] * 6
    runner = EnvRunner(ARENA, arena_count=6, first_arena=5, seed=2, policy_config=PolicyConfig(hidden_sizes=(16,)),
                       rollout_length=2)
    assert len(set(starts[-1].tolist())) == 6 and starts[-1].tolist() == runner.batch.episode_step.tolist()
