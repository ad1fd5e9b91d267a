"""Tests for warp_het.rl.policy (Table II shapes, init, sampling and scoring) and the fused
network of warp_het.rl.fused against it."""

import math

import pytest
import torch

from warp_het.rl import fused
from warp_het.rl.policy import PolicyConfig, SharedPolicy, sample_actions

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


def previous_runner_sampler(logits, generator):
    """`EnvRunner._act`'s sampling before the one sampler (float32 inverse CDF, torch.rand)."""
    log_probs = torch.log_softmax(logits, dim=-1)
    cdf = log_probs.exp().cumsum_(-1)
    draw = torch.rand(logits.shape[0], 1, generator=generator)
    actions = (cdf < draw).sum(-1).clamp_(max=logits.shape[-1] - 1)
    return actions, log_probs.gather(-1, actions.unsqueeze(-1)).squeeze(-1)


def previous_evaluation_sampler(logits, uniforms):
    """`evaluation.sample_actions` before the one sampler (float64 softmax inverse CDF)."""
    cdf = torch.softmax(logits.double(), dim=-1).cumsum_(-1)
    return (cdf < uniforms.unsqueeze(-1)).sum(-1).clamp_(max=logits.shape[-1] - 1)


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_sample_actions_follows_the_probabilities(dtype):
    """Frequencies within 4 sigma of p = .1 .2 .7 for both uniform dtypes; the logprob is
    log p of the drawn action (in the logits' dtype); extreme uniforms stay in range."""
    probs = torch.tensor([0.1, 0.2, 0.7])
    rows = 200_000
    logits = probs.log().repeat(rows, 1) + 3.0  # a shift changes nothing
    uniforms = torch.rand(rows, generator=torch.Generator().manual_seed(4), dtype=dtype)
    actions, logprob = sample_actions(logits, uniforms)
    assert actions.dtype == torch.int64 and logprob.dtype == torch.float32
    freq = torch.bincount(actions, minlength=3).double() / rows
    sigma = (probs.double() * (1 - probs.double()) / rows).sqrt()
    assert bool(((freq - probs.double()).abs() < 4 * sigma).all()), freq
    torch.testing.assert_close(logprob, probs.log()[actions], rtol=0, atol=1e-6)
    edges = torch.tensor([0.0, 0.1 - 1e-6, 0.1 + 1e-6, 0.3 + 1e-6, torch.finfo(dtype).eps / 2 + 0.5,
                          1.0 - torch.finfo(dtype).eps / 2], dtype=dtype)
    assert sample_actions(logits[:6], edges)[0].tolist() == [0, 0, 1, 2, 2, 2]


def test_sample_actions_is_the_previous_runner_and_evaluation_sampling():
    """Bit for bit the runners' former float32 sampling (same generator draws, same
    logprobs) and the evaluation's former float64 draws (its cdf was softmax, now
    exp(log_softmax): a few ulps apart; 10^8 measured draws, none differed)."""
    gen = torch.Generator().manual_seed(9)
    for scale in (0.01, 1.0, 30.0):
        logits = torch.randn(100_000, 3, generator=gen) * scale
        expected_actions, expected_logprob = previous_runner_sampler(logits, torch.Generator().manual_seed(2))
        actions, logprob = sample_actions(logits, torch.rand(100_000, generator=torch.Generator().manual_seed(2)))
        assert torch.equal(actions, expected_actions) and torch.equal(logprob, expected_logprob)
        uniforms = torch.rand(100_000, generator=gen, dtype=torch.float64)
        assert torch.equal(sample_actions(logits, uniforms)[0], previous_evaluation_sampler(logits, uniforms))


@pytest.mark.parametrize("dtype", ["float32", "bfloat16"])
def test_act_is_the_one_sampler_on_heads_inference(dtype):
    """`act` = `heads_inference`, float32 uniforms from the generator, `sample_actions`:
    bit for bit, and bit for bit the runners' former `_act`."""
    policy = make_policy(hidden_sizes=(64, 32), compute_dtype=dtype)
    with torch.no_grad():
        policy.policy_head.weight.normal_(0, 0.3)
    obs = torch.randn(4096, OBS_DIM, generator=torch.Generator().manual_seed(1))
    actions, logprob, value = policy.act(obs, generator=torch.Generator().manual_seed(3))
    heads = policy.heads_inference(obs)
    expected, expected_logprob = sample_actions(heads[:, :3], torch.rand(4096, generator=torch.Generator().manual_seed(3)))
    assert torch.equal(actions, expected) and torch.equal(logprob, expected_logprob)
    assert torch.equal(value, heads[:, 3])
    with torch.inference_mode():  # what the runner ran: the no-grad forward, then its own draw
        old_actions, old_logprob = previous_runner_sampler(fused.mlp_heads(policy, obs)[:, :3],
                                                           torch.Generator().manual_seed(3))
    assert torch.equal(actions, old_actions) and torch.equal(logprob, old_logprob)


@pytest.mark.parametrize("dtype", ["float32", "bfloat16"])
def test_heads_paths_do_not_depend_on_grad_mode(dtype):
    """Each path is the one its caller chose, in any grad mode: `heads` is the autograd network
    with gradients and without (bit for bit), `heads_inference` the fused one (bit for bit, never
    a graph); the two agree to float32 rounding (in bfloat16 up to a rounding flip)."""
    policy = make_policy(hidden_sizes=(64, 32), compute_dtype=dtype)
    with torch.no_grad():
        policy.policy_head.weight.normal_(0, 0.3)
    obs = torch.rand(1000, OBS_DIM, generator=torch.Generator().manual_seed(8))
    with_grad = policy.heads(obs)
    assert with_grad.requires_grad
    with torch.no_grad():
        without_grad = policy.heads(obs)
        inference_no_grad = policy.heads_inference(obs)
    with torch.inference_mode():
        inference_mode = policy.heads_inference(obs)
    inference = policy.heads_inference(obs)
    assert not inference.requires_grad
    assert torch.equal(with_grad.detach(), without_grad)
    assert torch.equal(inference, inference_no_grad) and torch.equal(inference, inference_mode)
    assert torch.equal(inference, fused.mlp_heads(policy, obs).detach())
    if dtype == "float32":
        torch.testing.assert_close(inference, without_grad, rtol=1e-5, atol=1e-6)
    else:
        assert float((inference - without_grad).norm() / without_grad.norm()) < 1e-2
    logits, value = policy(obs)  # forward is `heads`
    assert torch.equal(torch.cat([logits, value[:, None]], 1).detach(), without_grad)
    with pytest.raises(ValueError, match=r"obs must have shape \[B, 10\], got \[4, 9\]"):
        policy.heads_inference(torch.zeros(4, 9))


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"activation": "gelu"}, r"activation must be one of \['relu', 'tanh'\], got 'gelu'"),
        ({"hidden_sizes": (256, 0)}, r"hidden_sizes must contain positive ints, got \(256, 0\)"),
        ({"hidden_sizes": [256]}, r"hidden_sizes must be a tuple"),
        ({"action_count": 1}, r"action_count must be an int >= 2, got 1"),
        ({"compute_dtype": "float16"},
         r"compute_dtype must be one of \['auto', 'float32', 'bfloat16'\], got 'float16'"),
    ],
)
def test_bad_config_raises(kwargs, message):
    with pytest.raises(ValueError, match=message):
        PolicyConfig(**kwargs)


def test_bad_obs_dim_raises():
    with pytest.raises(ValueError, match="obs_dim must be a positive int, got 0"):
        SharedPolicy(0)


def reference_heads(policy: SharedPolicy, obs: torch.Tensor) -> torch.Tensor:
    """The network in float64 autograd ops: trunk, then [logits, value]."""
    x = obs.double()
    for layer in policy.trunk:
        if isinstance(layer, torch.nn.Linear):
            x = x @ layer.weight.double().T + layer.bias.double()
        else:
            x = x.relu() if isinstance(layer, torch.nn.ReLU) else x.tanh()
    head_w = torch.cat([policy.policy_head.weight, policy.value_head.weight]).double()
    head_b = torch.cat([policy.policy_head.bias, policy.value_head.bias]).double()
    return x @ head_w.T + head_b


@pytest.mark.parametrize("hidden, activation", [((256,), "relu"), ((64, 32), "tanh"), ((64, 32), "relu")])
# bfloat16: besides operand rounding, pre-activations near 0 may flip sign (measured up to 5%
# for the first layer of a 2-layer ReLU trunk, 3.4% for Table II's network).
@pytest.mark.parametrize("dtype, tol", [("float32", 1e-5), ("bfloat16", 0.1)])
@pytest.mark.parametrize("network", ["autograd", "fused"])
def test_network_forward_and_backward_match_float64_autograd(hidden, activation, dtype, tol, network):
    """`SharedPolicy.heads` (autograd) and `fused.mlp_heads` (hand-written backward) against
    autograd in float64: to float32 rounding in float32, and within bfloat16's ~0.4% rounding
    per operand in bfloat16."""
    policy = make_policy(hidden_sizes=hidden, activation=activation, compute_dtype=dtype)
    with torch.no_grad():  # heads large enough that every term of the gradient matters
        policy.policy_head.weight.normal_(0, 0.3)
        for name, param in policy.named_parameters():
            if name.endswith("bias"):
                param.normal_(0, 0.1)
    gen = torch.Generator().manual_seed(5)
    obs = torch.rand(512, OBS_DIM, generator=gen)
    grad_out = torch.randn(512, 4, generator=gen)
    out = policy.heads(obs) if network == "autograd" else fused.mlp_heads(policy, obs)
    assert out.dtype == torch.float32
    out.backward(grad_out)
    ref_policy = make_policy(hidden_sizes=hidden, activation=activation, compute_dtype="float32")
    ref_policy.load_state_dict(policy.state_dict())
    params = dict(ref_policy.named_parameters())
    ref = reference_heads(ref_policy, obs)
    ref.backward(grad_out.double())

    def rel(a, b):
        a, b = a.detach().double(), b.detach().double()
        return float((a - b).norm() / b.norm())

    assert rel(out, ref) < tol / 10
    for name, param in policy.named_parameters():
        assert param.grad.dtype == torch.float32, name
        assert rel(param.grad, params[name].grad) < tol, name


@pytest.mark.parametrize("dtype", ["float32", "bfloat16"])
def test_fused_network_is_the_autograd_network(dtype):
    """fused.mlp_heads (also `heads_inference`, what sampling and evaluation run) against
    the autograd network of the same dtype: the same outputs and gradients to float32 rounding
    (the matmul operands are rounded alike in bfloat16)."""
    policy = make_policy(hidden_sizes=(64, 32), compute_dtype=dtype)
    with torch.no_grad():
        policy.policy_head.weight.normal_(0, 0.3)
    gen = torch.Generator().manual_seed(8)
    obs = torch.rand(1000, OBS_DIM, generator=gen)
    grad_out = torch.randn(1000, 4, generator=gen)
    outputs, grads = [], []
    for heads in (policy.heads, lambda x: fused.mlp_heads(policy, x)):
        policy.zero_grad(set_to_none=True)
        out = heads(obs)
        out.backward(grad_out)
        outputs.append(out.detach())
        grads.append([p.grad.clone() for p in policy.parameters()])
    inference = policy.heads_inference(obs)
    torch.testing.assert_close(outputs[1], outputs[0], rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(inference, outputs[1], rtol=0, atol=0)
    for got, expected in zip(grads[1], grads[0]):
        torch.testing.assert_close(got, expected, rtol=1e-4, atol=1e-6)


def test_auto_dtype_is_bfloat16_only_with_bfloat16_matrix_instructions():
    from warp_het.rl.policy import bfloat16_matmul_is_fast

    expected = torch.bfloat16 if bfloat16_matmul_is_fast() else torch.float32
    assert PolicyConfig().resolved_dtype() == expected
    assert make_policy().compute_dtype == expected
    assert PolicyConfig(compute_dtype="float32").resolved_dtype() == torch.float32
    assert PolicyConfig(compute_dtype="bfloat16").resolved_dtype() == torch.bfloat16


def test_bfloat16_policy_stays_close_to_float32():
    """The same weights in both dtypes: logits within 3% of their spread, the logprobs of
    sampled actions within 0.02 nats (so PPO's first ratio is within ~2% of 1) and values
    within 2% (measured here: 1.6%, 0.003 nats, 0.7%)."""
    fast = make_policy(compute_dtype="bfloat16")
    exact = make_policy(compute_dtype="float32")
    with torch.no_grad():
        fast.policy_head.weight.normal_(0, 0.1)
    exact.load_state_dict(fast.state_dict())
    obs = torch.rand(4096, OBS_DIM, generator=torch.Generator().manual_seed(2))
    actions = torch.randint(0, 3, (4096,), generator=torch.Generator().manual_seed(3))
    with torch.no_grad():
        logits_fast, value_fast = fast(obs)
        logits_exact, value_exact = exact(obs)
        lp_fast, _, _ = fast.evaluate(obs, actions)
        lp_exact, _, _ = exact.evaluate(obs, actions)
    assert float((logits_fast - logits_exact).abs().max()) < 0.03 * float(logits_exact.std())
    assert float((lp_fast - lp_exact).abs().max()) < 0.02
    assert float((value_fast - value_exact).abs().max()) < 0.02 * float(value_exact.abs().max())
