"""EnvRunners: buffer contents against a replayed ArenaBatch, backends agree bit for bit,
failures are reported (raise, kill, hang), nothing is left behind, state round-trips."""

import os
import signal
import time

import numpy as np
import pytest
import torch

from warp_het.sim import presets
from warp_het.sim.arena import ArenaBatch
from warp_het.training.config import RunnerSettings
from warp_het.rl.policy import PolicyConfig, SharedPolicy
from warp_het.shm import SEGMENT_PREFIX
from warp_het.training.runners import (
    BufferLayout,
    EnvRunner,
    RolloutBuffers,
    RunnerError,
    make_runners,
    split_arenas,
)

CONFIG = presets.two_type(episode_length=6, ray_count=8)
SMALL_POLICY = PolicyConfig(hidden_sizes=(32,))


def runner_group(backend, arena_config, arena_count, num_env_runners, seed=0, policy_config=SMALL_POLICY,
            runner_class=EnvRunner, **settings):
    """`make_runners` with the RunnerSettings of `backend`, `num_env_runners` and `settings`."""
    settings = RunnerSettings(backend=backend, num_env_runners=num_env_runners, **settings)
    return make_runners(arena_config, arena_count, settings, seed=seed, policy_config=policy_config,
                        runner_class=runner_class)


def weights(seed=1, config=SMALL_POLICY, obs_dim=CONFIG.obs_dim):
    torch.manual_seed(seed)
    return SharedPolicy(obs_dim, config)


class FailingRunner(EnvRunner):
    """Misbehaves on the second `sample` of runner 1 (so start-up and one good sample pass)."""

    def sample(self, return_buffers=False):
        self._calls = getattr(self, "_calls", 0) + 1
        if self.runner_id == 1 and self._calls >= 2:
            mode = os.environ.get("WARP_HET_TEST_FAIL", "raise")
            if mode == "raise":
                raise ValueError("boom in runner")
            if mode == "hang":
                time.sleep(3600)
        return super().sample(return_buffers)


def shm_segments():
    names = os.listdir("/dev/shm") if os.path.isdir("/dev/shm") else []
    return {n for n in names if n.startswith(SEGMENT_PREFIX)}  # ours only: other processes share /dev/shm


# ----------------------------------------------------------------------------- buffers
def test_buffer_layout_shapes_and_alignment():
    layout = BufferLayout(rollout_length=5, rows=7, obs_width=3)
    buf = RolloutBuffers.allocate(layout)
    assert buf.obs.shape == (5, 7, 3) and buf.obs.dtype == np.float32
    assert buf.actions.shape == (5, 7) and buf.actions.dtype == np.int32
    assert buf.truncated.dtype == np.bool_ and buf.last_value.shape == (7,)
    assert all(offset % 64 == 0 for offset in layout.offsets().values())
    view = buf.row_view(2, 5)
    view.rewards[:] = 1.0
    assert buf.rewards[:, 2:5].sum() == 15 and buf.rewards.sum() == 15


def test_shared_buffers_attach_and_unlink():
    layout = BufferLayout(3, 4, 2)
    owner = RolloutBuffers.create_shared(layout)
    name = owner.shm.name
    other = RolloutBuffers.attach(name, layout)
    other.obs[1, 2, 1] = 7.0
    assert owner.obs[1, 2, 1] == 7.0
    other.close()
    owner.unlink()
    assert name not in shm_segments()


# ----------------------------------------------------------------------------- one runner
@pytest.mark.parametrize("offsets", [False, True])
def test_sample_matches_a_replayed_arena_batch(offsets):
    """obs[t] is what the policy saw, rewards[t] what action t earned; truncation bootstraps,
    per row: V(final obs) where the row's arena ended, 0 elsewhere (runners default to offsets)."""
    T = 8  # episode_length 6: without offsets, truncation after step index 5
    kw = {} if offsets else {"episode_offsets": False}
    runner = EnvRunner(CONFIG, arena_count=3, first_arena=2, seed=11, policy_config=SMALL_POLICY,
                       rollout_length=T, **kw)
    policy = weights()
    runner.set_weights(policy.state_dict(), version=4)
    info = runner.sample()
    buf = runner.buffers
    assert info["weights_version"] == 4 and info["agent_steps"] == T * 36
    assert info["metrics"]["steps"].tolist() == [T] * 3

    replay = ArenaBatch(CONFIG, 3, seed=11, first_arena=2, episode_offsets=offsets)
    obs = replay.reset().copy()
    assert (len(set(replay.episode_step.tolist())) == 3) == offsets
    partial = 0
    for t in range(T):
        np.testing.assert_array_equal(buf.obs[t], obs)
        with torch.no_grad():
            logprob, _, value = policy.evaluate(torch.from_numpy(obs), torch.from_numpy(buf.actions[t]).long())
        np.testing.assert_allclose(buf.logprobs[t], logprob.numpy(), rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(buf.values[t], value.numpy(), rtol=1e-5, atol=1e-6)
        obs, reward, _, truncated, step_info = replay.step(buf.actions[t])
        obs = obs.copy()
        np.testing.assert_array_equal(buf.rewards[t], reward)
        np.testing.assert_array_equal(buf.truncated[t], truncated)
        if not offsets:
            assert buf.truncated[t].tolist() == [t == 5] * 36
        partial += bool(truncated.any() and not truncated.all())
        if truncated.any():
            with torch.no_grad():
                final_value = policy(torch.from_numpy(step_info["final_obs"]))[1].numpy()
            np.testing.assert_allclose(buf.bootstrap_values[t][truncated], final_value[truncated], rtol=1e-5,
                                       atol=1e-6)
        assert not buf.bootstrap_values[t][~truncated].any()
    assert (partial >= 3) if offsets else partial == 0  # staggered: arenas ended alone
    assert runner.batch.episode_step.tolist() == replay.episode_step.tolist()
    with torch.no_grad():
        np.testing.assert_allclose(buf.last_value, policy(torch.from_numpy(obs))[1].numpy(), rtol=1e-5, atol=1e-6)
    # per-arena counters of this rollout match the replay's
    replay_metrics = replay.metrics()
    for key in ("cum_reward", "right", "wrong"):
        np.testing.assert_allclose(info["metrics"][key], replay_metrics[key])


def test_actions_follow_the_policy_probabilities():
    runner = EnvRunner(CONFIG, arena_count=64, seed=0, policy_config=SMALL_POLICY, rollout_length=4)
    policy = weights()
    with torch.no_grad():
        policy.policy_head.weight.zero_()
        policy.policy_head.bias.copy_(torch.log(torch.tensor([0.1, 0.2, 0.7])))
    runner.set_weights(torch.nn.utils.parameters_to_vector(policy.parameters()), version=0)
    runner.sample()
    freq = np.bincount(runner.buffers.actions.ravel(), minlength=3) / runner.buffers.actions.size
    np.testing.assert_allclose(freq, [0.1, 0.2, 0.7], atol=0.02)
    np.testing.assert_allclose(runner.buffers.logprobs[runner.buffers.actions == 2], np.log(0.7), rtol=1e-5)


def test_runner_samples_by_policy_act_on_heads_inference(monkeypatch):
    """A rollout is `SharedPolicy.act` (the one sampler) with the runner's generator, step by
    step, bit for bit, and its bootstrap and last values are `heads_inference`: the runner never
    runs the autograd `heads`, whatever the grad mode."""
    from warp_het.training.runners.runner import runner_seed

    def autograd_heads(obs):
        raise AssertionError("the runner ran the autograd heads")

    runner = EnvRunner(CONFIG, arena_count=3, first_arena=1, seed=4, policy_config=SMALL_POLICY, rollout_length=8)
    policy = weights()
    with torch.no_grad():
        policy.policy_head.weight.normal_(0, 0.5)
    runner.set_weights(policy.state_dict(), version=0)
    monkeypatch.setattr(runner.policy, "heads", autograd_heads)
    runner.sample()
    buf = runner.buffers
    assert buf.truncated.any()
    gen = torch.Generator().manual_seed(runner_seed(4, 1, 0))
    replay = ArenaBatch(CONFIG, 3, seed=4, first_arena=1, episode_offsets=True)
    obs = replay.reset().copy()
    for t in range(8):
        actions, logprob, value = policy.act(torch.from_numpy(obs), generator=gen)
        np.testing.assert_array_equal(buf.actions[t], actions.numpy())
        np.testing.assert_array_equal(buf.logprobs[t], logprob.numpy())
        np.testing.assert_array_equal(buf.values[t], value.numpy())
        obs, _, _, truncated, info = replay.step(buf.actions[t])
        obs = obs.copy()
        if truncated.any():
            final = policy.heads_inference(torch.from_numpy(info["final_obs"]))[:, -1].numpy()
            np.testing.assert_array_equal(buf.bootstrap_values[t][truncated], final[truncated])
    np.testing.assert_array_equal(buf.last_value, policy.heads_inference(torch.from_numpy(obs))[:, -1].numpy())


def test_set_weights_rejects_wrong_size_and_never_aliases():
    runner = EnvRunner(CONFIG, arena_count=1, policy_config=SMALL_POLICY, rollout_length=1)
    with pytest.raises(ValueError, match="flat weights must have"):
        runner.set_weights(np.zeros(5, np.float32), 0)
    flat = torch.nn.utils.parameters_to_vector(weights().parameters()).detach().numpy().copy()
    runner.set_weights(flat, 1)
    flat[:] = 0.0
    assert float(runner.policy.trunk[0].weight.abs().sum()) > 0


def test_state_round_trip_continues_exactly():
    runner = EnvRunner(CONFIG, arena_count=2, seed=3, policy_config=SMALL_POLICY, rollout_length=5)
    runner.set_weights(weights().state_dict(), 0)
    runner.sample()
    state = runner.get_state()
    first = {k: v.copy() for k, v in runner.buffers.arrays().items()}
    first_info = runner.sample()
    other = EnvRunner(CONFIG, arena_count=2, seed=3, policy_config=SMALL_POLICY, rollout_length=5)
    other.set_weights(weights().state_dict(), 0)
    other.set_state(state)
    second_info = other.sample()
    for name, array in first.items():
        np.testing.assert_array_equal(runner.buffers.arrays()[name], other.buffers.arrays()[name], err_msg=name)
    np.testing.assert_array_equal(first_info["metrics"]["cum_reward"], second_info["metrics"]["cum_reward"])
    assert first  # (the rollout before the state was taken differs, as it should)


def test_evaluate_is_reproducible_and_leaves_training_alone():
    def make():
        runner = EnvRunner(CONFIG, arena_count=4, seed=5, policy_config=SMALL_POLICY, rollout_length=3)
        runner.set_weights(weights().state_dict(), 0)
        return runner

    a, b = make(), make()
    ev1 = a.evaluate(steps=20, arena_count=6, seed=9)
    ev2 = a.evaluate(steps=20, arena_count=6, seed=9)
    greedy = a.evaluate(steps=20, arena_count=6, seed=9, greedy=True)
    assert ev1["steps"].tolist() == [20] * 6 and ev1["right"].shape == (6, 2)
    np.testing.assert_array_equal(ev1["cum_reward"], ev2["cum_reward"])
    assert greedy["cum_reward"].shape == (6,)
    a.sample()
    b.sample()
    np.testing.assert_array_equal(a.buffers.obs, b.buffers.obs)
    np.testing.assert_array_equal(a.buffers.actions, b.buffers.actions)


# ----------------------------------------------------------------------------- groups
def sample_twice(backend, runners=2, arenas=5, segments=None, start_wait=False, **kwargs):
    with runner_group(backend, CONFIG, arenas, runners, seed=7, policy_config=SMALL_POLICY, rollout_length=4,
                      **kwargs) as group:
        if segments is not None:
            segments.extend(getattr(group, "segment_names", []))
        group.push_weights(weights(), 0)
        out = []
        for version in (1, 2):
            if start_wait:
                group.sample_start()
                assert group.sampling
                infos = group.sample_wait()
                assert not group.sampling
            else:
                infos = group.sample_all()
            out.append(({k: v.copy() for k, v in group.buffers.arrays().items()}, infos))
            group.push_weights(weights(seed=version + 1), version)
        evaluation = group.evaluate(steps=10, arena_count=3)
    return out, evaluation


def assert_same_samples(a, b):
    (runs_a, eval_a), (runs_b, eval_b) = a, b
    for (arrays_a, infos_a), (arrays_b, infos_b) in zip(runs_a, runs_b):
        for name in arrays_a:
            np.testing.assert_array_equal(arrays_a[name], arrays_b[name], err_msg=name)
        for ia, ib in zip(infos_a, infos_b):
            assert ia["weights_version"] == ib["weights_version"]
            for key in ia["metrics"]:
                np.testing.assert_array_equal(ia["metrics"][key], ib["metrics"][key], err_msg=key)
    for key in eval_a:
        if key != "time_s":
            np.testing.assert_array_equal(eval_a[key], eval_b[key], err_msg=key)


@pytest.fixture(scope="module")
def inline_samples():
    return sample_twice("inline")


def test_split_arenas():
    assert split_arenas(5, 2) == [(0, 3), (3, 2)]
    assert split_arenas(4, 4) == [(0, 1), (1, 1), (2, 1), (3, 1)]


def test_inline_group_reports_versions_and_per_arena_metrics(inline_samples):
    (first, infos), (second, infos2) = inline_samples[0]
    assert [i["weights_version"] for i in infos] == [0, 0]
    assert [i["weights_version"] for i in infos2] == [1, 1]
    assert [(i["first_arena"], i["arena_count"]) for i in infos] == [(0, 3), (3, 2)]
    assert infos[0]["metrics"]["right"].shape == (3, 2)
    assert not np.array_equal(first["obs"], second["obs"])
    assert inline_samples[1]["cum_reward"].shape == (3,)


def test_process_group_matches_inline_exactly(inline_samples):
    segments = []
    assert_same_samples(sample_twice("process", segments=segments), inline_samples)
    # This group's own segments are gone (other processes may own warp_het_* segments meanwhile).
    assert len(segments) >= 2 and not set(segments) & shm_segments()


@pytest.mark.parametrize("backend", ["inline", "process"])
def test_sample_start_then_wait_is_sample_all(backend, inline_samples):
    assert_same_samples(sample_twice(backend, start_wait=True), inline_samples)


def test_nothing_else_runs_while_a_sample_is_in_flight():
    with runner_group("process", CONFIG, 4, 2, seed=7, policy_config=SMALL_POLICY, rollout_length=4) as group:
        group.push_weights(weights(), 0)
        with pytest.raises(RuntimeError, match=r"no sample in flight; call sample_start\(\) first"):
            group.sample_wait()
        group.sample_start()
        with pytest.raises(RuntimeError, match=r"a sample is already in flight"):
            group.sample_start()
        for call in (group.sample_all, group.get_states, lambda: group.push_weights(weights(), 1),
                     lambda: group.evaluate(steps=2)):
            with pytest.raises(RuntimeError, match=r"while a sample is in flight; call sample_wait\(\) first"):
                call()
        infos = group.sample_wait()
        assert [i["weights_version"] for i in infos] == [0, 0]
        group.push_weights(weights(), 1)  # usable again
        assert [i["weights_version"] for i in group.sample_all()] == [1, 1]


def test_arena_dynamics_do_not_depend_on_the_split():
    """Same actions -> same observations, whatever runner holds an arena."""
    whole = EnvRunner(CONFIG, arena_count=4, seed=2, policy_config=SMALL_POLICY, rollout_length=3)
    parts = [EnvRunner(CONFIG, arena_count=2, first_arena=f, seed=2, policy_config=SMALL_POLICY, rollout_length=3)
             for f in (0, 2)]
    np.testing.assert_array_equal(whole.batch.obs_np, np.concatenate([p.batch.obs_np for p in parts]))
    for _ in range(7):
        actions = np.random.default_rng(0).integers(0, 3, whole.rows).astype(np.int32)
        whole.batch.step(actions)
        for i, p in enumerate(parts):
            p.batch.step(actions[i * 24:(i + 1) * 24])
    np.testing.assert_array_equal(whole.batch.obs_np, np.concatenate([p.batch.obs_np for p in parts]))


@pytest.mark.parametrize("kwargs, message", [
    ({"backend": "threads"}, r"backend must be one of \('inline', 'process', 'ray'\), got 'threads'"),
    ({"num_env_runners": 0}, r"num_env_runners must be an int >= 1, got 0"),
    ({"num_env_runners": 4, "arena_count": 3}, r"num_env_runners \(4\) must not exceed arena_count \(3\)"),
    ({"rollout_length": 0}, r"rollout_length must be an int >= 1, got 0"),
    ({"timeout_s": 0}, r"timeout_s must be a positive number, got 0"),
])
def test_bad_group_settings_raise(kwargs, message):
    args = dict(backend="inline", arena_config=CONFIG, arena_count=4, num_env_runners=2)
    args.update(kwargs)
    with pytest.raises(ValueError, match=message):
        runner_group(**args)


def test_push_weights_checks_size():
    with runner_group("inline", CONFIG, 2, 1, policy_config=SMALL_POLICY) as group:
        # what is not set comes from RunnerSettings, the one place the defaults live
        assert (group.rollout_length, group.timeout_s, group.restart_failed, group.max_restarts) == (16, 300.0, False, 3)
        with pytest.raises(ValueError, match="weights must have"):
            group.push_weights(np.zeros(3, np.float32), 0)


# ----------------------------------------------------------------------------- failures
def process_group(monkeypatch, mode, **kwargs):
    monkeypatch.setenv("WARP_HET_TEST_FAIL", mode)
    group = runner_group("process", CONFIG, 4, 2, policy_config=SMALL_POLICY, rollout_length=2,
                         runner_class=FailingRunner, **kwargs)
    group.push_weights(weights(), 0)
    group.sample_all()
    return group


def assert_all_gone(group):
    for pid in group.pids:
        with pytest.raises(ProcessLookupError):
            os.kill(pid, 0)
    assert not set(group.segment_names) & shm_segments()


def test_runner_exception_comes_back_with_its_traceback(monkeypatch):
    group = process_group(monkeypatch, "raise")
    with pytest.raises(RunnerError, match="env runner 1") as info:
        group.sample_all()
    assert info.value.runner_id == 1
    assert "ValueError: boom in runner" in str(info.value)
    assert "in sample" in info.value.remote_traceback
    assert group.closed
    assert_all_gone(group)


def test_killed_runner_is_a_clear_error(monkeypatch):
    group = process_group(monkeypatch, "none")
    os.kill(group.pids[0], signal.SIGKILL)
    with pytest.raises(RunnerError, match=r"env runner 0: process \d+ died during 'sample' with exit code -9 "
                                          r"\(killed by SIGKILL\)"):
        group.sample_all()
    assert_all_gone(group)


def test_hanging_runner_times_out(monkeypatch):
    group = process_group(monkeypatch, "hang", timeout_s=2.0)
    start = time.monotonic()
    with pytest.raises(TimeoutError, match=r"env runner 1 \(pid \d+\) did not answer 'sample' within 2 s"):
        group.sample_all()
    assert time.monotonic() - start < 15  # promised latency: the 2 s deadline, then clean-up; bound > 5x the deadline
    assert_all_gone(group)


def test_failed_runner_is_restarted_when_configured(monkeypatch):
    group = process_group(monkeypatch, "none", restart_failed=True)
    try:
        old = group.pids[1]
        os.kill(old, signal.SIGKILL)
        infos = group.sample_all()
        assert group.restarts == [0, 1] and group.pids[1] != old
        assert [i["weights_version"] for i in infos] == [0, 0]  # the new runner got the weights
        [event] = group.restart_log
        assert event["runner"] == 1 and event["restart"] == 1
        assert f"process {old} died during 'sample' with exit code -9 (killed by SIGKILL)" in event["cause"]
        group.sample_all()
    finally:
        group.close()
    assert_all_gone(group)


def test_restarts_past_the_limit_raise_one_line(monkeypatch):
    group = process_group(monkeypatch, "none", restart_failed=True, max_restarts=1)
    try:
        os.kill(group.pids[0], signal.SIGKILL)
        group.sample_all()
        os.kill(group.pids[0], signal.SIGKILL)
        with pytest.raises(RunnerError) as info:
            group.sample_all()
        assert info.value.summary.startswith("env runner 0: process ") and "killed by SIGKILL" in info.value.summary
        assert "not restarted (restarts used: 1" in info.value.summary and "\n" not in info.value.summary
    finally:
        group.close()
    assert_all_gone(group)


@pytest.mark.slow
def test_ray_actor_that_dies_is_restarted_then_gives_up():
    """The Ray backend restarts a dead actor (fresh arenas, latest weights) like the process one."""
    ray = pytest.importorskip("ray")
    group = runner_group("ray", CONFIG, 4, 2, seed=7, policy_config=SMALL_POLICY, rollout_length=4,
                         restart_failed=True, max_restarts=1)
    try:
        group.push_weights(weights(), 3)
        group.sample_all()
        ray.kill(group.actors[1], no_restart=True)
        infos = group.sample_all()
        assert group.restarts == [0, 1] and [i["weights_version"] for i in infos] == [3, 3]
        assert "ray actor died during 'sample'" in group.restart_log[0]["cause"]
        ray.kill(group.actors[1], no_restart=True)
        with pytest.raises(RunnerError, match=r"env runner 1: ray actor died during 'sample'.*not restarted"):
            group.sample_all()
        assert group.closed
    finally:
        group.close()


def test_close_is_idempotent_and_leaves_nothing(monkeypatch):
    group = process_group(monkeypatch, "none")
    group.close()
    group.close()
    assert_all_gone(group)
    with pytest.raises(RuntimeError, match="closed"):
        group.sample_all()


def test_runner_that_fails_to_start_reports_it():
    bad = presets.two_type()
    with pytest.raises(RunnerError, match="env runner 0") as info:
        runner_group("process", bad, 2, 1, policy_config=SMALL_POLICY, rollout_length=2,
                     runner_class=BrokenInitRunner)
    assert "broken on purpose" in info.value.remote_traceback


class BrokenInitRunner(EnvRunner):
    def __init__(self, *args, **kwargs):
        raise RuntimeError("broken on purpose")


# ----------------------------------------------------------------------------- ray
@pytest.fixture(scope="module")
def local_ray():
    ray = pytest.importorskip("ray")
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield ray
    ray.shutdown()


def test_ray_group_matches_inline_exactly(local_ray, inline_samples):
    assert_same_samples(sample_twice("ray"), inline_samples)
    assert_same_samples(sample_twice("ray", start_wait=True), inline_samples)
    assert local_ray.is_initialized()  # the group did not shut down a Ray it did not start
