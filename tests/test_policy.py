"""Tests for warp_het.policy: Table II shapes, init, sampling and scoring."""

import math

import pytest
import torch

from warp_het.policy import PolicyConfig, SharedPolicy

OBS_DIM = 10


def make_policy(seed: int = 0, **config) -> SharedPolicy:
    torch.manual_seed(seed)
    return SharedPolicy(OBS_DIM, PolicyConfig(**config))


def test_table_ii_layer_sizes():
    policy = make_policy()
    shapes = {name: list(p.shape) for name, p in policy.named_parameters()}
    assert shapes == {
        "trunk.0.weight": [256, OBS_DIM],
        "trunk.0.bias": [256],
        "policy_head.weight": [3, 256],
        "policy_head.bias": [3],
        "value_head.weight": [1, 256],
        "value_head.bias": [1],
    }
    assert isinstance(policy.trunk[1], torch.nn.ReLU)
    assert policy.obs_dim == OBS_DIM
    assert policy.config == PolicyConfig()


def test_forward_shapes_and_dtype():
    policy = make_policy()
    logits, value = policy(torch.randn(7, OBS_DIM))
    assert logits.shape == (7, 3) and value.shape == (7,)
    assert logits.dtype == value.dtype == torch.float32


def test_forward_rejects_wrong_obs_dim():
    with pytest.raises(ValueError, match=r"obs must have shape \[B, 10\], got \[4, 9\]"):
        make_policy()(torch.zeros(4, 9))


def test_orthogonal_init_gains_and_zero_bias():
    policy = make_policy()
    w = policy.trunk[0].weight.detach().double()  # [256, 10]: orthonormal columns * sqrt(2)
    torch.testing.assert_close(w.T @ w, 2.0 * torch.eye(OBS_DIM, dtype=torch.float64), atol=1e-5, rtol=0)
    head = policy.policy_head.weight.detach().double()  # [3, 256]: orthonormal rows * 0.01
    torch.testing.assert_close(head @ head.T, 1e-4 * torch.eye(3, dtype=torch.float64), atol=1e-9, rtol=0)
    assert float(head.abs().max()) < 0.01
    assert float(policy.value_head.weight.detach().norm()) == pytest.approx(1.0, abs=1e-5)
    for name, param in policy.named_parameters():
        if name.endswith("bias"):
            assert torch.count_nonzero(param) == 0, name


def test_initial_policy_is_near_uniform():
    policy = make_policy()
    with torch.no_grad():
        logits, _ = policy(torch.randn(64, OBS_DIM))
    probs = logits.softmax(-1)
    assert float((probs - 1 / 3).abs().max()) < 0.02


def test_deeper_tanh_trunk():
    policy = make_policy(hidden_sizes=(64, 32), activation="tanh")
    assert [type(m).__name__ for m in policy.trunk] == ["Linear", "Tanh", "Linear", "Tanh"]
    assert policy.policy_head.in_features == 32
    logits, value = policy(torch.randn(5, OBS_DIM))
    assert logits.shape == (5, 3) and value.shape == (5,)


def test_evaluate_matches_torch_categorical():
    policy = make_policy()
    with torch.no_grad():  # sharpen the distribution so the check is not trivial
        policy.policy_head.weight.mul_(300.0)
    obs = torch.randn(32, OBS_DIM)
    actions = torch.randint(0, 3, (32,))
    logprob, entropy, value = policy.evaluate(obs, actions)
    logits, expected_value = policy(obs)
    dist = torch.distributions.Categorical(logits=logits)
    torch.testing.assert_close(logprob, dist.log_prob(actions))
    torch.testing.assert_close(entropy, dist.entropy())
    torch.testing.assert_close(value, expected_value)
    assert entropy.min().item() < 0.9 * math.log(3)  # really non-uniform
    assert logprob.requires_grad


def test_act_is_reproducible_with_generator():
    policy = make_policy()
    obs = torch.randn(256, OBS_DIM)
    first = policy.act(obs, generator=torch.Generator().manual_seed(5))
    second = policy.act(obs, generator=torch.Generator().manual_seed(5))
    other = policy.act(obs, generator=torch.Generator().manual_seed(6))
    for a, b in zip(first, second):
        assert torch.equal(a, b)
    assert not torch.equal(first[0], other[0])
    actions, logprob, value = first
    assert actions.dtype == torch.int64 and actions.shape == (256,)
    assert not logprob.requires_grad and not value.requires_grad
    expected_logprob, _, expected_value = policy.evaluate(obs, actions)
    torch.testing.assert_close(logprob, expected_logprob.detach())
    torch.testing.assert_close(value, expected_value.detach())


def test_act_samples_follow_the_probabilities():
    policy = make_policy()
    with torch.no_grad():
        policy.policy_head.weight.zero_()
        policy.policy_head.bias.copy_(torch.tensor([0.0, math.log(2.0), math.log(7.0)]))  # p = .1 .2 .7
    actions, logprob, _ = policy.act(torch.randn(20000, OBS_DIM), generator=torch.Generator().manual_seed(0))
    freq = torch.bincount(actions, minlength=3).double() / actions.numel()
    torch.testing.assert_close(freq, torch.tensor([0.1, 0.2, 0.7], dtype=torch.float64), atol=0.01, rtol=0)
    torch.testing.assert_close(logprob[actions == 2], torch.full_like(logprob[actions == 2], math.log(0.7)))


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"activation": "gelu"}, r"activation must be one of \['relu', 'tanh'\], got 'gelu'"),
        ({"hidden_sizes": (256, 0)}, r"hidden_sizes must contain positive ints, got \(256, 0\)"),
        ({"hidden_sizes": [256]}, r"hidden_sizes must be a tuple"),
        ({"action_count": 1}, r"action_count must be an int >= 2, got 1"),
    ],
)
def test_bad_config_raises(kwargs, message):
    with pytest.raises(ValueError, match=message):
        PolicyConfig(**kwargs)


def test_bad_obs_dim_raises():
    with pytest.raises(ValueError, match="obs_dim must be a positive int, got 0"):
        SharedPolicy(0)
