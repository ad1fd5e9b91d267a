"""Tests for warp_het.rl.ppo (GAE, losses, the Learner update and its NaN safety) and for
warp_het.rl.fused against it (the same loss terms and gradients)."""

import copy
import math

import numpy as np
import pytest
import torch
from hypothesis import given, settings, strategies as st
from hypothesis.extra import numpy as hnp

from warp_het.rl.policy import PolicyConfig, SharedPolicy
from warp_het.rl import fused
from warp_het.rl.ppo import (
    Learner,
    PPOSettings,
    clipped_policy_loss,
    compute_gae,
    explained_variance,
    ppo_loss,
    value_loss,
)

OBS_DIM = 6


# ----------------------------------------------------------------------------- GAE


def gae_reference(rewards, values, truncated, terminated, bootstrap, last_value, gamma, lam):
    """float64 numpy GAE by the explicit sum A_t = sum_k (gamma*lam)^k delta_{t+k} inside an episode."""
    steps, agents = rewards.shape
    adv = np.zeros((steps, agents))
    for b in range(agents):
        delta = np.zeros(steps)
        for t in range(steps):
            if terminated[t, b]:
                following = 0.0
            elif truncated[t, b]:
                following = bootstrap[t, b]
            elif t == steps - 1:
                following = last_value[b]
            else:
                following = values[t + 1, b]
            delta[t] = rewards[t, b] + gamma * following - values[t, b]
        for t in range(steps):
            k = t
            while True:
                adv[t, b] += (gamma * lam) ** (k - t) * delta[k]
                if terminated[k, b] or truncated[k, b] or k == steps - 1:
                    break
                k += 1
    return adv, adv + values


def test_gae_hand_computed_three_steps():
    # gamma 0.9, lambda 0.8 -> gamma*lambda = 0.72. Column 0: no episode end;
    # column 1: truncated after t=1 with V(final obs) = 4; column 2: terminated after t=0.
    rewards = torch.tensor([[1.0, 1.0, 1.0], [2.0, 2.0, 2.0], [3.0, 3.0, 3.0]], dtype=torch.float64)
    values = torch.tensor([[0.5] * 3, [1.0] * 3, [1.5] * 3], dtype=torch.float64)
    truncated = torch.zeros(3, 3, dtype=torch.bool)
    truncated[1, 1] = True
    terminated = torch.zeros(3, 3, dtype=torch.bool)
    terminated[0, 2] = True
    bootstrap = torch.full((3, 3), 4.0, dtype=torch.float64)  # only [1, 1] is used
    last_value = torch.full((3,), 2.0, dtype=torch.float64)
    adv, ret = compute_gae(rewards, values, truncated, last_value, 0.9, 0.8,
                           bootstrap_values=bootstrap, terminated=terminated)
    # deltas, no ends: d2 = 3 + .9*2 - 1.5 = 3.3, d1 = 2 + .9*1.5 - 1 = 2.35, d0 = 1 + .9*1 - .5 = 1.4
    # truncated at t=1: d1 = 2 + .9*4 - 1 = 4.6 ; terminated at t=0: d0 = 1 - .5 = 0.5
    expected = torch.tensor(
        [
            [1.4 + 0.72 * (2.35 + 0.72 * 3.3), 1.4 + 0.72 * 4.6, 0.5],
            [2.35 + 0.72 * 3.3, 4.6, 2.35 + 0.72 * 3.3],
            [3.3, 3.3, 3.3],
        ],
        dtype=torch.float64,
    )
    torch.testing.assert_close(adv, expected)
    assert adv[0, 0].item() == pytest.approx(4.80272)
    torch.testing.assert_close(ret, expected + values)


def test_gae_truncation_on_last_step_uses_bootstrap_not_last_value():
    rewards = torch.tensor([[1.0]])
    values = torch.tensor([[0.25]])
    adv, ret = compute_gae(rewards, values, torch.tensor([[True]]), torch.tensor([100.0]), 0.5, 0.9,
                           bootstrap_values=torch.tensor([[2.0]]))
    assert adv.item() == pytest.approx(1.0 + 0.5 * 2.0 - 0.25)
    assert ret.item() == pytest.approx(2.0)


def test_gae_terminated_single_step_is_reward_minus_value():
    rewards = torch.tensor([[1.0, 0.0, 1.0]])
    values = torch.tensor([[0.3, 0.6, -0.2]])
    adv, ret = compute_gae(rewards, values, torch.zeros(1, 3, dtype=torch.bool), torch.full((3,), 9.0),
                           0.99, 0.95, terminated=torch.ones(1, 3, dtype=torch.bool))
    torch.testing.assert_close(adv, rewards - values)
    torch.testing.assert_close(ret, rewards)


@settings(max_examples=150, deadline=None)
@given(
    data=st.data(),
    steps=st.integers(1, 7),
    agents=st.integers(1, 4),
    gamma=st.floats(0.0, 1.0),
    lam=st.floats(0.0, 1.0),
)
def test_gae_matches_numpy_reference(data, steps, agents, gamma, lam):
    floats = st.floats(-10.0, 10.0, allow_nan=False, allow_infinity=False)
    shape = (steps, agents)
    rewards = data.draw(hnp.arrays(np.float64, shape, elements=floats))
    values = data.draw(hnp.arrays(np.float64, shape, elements=floats))
    bootstrap = data.draw(hnp.arrays(np.float64, shape, elements=floats))
    last_value = data.draw(hnp.arrays(np.float64, (agents,), elements=floats))
    truncated = data.draw(hnp.arrays(np.bool_, shape))
    terminated = data.draw(hnp.arrays(np.bool_, shape))
    adv, ret = compute_gae(
        torch.from_numpy(rewards), torch.from_numpy(values), torch.from_numpy(truncated),
        torch.from_numpy(last_value), gamma, lam,
        bootstrap_values=torch.from_numpy(bootstrap), terminated=torch.from_numpy(terminated),
    )
    ref_adv, ref_ret = gae_reference(rewards, values, truncated, terminated, bootstrap, last_value, gamma, lam)
    np.testing.assert_allclose(adv.numpy(), ref_adv, rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(ret.numpy(), ref_ret, rtol=1e-10, atol=1e-10)


def test_gae_float32_matches_float64():
    gen = torch.Generator().manual_seed(3)
    rewards, values, bootstrap = (torch.randn(16, 5, generator=gen) for _ in range(3))
    truncated = torch.rand(16, 5, generator=gen) < 0.2
    last_value = torch.randn(5, generator=gen)
    adv32, _ = compute_gae(rewards, values, truncated, last_value, 0.99, 0.95, bootstrap)
    adv64, _ = compute_gae(rewards.double(), values.double(), truncated, last_value.double(), 0.99, 0.95,
                           bootstrap.double())
    assert adv32.dtype == torch.float32
    torch.testing.assert_close(adv32.double(), adv64, atol=1e-5, rtol=1e-5)


def test_gae_truncation_without_bootstrap_raises():
    with pytest.raises(ValueError, match="bootstrap_values is required"):
        compute_gae(torch.zeros(2, 1), torch.zeros(2, 1), torch.tensor([[True], [False]]),
                    torch.zeros(1), 0.99, 0.95)


def test_gae_shape_mismatch_raises():
    with pytest.raises(ValueError, match=r"values must have shape \[3, 2\] like rewards, got \[2, 3\]"):
        compute_gae(torch.zeros(3, 2), torch.zeros(2, 3), torch.zeros(3, 2), torch.zeros(2), 0.99, 0.95)
    with pytest.raises(ValueError, match=r"last_value must have shape \[2\], got \[3\]"):
        compute_gae(torch.zeros(3, 2), torch.zeros(3, 2), torch.zeros(3, 2), torch.zeros(3), 0.99, 0.95)


# ----------------------------------------------------------------------------- losses


def test_clipped_policy_loss_hand_numbers():
    old = torch.zeros(4)
    new = torch.log(torch.tensor([1.5, 1.5, 0.5, 1.1]))
    adv = torch.tensor([1.0, -1.0, -2.0, 3.0])
    # per sample max(-A r, -A clip(r)): [-1.2, 1.5, 1.6, -3.3]
    loss = clipped_policy_loss(new, old, adv, 0.2)
    assert loss.item() == pytest.approx((-1.2 + 1.5 + 1.6 - 3.3) / 4, abs=1e-6)


def test_value_loss_hand_numbers():
    value, old, ret = torch.tensor([2.0, 0.0]), torch.tensor([1.0, 0.5]), torch.tensor([3.0, 1.0])
    assert value_loss(value, old, ret, 0.2, False).item() == pytest.approx(0.5 * (1.0 + 1.0) / 2)
    # clipped values: [1.2, 0.3] -> squared errors [3.24, 0.49]; max with [1, 1] -> [3.24, 1]
    assert value_loss(value, old, ret, 0.2, True).item() == pytest.approx(0.5 * (3.24 + 1.0) / 2)


def test_explained_variance():
    target = torch.tensor([1.0, 2.0, 3.0, 4.0])
    assert explained_variance(target, target) == pytest.approx(1.0)
    assert explained_variance(torch.full((4,), 2.5), target) == pytest.approx(0.0)
    assert math.isnan(explained_variance(target, torch.ones(4)))


# ----------------------------------------------------------------------------- settings


@pytest.mark.parametrize(
    "field, value, message",
    [
        ("lr", 0.0, r"lr must be a finite float > 0, got 0.0"),
        ("lr", float("nan"), r"lr must be a finite float > 0, got nan"),
        ("gamma", 1.5, r"gamma must be in \[0, 1\], got 1.5"),
        ("gae_lambda", -0.1, r"gae_lambda must be in \[0, 1\], got -0.1"),
        ("clip", 0.0, r"clip must be a finite float > 0, got 0.0"),
        ("epochs", 0, r"epochs must be an int >= 1, got 0"),
        ("epochs", 2.0, r"epochs must be an int >= 1, got 2.0"),
        ("minibatch_count", 0, r"minibatch_count must be an int >= 1, got 0"),
        ("entropy_coef", -1.0, r"entropy_coef must be a finite float >= 0, got -1.0"),
        ("value_coef", -0.5, r"value_coef must be a finite float >= 0, got -0.5"),
        ("max_grad_norm", 0.0, r"max_grad_norm must be a float > 0"),
        ("adam_eps", 0.0, r"adam_eps must be a finite float > 0, got 0.0"),
        ("normalize_advantages", 1, r"normalize_advantages must be a bool, got 1"),
        ("clip_value_loss", "yes", r"clip_value_loss must be a bool, got 'yes'"),
        ("implementation", "numpy", r"implementation must be one of \['autograd', 'fused'\], got 'numpy'"),
    ],
)
def test_bad_settings_raise(field, value, message):
    with pytest.raises(ValueError, match=message):
        PPOSettings(**{field: value})


def test_default_settings():
    s = PPOSettings()
    assert (s.lr, s.gamma, s.gae_lambda, s.clip, s.epochs, s.minibatch_count) == (3e-4, 0.99, 0.95, 0.2, 3, 32)
    assert (s.entropy_coef, s.value_coef, s.max_grad_norm, s.adam_eps) == (5e-3, 0.5, 0.5, 1e-5)
    assert s.normalize_advantages and not s.clip_value_loss
    assert s.implementation == "fused"  # the faster one here (BENCHMARKS.md)
    PPOSettings(max_grad_norm=math.inf)  # inf disables clipping


# ----------------------------------------------------------------------------- learner


def make_learner(seed: int = 0, policy: PolicyConfig = PolicyConfig(), **settings) -> Learner:
    """A learner on the small test batches: 4 minibatches unless `settings` says otherwise."""
    torch.manual_seed(seed)
    return Learner(SharedPolicy(OBS_DIM, policy), PPOSettings(**{"minibatch_count": 4, **settings}), seed=seed)


def rollout_batch(policy: SharedPolicy, size: int = 64, seed: int = 1) -> dict[str, torch.Tensor]:
    """Random-obs batch from the policy itself, with random advantages/returns."""
    gen = torch.Generator().manual_seed(seed)
    obs = torch.randn(size, policy.obs_dim, generator=gen)
    actions, logprobs, values = policy.act(obs, generator=gen)
    return {
        "obs": obs,
        "actions": actions,
        "logprobs": logprobs,
        "values": values,
        "advantages": torch.randn(size, generator=gen),
        "returns": torch.randn(size, generator=gen),
    }


def learner_tensors(learner: Learner) -> dict[str, torch.Tensor]:
    """Every tensor in the learner's state (policy, Adam moments and steps, RNG) by a flat name."""
    out = {f"policy.{k}": v.clone() for k, v in learner.policy.state_dict().items()}
    for pid, state in learner.optimizer.state_dict()["state"].items():
        for key, value in state.items():
            out[f"optim.{pid}.{key}"] = torch.as_tensor(value).clone()
    out["generator"] = learner.generator.get_state().clone()
    return out


def assert_same_state(before: dict[str, torch.Tensor], learner: Learner) -> None:
    after = learner_tensors(learner)
    assert sorted(after) == sorted(before)
    for key, value in before.items():
        assert torch.equal(after[key], value), key
    assert all(p.grad is None for p in learner.policy.parameters())


@pytest.mark.parametrize("implementation", ["autograd", "fused"])
def test_update_returns_finite_metrics_and_changes_parameters(implementation):
    learner = make_learner(implementation=implementation)
    before = {k: v.clone() for k, v in learner.policy.state_dict().items()}
    metrics = learner.update(rollout_batch(learner.policy))
    assert set(metrics) == {"policy_loss", "value_loss", "entropy", "approx_kl", "clip_fraction",
                            "explained_variance", "grad_norm"}
    assert all(isinstance(v, float) and math.isfinite(v) for v in metrics.values())
    assert metrics["entropy"] == pytest.approx(math.log(3), abs=0.01)
    assert metrics["grad_norm"] > 0
    assert 0 <= metrics["clip_fraction"] <= 1 and metrics["approx_kl"] >= 0
    changed = [k for k, v in learner.policy.state_dict().items() if not torch.equal(v, before[k])]
    assert sorted(changed) == sorted(before)
    steps = {int(s["step"]) for s in learner.optimizer.state_dict()["state"].values()}
    assert steps == {3 * 4}  # epochs x minibatch_count Adam steps


@pytest.mark.parametrize("implementation", ["autograd", "fused"])
def test_positive_advantage_increases_action_probability(implementation):
    learner = make_learner(lr=1e-3, implementation=implementation)
    gen = torch.Generator().manual_seed(0)
    obs = torch.randn(128, OBS_DIM, generator=gen)
    actions, logprobs, values = learner.policy.act(obs, generator=gen)
    advantages = torch.where(actions == 1, 1.0, -0.5)
    batch = {"obs": obs, "actions": actions, "logprobs": logprobs, "values": values,
             "advantages": advantages, "returns": values.clone()}
    with torch.no_grad():
        prob_before = learner.policy(obs)[0].softmax(-1)[:, 1].mean().item()
    learner.update(batch)
    with torch.no_grad():
        prob_after = learner.policy(obs)[0].softmax(-1)[:, 1].mean().item()
    assert prob_before == pytest.approx(1 / 3, abs=0.02)
    assert prob_after > prob_before + 0.05


def test_huge_lr_reports_kl_and_clipping():
    small = make_learner(lr=1e-5).update(rollout_batch(make_learner().policy))
    learner = make_learner(lr=0.5)
    metrics = learner.update(rollout_batch(learner.policy))
    assert small["approx_kl"] < 1e-4 and small["clip_fraction"] == 0.0
    assert metrics["approx_kl"] > 0.05
    assert metrics["clip_fraction"] > 0.1


def test_clip_value_loss_runs():
    learner = make_learner(clip_value_loss=True)
    metrics = learner.update(rollout_batch(learner.policy))
    assert math.isfinite(metrics["value_loss"])


def test_minibatch_count_must_divide_batch_size():
    learner = make_learner(minibatch_count=3)
    with pytest.raises(ValueError, match="minibatch_count must divide the batch size 64, got 3"):
        learner.update(rollout_batch(learner.policy, size=64))


def test_malformed_batch_raises():
    learner = make_learner()
    batch = rollout_batch(learner.policy)
    with pytest.raises(KeyError, match="missing \\['returns'\\]"):
        learner.update({k: v for k, v in batch.items() if k != "returns"})
    with pytest.raises(ValueError, match=r"batch\['values'\] must be flat with shape \[64\]"):
        learner.update({**batch, "values": batch["values"].reshape(8, 8)})
    with pytest.raises(ValueError, match=r"batch\['actions'\] must lie in \[0, 3\)"):
        learner.update({**batch, "actions": batch["actions"] + 3})


@pytest.mark.parametrize("key", ["obs", "logprobs", "values", "advantages", "returns"])
@pytest.mark.parametrize("bad", [float("nan"), float("inf")])
def test_non_finite_batch_raises_and_leaves_state_unchanged(key, bad):
    learner = make_learner()
    learner.update(rollout_batch(learner.policy, seed=7))  # non-empty Adam state
    before = learner_tensors(learner)
    batch = rollout_batch(learner.policy)
    batch[key] = batch[key].clone()
    batch[key].view(-1)[5] = bad
    with pytest.raises(FloatingPointError, match=rf"batch\['{key}'\] contains 1 non-finite"):
        learner.update(batch)
    assert_same_state(before, learner)


@pytest.mark.parametrize("implementation", ["autograd", "fused"])
def test_non_finite_loss_from_huge_obs_rolls_back(implementation):
    learner = make_learner(implementation=implementation)
    learner.update(rollout_batch(learner.policy, seed=7))
    before = learner_tensors(learner)
    batch = rollout_batch(learner.policy)
    batch["obs"] = batch["obs"] * 1e30  # finite input, but values overflow float32 when squared
    with pytest.raises(FloatingPointError, match="non-finite loss .* at epoch 1, minibatch 1; parameters left unchanged"):
        learner.update(batch)
    assert_same_state(before, learner)


@pytest.mark.parametrize("implementation", ["autograd", "fused"])
def test_non_finite_gradient_mid_update_rolls_back_everything(implementation):
    learner = make_learner(implementation=implementation)
    learner.update(rollout_batch(learner.policy, seed=7))
    before = learner_tensors(learner)
    calls = []

    def poison(grad):  # the 6th backward pass (epoch 2, minibatch 2) yields an inf gradient
        calls.append(1)
        return grad * math.inf if len(calls) == 6 else grad

    handle = learner.policy.trunk[0].weight.register_hook(poison)
    try:
        with pytest.raises(FloatingPointError,
                           match=r"non-finite gradient in trunk\.0\.weight at epoch 2, minibatch 2; "
                                 r"parameters left unchanged"):
            learner.update(rollout_batch(learner.policy))
    finally:
        handle.remove()
    assert len(calls) == 6  # five optimizer steps really happened and were undone
    assert_same_state(before, learner)
    # the learner is still usable and behaves exactly like a twin that never failed
    twin = make_learner(implementation=implementation)
    twin.update(rollout_batch(twin.policy, seed=7))
    m1 = learner.update(rollout_batch(learner.policy))
    m2 = twin.update(rollout_batch(twin.policy))
    assert m1 == m2
    for a, b in zip(learner.policy.parameters(), twin.policy.parameters()):
        assert torch.equal(a, b)


def test_state_dict_round_trip_reproduces_updates():
    learner = make_learner(seed=3)
    learner.update(rollout_batch(learner.policy, seed=1))
    saved = copy.deepcopy(learner.state_dict())
    other = make_learner(seed=99)
    other.load_state_dict(saved)
    batch = rollout_batch(learner.policy, seed=2)
    m1 = learner.update(batch)
    m2 = other.update(batch)
    assert m1 == m2
    for a, b in zip(learner.policy.parameters(), other.policy.parameters()):
        assert torch.equal(a, b)


def test_load_state_dict_does_not_alias_source_optimizer():
    source = make_learner()
    source.update(rollout_batch(source.policy, seed=1))
    snapshot = learner_tensors(source)
    target = make_learner()
    target.load_state_dict(source.state_dict())
    target.update(rollout_batch(target.policy, seed=2))
    assert_same_state(snapshot, source)


@pytest.mark.parametrize("implementation", ["autograd", "fused"])
def test_contextual_bandit_is_solved(implementation):
    """Two contexts (one-hot obs); the rewarded action is 0 in context 0 and 2 in context 1."""
    torch.manual_seed(0)
    policy = SharedPolicy(2, PolicyConfig())
    # 4 minibatches of 16 (the default 32 would leave 2 samples to normalise advantages over)
    learner = Learner(policy, PPOSettings(minibatch_count=4, implementation=implementation), seed=0)
    gen = torch.Generator().manual_seed(0)
    correct = torch.tensor([0, 2])
    agents = 64
    for _ in range(150):
        context = torch.randint(0, 2, (agents,), generator=gen)
        obs = torch.nn.functional.one_hot(context, 2).float()
        actions, logprobs, values = policy.act(obs, generator=gen)
        rewards = (actions == correct[context]).float()
        adv, ret = compute_gae(rewards[None], values[None], torch.zeros(1, agents, dtype=torch.bool),
                               torch.zeros(agents), 0.99, 0.95, terminated=torch.ones(1, agents, dtype=torch.bool))
        learner.update({"obs": obs, "actions": actions, "logprobs": logprobs, "values": values,
                        "advantages": adv[0], "returns": ret[0]})
    with torch.no_grad():
        probs = policy(torch.eye(2))[0].softmax(-1)
    assert probs[0, 0].item() > 0.9
    assert probs[1, 2].item() > 0.9
    context = torch.randint(0, 2, (1000,), generator=gen)
    actions, _, _ = policy.act(torch.nn.functional.one_hot(context, 2).float(), generator=gen)
    assert (actions == correct[context]).float().mean().item() > 0.9


def test_learner_modules_never_import_warp():
    import subprocess
    import sys

    code = "import sys, warp_het.rl.policy, warp_het.rl.ppo, warp_het.rl.fused; sys.exit('warp' in sys.modules)"
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr or "importing warp_het.rl.ppo pulled in warp"


# ----------------------------------------------------------------------------- fused = specification


@pytest.mark.parametrize("clip_value", [False, True])
def test_hand_written_loss_gradient_matches_autograd(clip_value):
    from warp_het.rl.fused import ppo_loss_grad

    gen = torch.Generator().manual_seed(4)
    n = 512
    heads = (torch.randn(n, 4, generator=gen, dtype=torch.float64) * 2.0).requires_grad_()
    actions = torch.randint(0, 3, (n,), generator=gen)
    old_logprob = torch.log_softmax(torch.randn(n, 3, generator=gen, dtype=torch.float64), -1).gather(
        -1, actions.unsqueeze(-1)).squeeze(-1)  # far from the current policy: many ratios clipped
    advantages = torch.randn(n, generator=gen, dtype=torch.float64)
    old_value = torch.randn(n, generator=gen, dtype=torch.float64)
    returns = torch.randn(n, generator=gen, dtype=torch.float64)
    s = PPOSettings(clip_value_loss=clip_value, entropy_coef=0.05)

    log_probs = torch.log_softmax(heads[:, :3], -1)
    logprob = log_probs.gather(-1, actions.unsqueeze(-1)).squeeze(-1)
    entropy = -(log_probs.exp() * log_probs).sum(-1)
    pg = clipped_policy_loss(logprob, old_logprob, advantages, s.clip)
    v = value_loss(heads[:, 3], old_value, returns, s.clip, clip_value)
    loss = pg - s.entropy_coef * entropy.mean() + s.value_coef * v
    loss.backward()

    grad, terms = ppo_loss_grad(heads.detach(), actions, old_logprob, advantages, old_value, returns, s)
    ratio = (logprob - old_logprob).exp().detach()
    assert float(((ratio - 1).abs() > s.clip).double().mean()) > 0.3  # the clipped branch is exercised
    torch.testing.assert_close(grad, heads.grad, rtol=1e-10, atol=1e-12)
    assert terms["loss"] == pytest.approx(loss.item(), rel=1e-12)
    assert terms["policy_loss"] == pytest.approx(pg.item(), rel=1e-12)
    assert terms["value_loss"] == pytest.approx(v.item(), rel=1e-12)
    assert terms["entropy"] == pytest.approx(entropy.mean().item(), rel=1e-12)


def random_minibatch(size: int, seed: int, compute_dtype: str = "float32"):
    """A policy with non-trivial heads and a batch far from it (many ratios clipped)."""
    torch.manual_seed(seed)
    policy = SharedPolicy(OBS_DIM, PolicyConfig(hidden_sizes=(64, 32), compute_dtype=compute_dtype))
    with torch.no_grad():
        policy.policy_head.weight.normal_(0, 0.3)
        policy.value_head.bias.fill_(0.5)
    gen = torch.Generator().manual_seed(seed)
    batch = rollout_batch(policy, size=size, seed=seed)
    batch["logprobs"] = batch["logprobs"] + 0.3 * torch.randn(size, generator=gen)
    batch["values"] = batch["values"] + 0.3 * torch.randn(size, generator=gen)
    return policy, batch


def gradients(policy, batch, settings, implementation):
    """(terms, {name: grad}) of one minibatch = the whole batch, by either implementation."""
    policy.zero_grad(set_to_none=True)
    rows = torch.arange(batch["obs"].shape[0])
    advantages = batch["advantages"]
    if implementation == "fused":
        terms = fused.backward_minibatch(policy, batch, rows, advantages, settings)
    else:
        minibatch = {key: value for key, value in batch.items() if key != "advantages"}
        loss, terms = ppo_loss(policy, minibatch, advantages, settings)
        loss.backward()
    grads = {name: param.grad.detach().clone() for name, param in policy.named_parameters()}
    policy.zero_grad(set_to_none=True)
    return terms, grads


def relative_error(a: torch.Tensor, b: torch.Tensor) -> float:
    return float((a.double() - b.double()).norm() / b.double().norm())


@pytest.mark.parametrize("clip_value", [False, True])
@pytest.mark.parametrize("size", [1000, 9000])  # 9000 rows: 3 chunks of 3000 in the fused pass
def test_fused_gradient_is_the_autograd_specification_in_float32(size, clip_value):
    """fused.backward_minibatch == ppo_loss + loss.backward(): every loss term and every
    parameter's gradient to float32 rounding, on random batches."""
    settings = PPOSettings(clip_value_loss=clip_value, entropy_coef=0.05)
    for seed in (0, 1):
        policy, batch = random_minibatch(size, seed)
        spec_terms, spec_grads = gradients(policy, batch, settings, "autograd")
        fused_terms, fused_grads = gradients(policy, batch, settings, "fused")
        assert spec_terms["clip_fraction"] > 0.05  # the clipped branch is exercised
        for key in ("policy_loss", "value_loss", "entropy", "approx_kl", "clip_fraction"):
            assert fused_terms[key] == pytest.approx(spec_terms[key], rel=1e-5, abs=1e-7), key
        for name, grad in spec_grads.items():
            assert relative_error(fused_grads[name], grad) < 1e-5, name


def test_fused_gradient_in_bfloat16_is_the_specification_within_bfloat16_rounding():
    """In bfloat16 both implementations round the same matmul operands, so they agree to 1e-4
    (measured: 1e-7); each is within 10% of the float32 gradient, the policy test's bound for
    bfloat16 (measured here: 2.0%; ReLU pre-activations near 0 flip sign under the rounding),
    and the loss terms within 1% (measured: 0.04%)."""
    settings = PPOSettings(entropy_coef=0.05)
    policy, batch = random_minibatch(4000, 3, compute_dtype="bfloat16")
    exact = SharedPolicy(OBS_DIM, PolicyConfig(hidden_sizes=(64, 32), compute_dtype="float32"))
    exact.load_state_dict(policy.state_dict())
    spec_terms, spec_grads = gradients(policy, batch, settings, "autograd")
    fused_terms, fused_grads = gradients(policy, batch, settings, "fused")
    exact_terms, exact_grads = gradients(exact, batch, settings, "autograd")
    for key in ("policy_loss", "value_loss", "entropy"):
        assert fused_terms[key] == pytest.approx(spec_terms[key], rel=1e-5), key
        assert spec_terms[key] == pytest.approx(exact_terms[key], rel=1e-2), key
    for name, grad in exact_grads.items():
        assert relative_error(fused_grads[name], spec_grads[name]) < 1e-4, name
        assert relative_error(spec_grads[name], grad) < 0.1, name


@pytest.mark.parametrize("proximal", [False, True])
def test_fused_and_autograd_updates_agree(proximal):
    """A whole update (3 epochs x 4 minibatches, advantage normalisation, clipping, Adam) by
    each implementation, float32: the same parameters and metrics to float rounding."""
    exact = PolicyConfig(compute_dtype="float32")
    runs = []
    for implementation in ("autograd", "fused"):
        learner = make_learner(seed=5, policy=exact, implementation=implementation)
        batch = rollout_batch(learner.policy, size=512, seed=6)
        if proximal:
            batch["logprobs"] = batch["logprobs"] - 0.2
        runs.append((learner.update(batch, proximal=proximal), list(learner.policy.parameters())))
    (spec, spec_params), (got, got_params) = runs
    assert sorted(got) == sorted(spec)
    for key, value in spec.items():
        assert got[key] == pytest.approx(value, rel=1e-4, abs=1e-6), key
    for a, b in zip(got_params, spec_params):
        torch.testing.assert_close(a, b, rtol=1e-4, atol=1e-6)


# ----------------------------------------------------------------------------- proximal (policy lag)


@pytest.mark.parametrize("implementation", ["autograd", "fused"])
def test_proximal_update_on_fresh_samples_is_the_plain_update(implementation):
    """proximal=True clips around the policy at the start of the update and weights samples by
    pi_start / pi_sampling: for samples of the current policy that weight is 1, the same update."""
    plain, prox = make_learner(seed=2, implementation=implementation), make_learner(seed=2, implementation=implementation)
    batch = rollout_batch(plain.policy, size=256, seed=5)
    batch["logprobs"] = plain.logprobs(batch["obs"], batch["actions"])
    expected = plain.update(batch)
    got = prox.update(batch, proximal=True)
    assert got.pop("behaviour_kl") == 0.0
    for key, value in expected.items():
        assert got[key] == pytest.approx(value, rel=1e-6, abs=1e-9), key
    for a, b in zip(plain.policy.parameters(), prox.policy.parameters()):
        torch.testing.assert_close(a, b, rtol=1e-6, atol=1e-8)


def test_proximal_weights_are_capped():
    """Sampling log-probs 3 nats below the current ones: weight e^3 is capped at
    MAX_BEHAVIOUR_WEIGHT = 2, the same update as sampling log-probs log 2 below."""
    from warp_het.rl.ppo import MAX_BEHAVIOUR_WEIGHT

    assert MAX_BEHAVIOUR_WEIGHT == 2.0
    runs = []
    for gap in (3.0, math.log(2.0)):
        learner = make_learner(seed=2)
        batch = rollout_batch(learner.policy, size=256, seed=5)
        batch["logprobs"] = learner.logprobs(batch["obs"], batch["actions"]) - gap
        metrics = learner.update(batch, proximal=True)
        assert metrics["behaviour_kl"] == pytest.approx(math.exp(gap) - 1 - gap, rel=1e-4)
        runs.append([p.detach().clone() for p in learner.policy.parameters()])
    for a, b in zip(*runs):
        torch.testing.assert_close(a, b, rtol=1e-4, atol=1e-6)
    baseline = make_learner(seed=2)
    batch = rollout_batch(baseline.policy, size=256, seed=5)
    batch["logprobs"] = baseline.logprobs(batch["obs"], batch["actions"])
    baseline.update(batch, proximal=True)
    moved = [float((p - q.detach()).abs().sum()) for p, q in zip(runs[0], baseline.policy.parameters())]
    assert max(moved) > 1e-4  # weight 2 is not weight 1


def test_logprobs_match_evaluate():
    learner = make_learner(seed=3)
    batch = rollout_batch(learner.policy, size=300, seed=2)
    expected, _, _ = learner.policy.evaluate(batch["obs"], batch["actions"])
    torch.testing.assert_close(learner.logprobs(batch["obs"], batch["actions"]), expected.detach())
