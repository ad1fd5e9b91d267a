"""The algorithm loop: builder and bad input, result keys, exact resume, atomic checkpoints,
config checks on restore, weights in and out, evaluation, the process backend."""

import math
import os

import numpy as np
import pytest
import torch

from warp_het.sim import presets
from warp_het.rl.metrics import summarize_metrics
from warp_het.training.algorithm import PPOConfig
from warp_het.training.config import AlgorithmConfig

ARENA = presets.two_type(ray_count=8, episode_length=20)


def small(backend="inline", runners=2, arenas=4, seed=0, async_sampling=False, **training):
    """A config that trains in well under a second per iteration (batch 8 x 4 x 12 = 384)."""
    training = {"minibatch_count": 2, "hidden_sizes": (32,), **training}
    return (PPOConfig()
            .environment(config=ARENA, arena_count=arenas, seed=seed)
            .env_runners(num_env_runners=runners, backend=backend, rollout_length=8,
                         async_sampling=async_sampling)
            .training(**training))


def params(algo):
    return {k: v.clone() for k, v in algo.policy.state_dict().items()}


def assert_gone(pids):
    for pid in pids:
        with pytest.raises(ProcessLookupError):
            os.kill(pid, 0)


def assert_same_params(a, b):
    assert sorted(a) == sorted(b)
    for key in a:
        assert torch.equal(a[key], b[key]), key


# ----------------------------------------------------------------------------- config
def test_defaults_and_to_dict():
    settings = PPOConfig().validate()
    assert settings.env_runners.backend == "process" and settings.env_runners.num_env_runners == 2
    assert settings.environment.config.robots_per_type == (4, 4, 4)
    assert settings.training.lr_annealing is False
    flat = PPOConfig().training(lr=1e-3).to_dict()
    assert flat["training.lr"] == 1e-3
    assert flat["environment.mode"] == "het" and flat["environment.obs_dim"] == presets.three_type().obs_dim
    assert flat["training.batch_size"] == settings.batch_size
    assert all(isinstance(k, str) and "." in k for k in flat)


def test_builder_changes_only_what_is_asked():
    config = small().training(lr=1e-3, epochs=2, activation="tanh").env_runners(timeout_s=30)
    s = config.validate()
    assert (s.training.ppo.lr, s.training.ppo.epochs, s.training.ppo.minibatch_count) == (1e-3, 2, 2)
    assert s.training.policy.activation == "tanh" and s.training.policy.hidden_sizes == (32,)
    assert s.env_runners.timeout_s == 30 and s.env_runners.rollout_length == 8
    assert isinstance(s, AlgorithmConfig)


@pytest.mark.parametrize("change, message", [
    (lambda c: c.env_runners(backend="mpi"), r"backend must be one of \('inline', 'process', 'ray'\), got 'mpi'"),
    (lambda c: c.env_runners(num_env_runners=0), r"num_env_runners must be an int >= 1, got 0"),
    (lambda c: c.env_runners(num_env_runners=5), r"num_env_runners \(5\) must not exceed arena_count \(4\)"),
    (lambda c: c.training(minibatch_count=5),
     r"minibatch_count \(5\) must divide the batch size rollout_length \(8\) x arena_count \(4\) x robots "
     r"per arena \(12\) = 384"),
    (lambda c: c.training(lr=-1.0), r"lr must be a finite float > 0, got -1.0"),
    (lambda c: c.training(learning_rate=1.0), r"unknown training setting\(s\) \['learning_rate'\]"),
    (lambda c: c.training(learner_workers=2),  # a removed setting is unknown like any other
     r"unknown training setting\(s\) \['learner_workers'\]; allowed: \[.*'lr', .*'minibatch_count'"),
    (lambda c: c.env_runners(runners=2), r"unknown env_runners setting\(s\) \['runners'\]"),
    (lambda c: c.environment(arena_count=0), r"arena_count must be an int >= 1, got 0"),
    (lambda c: c.training(lr_annealing=True), r"lr_annealing=True needs anneal_agent_steps"),
    (lambda c: c.env_runners(async_sampling=True), r"async_sampling=True needs backend 'process' or 'ray'"),
    (lambda c: c.env_runners(async_sampling="yes"), r"async_sampling must be a bool, got 'yes'"),
    (lambda c: c.training(compute_dtype="half"), r"compute_dtype must be one of"),
    (lambda c: c.training(implementation="jax"), r"implementation must be one of \['autograd', 'fused'\], got 'jax'"),
])
def test_bad_input_fails_at_build_naming_the_setting(change, message):
    with pytest.raises(ValueError, match=message):
        change(small()).build()


# ----------------------------------------------------------------------------- training
def test_train_returns_the_documented_metrics():
    with small().build() as algo:
        first = algo.train()
        result = algo.train()
    assert first["iteration"] == 1 and result["iteration"] == 2
    assert result["agent_steps"] == 2 * 384 and result["weights_version"] == 2
    for key in ("agent_steps_per_s", "time_sample_s", "time_inference_s", "time_sim_s", "time_update_s",
                "cum_reward_per_1000", "task_completion_per_1000", "full_completions_per_1000",
                "right_per_1000_A", "wrong_per_1000_B", "interaction_delay_A", "waiting_B",
                "policy_loss", "value_loss", "entropy", "approx_kl", "clip_fraction", "explained_variance",
                "right_wrong_ratio", "lr"):
        assert key in result, key
    assert result["right_per_1000"] == pytest.approx(result["right_per_1000_A"] + result["right_per_1000_B"])
    assert result["task_completion_per_1000"] == pytest.approx(result["right_per_1000"])
    assert math.isnan(result["waiting_A"])  # nobody waits in het
    assert 0 < result["entropy"] <= math.log(3) + 1e-6


def test_summarize_metrics_arithmetic():
    per_arena = {
        "steps": np.array([500, 500]), "cum_reward": np.array([10.0, 20.0]),
        "right": np.array([[3, 1], [5, 1]]), "wrong": np.array([[1, 0], [1, 2]]),
        "task_completion": np.array([4, 6]), "full_completions": np.array([4, 6]),
        "interaction_delay": np.array([[10.0, np.nan], [20.0, 4.0]]),
        "interaction_count": np.array([[1, 0], [3, 1]]),
        "waiting": np.full((2, 2), np.nan), "waiting_count": np.zeros((2, 2), int),
    }
    m = summarize_metrics(per_arena, ("A", "B"))
    assert m["cum_reward_per_1000"] == 30.0 and m["task_completion_per_1000"] == 10.0
    assert m["right_per_1000_A"] == 8.0 and m["wrong_per_1000_B"] == 2.0
    assert m["right_wrong_ratio"] == 10 / 4
    assert m["interaction_delay_A"] == pytest.approx((10 + 60) / 4) and m["interaction_delay_B"] == 4.0
    assert math.isnan(m["waiting_A"])


def test_train_steps_counts_lifetime_steps_and_stops_on_callback():
    with small().build() as algo:
        history = algo.train_steps(1000, progress=False)
        assert [h["agent_steps"] for h in history] == [384, 768, 1152]
        assert algo.train_steps(1000, progress=False) == []  # already there
        seen = []
        history = algo.train_steps(10_000, progress=False, callback=lambda a, r: seen.append(r) or len(seen) == 2)
        assert len(history) == 2 and algo.agent_steps == 5 * 384


def test_lr_annealing():
    with small(lr_annealing=True, anneal_agent_steps=768).build() as algo:
        lrs = [algo.train()["lr"] for _ in range(3)]
    assert lrs == [pytest.approx(3e-4), pytest.approx(1.5e-4), 0.0]


# ----------------------------------------------------------------------------- checkpoints
@pytest.mark.parametrize("implementation", ["autograd", "fused"])
def test_resume_continues_exactly(tmp_path, implementation):
    """K iterations + save + restore in a new Algorithm + K == 2K uninterrupted (bit for bit)."""
    K = 3
    path = tmp_path / "ckpt.pt"

    def small(**kwargs):
        return globals()["small"](implementation=implementation, **kwargs)

    with small(seed=4).build() as algo:
        for _ in range(K):
            algo.train()
        algo.save(path)
    with small(seed=4).build() as resumed:
        resumed.restore(path)
        assert resumed.iteration == K and resumed.agent_steps == K * 384
        tail = [resumed.train() for _ in range(K)]
        resumed_params = params(resumed)
        resumed_opt = resumed.learner.optimizer.state_dict()
    with small(seed=4).build() as straight:
        full = [straight.train() for _ in range(2 * K)]
        straight_params = params(straight)
        straight_opt = straight.learner.optimizer.state_dict()
    assert_same_params(resumed_params, straight_params)
    for pid, state in straight_opt["state"].items():
        for key, value in state.items():
            assert torch.equal(torch.as_tensor(value), torch.as_tensor(resumed_opt["state"][pid][key])), key
    for a, b in zip(tail, full[K:]):
        for key in ("cum_reward_per_1000", "right_per_1000", "policy_loss", "value_loss", "agent_steps"):
            assert a[key] == b[key], key


def test_checkpoint_is_atomic(tmp_path, monkeypatch):
    path = tmp_path / "ckpt.pt"
    with small().build() as algo:
        algo.train()
        algo.save(path)
        good = path.read_bytes()
        algo.train()

        def crash(obj, handle, *args, **kwargs):
            handle.write(b"half a checkpoint")
            raise OSError("disk full")

        monkeypatch.setattr(torch, "save", crash)
        with pytest.raises(OSError, match="disk full"):
            algo.save(path)
    assert path.read_bytes() == good
    assert os.listdir(tmp_path) == ["ckpt.pt"]  # no temporary file left


def test_restore_rejects_another_config(tmp_path):
    path = tmp_path / "ckpt.pt"
    with small().build() as algo:
        algo.save(path)
    other = (small(hidden_sizes=(16,))
             .environment(config=presets.two_type(ray_count=6, episode_length=20), arena_count=6))
    with other.build() as algo:
        with pytest.raises(ValueError, match="comes from another config") as info:
            algo.restore(path)
    text = str(info.value)
    for field in ("environment.arena_count", "environment.ray_count", "environment.obs_dim", "training.hidden_sizes"):
        assert field in text
    assert "training.lr" not in text


def test_restore_missing_file_names_the_path(tmp_path):
    with small().build() as algo:
        with pytest.raises(FileNotFoundError, match="checkpoint not found: .*nope.pt"):
            algo.restore(tmp_path / "nope.pt")


def test_restore_accepts_other_hyper_parameters_and_backend(tmp_path):
    path = tmp_path / "ckpt.pt"
    with small().build() as algo:
        algo.train()
        algo.save(path)
        expected = params(algo)
    with small(lr=1e-3).build() as algo:
        algo.restore(path)
        assert_same_params(params(algo), expected)
        assert algo.train()["lr"] == 1e-3


# ----------------------------------------------------------------------------- weights and evaluation
def test_weights_move_between_algorithms():
    with small(seed=1).build() as source, small(seed=2).build() as target:
        source.train()
        target.set_weights(source.get_weights())
        assert_same_params(params(target), params(source))
        result = target.train()  # the runners sampled with the new weights (no stale-version error)
        assert result["weights_version"] == 2
        with pytest.raises(ValueError, match="weights do not fit this policy"):
            target.set_weights({"trunk.0.weight": torch.zeros(3, 3)})


def test_evaluate_on_fresh_arenas_does_not_disturb_training():
    with small(seed=3).build() as a, small(seed=3).build() as b:
        ev = a.evaluate(steps=30, arena_count=5)
        assert ev["steps"].tolist() == [30] * 5 and ev["right"].shape == (5, 2)
        again = a.evaluate(steps=30, arena_count=5)
        np.testing.assert_array_equal(ev["cum_reward"], again["cum_reward"])
        assert "task_completion_per_1000" in summarize_metrics(ev, a.type_names)
        assert a.train()["policy_loss"] == b.train()["policy_loss"]
        assert_same_params(params(a), params(b))


def test_process_backend_trains_like_inline_and_cleans_up():
    with small(backend="inline").build() as inline:
        expected = [inline.train()["cum_reward_per_1000"] for _ in range(2)]
        expected_params = params(inline)
    algo = small(backend="process", async_sampling=False).build()
    try:
        got = [algo.train()["cum_reward_per_1000"] for _ in range(2)]
        assert got == expected
        assert_same_params(params(algo), expected_params)
        pids = algo.runners.pids
    finally:
        algo.stop()
    assert_gone(pids)


def test_overlapped_sampling_trains_on_rollouts_one_update_old(tmp_path):
    """async_sampling=True: iteration 1 is the synchronous one; from then on
    each rollout was sampled with the weights from before the latest update (policy lag 1) and
    the runners sample the next rollout during the update. Checkpoints, evaluation and weight
    loads work in between; nothing is left behind."""

    with small(backend="process", async_sampling=False).build() as sync:
        sync_first = sync.train()
        sync_params = params(sync)
    algo = small(backend="process", async_sampling=True).build()
    try:
        v0 = params(algo)
        first = algo.train()
        assert first["policy_lag"] == 0 and algo.runners.sampling  # the next rollout is under way
        assert "behaviour_kl" not in first
        assert first["policy_loss"] == pytest.approx(sync_first["policy_loss"], rel=1e-5)
        for key in v0:
            torch.testing.assert_close(algo.policy.state_dict()[key], sync_params[key], rtol=1e-5, atol=1e-7)
        v1 = params(algo)
        second = algo.train()
        assert second["policy_lag"] == 1 and second["weights_version"] == 2
        assert second["behaviour_kl"] > 0  # the decoupled objective was used
        # The rollout update 2 used was sampled by v0, not by v1: its log-probs say so.
        local = algo._local
        obs = torch.from_numpy(local.obs).reshape(-1, local.obs.shape[-1])
        actions = torch.from_numpy(local.actions).reshape(-1).long()
        logged = torch.from_numpy(local.logprobs).reshape(-1)

        def logprob_under(weights):
            algo.policy.load_state_dict(weights)
            with torch.no_grad():
                return algo.policy.evaluate(obs, actions)[0]

        current = params(algo)
        under_v0, under_v1 = logprob_under(v0), logprob_under(v1)
        algo.policy.load_state_dict(current)
        assert float((under_v0 - logged).abs().max()) < 1e-5
        assert float((under_v1 - logged).abs().max()) > 1e-3
        ev = algo.evaluate(steps=10, arena_count=2)  # collects the rollout in flight first
        assert not algo.runners.sampling and ev["steps"].tolist() == [10, 10]
        path = algo.save(tmp_path / "overlapped.pt")
        third = algo.train()  # trains on the collected rollout
        assert third["iteration"] == 3 and third["policy_lag"] == 1
        pids = algo.runners.pids
    finally:
        algo.stop()
    assert_gone(pids)
    with small(backend="process", async_sampling=True).build() as resumed:
        resumed.restore(path)
        assert resumed.iteration == 2
        assert resumed.train()["iteration"] == 3


def test_training_batches_mix_episode_phases_without_reset_spikes():
    """Runner batches stagger their arenas' episodes (episode offsets), so no training iteration
    is a reset spike. Concretely, 16 arenas, episode_length 20, rollout_length 4 (A T / L = 3.2
    arena resets per iteration): every iteration resets 2-4 arenas (at most 25%, where
    lock-step episodes reset 100% every 5th iteration and none otherwise), no step more than 2,
    and every rollout starts with the arenas at >= 12 different episode steps."""
    config = (PPOConfig().environment(config=ARENA, arena_count=16, seed=0)
              .env_runners(num_env_runners=2, backend="inline", rollout_length=4)
              .training(minibatch_count=2, hidden_sizes=(32,)))
    per_iteration, rewards = [], []
    with config.build() as algo:
        for _ in range(10):  # 40 steps: every arena ends exactly twice
            phases = np.concatenate([r.batch.episode_step for r in algo.runners.runners])
            assert len(set(phases.tolist())) >= 12
            result = algo.train()
            rewards.append(result["cum_reward_per_1000"])
            ended = algo.runners.buffers.truncated.reshape(4, 16, ARENA.robot_count)
            assert (ended == ended[..., :1]).all()
            per_step = ended[..., 0].sum(axis=1)
            assert per_step.max() <= 2
            per_iteration.append(int(per_step.sum()))
    assert min(per_iteration) >= 2 and max(per_iteration) <= 4 and sum(per_iteration) == 2 * 16
    assert np.isfinite(rewards).all()
