"""The fast PPO gradient: the network and the loss of `warp_het.rl.ppo` with hand-written backward passes.

`ppo.ppo_loss` and `SharedPolicy.heads` are the specification; this module computes the same
loss and gradient (tests/test_ppo.py checks it on random batches) in fewer, larger tensor ops,
because on CPU autograd's per-op graph costs about as much as the arithmetic of this small
network. `PPOSettings(implementation="fused")` selects it.

- `mlp_heads`: trunk + both heads as one autograd Function, matmuls in the policy's compute
  dtype (bfloat16 where the CPU has bfloat16 matrix instructions), float32 result; its backward
  skips the observations' gradient. `SharedPolicy.heads_inference` is this function without
  gradients (sampling, evaluation); `SharedPolicy.heads` stays the autograd specification.
  On packed grid rows the first layer is `SharedPolicy.first_layer` (`warp_het.rl.grid_input`,
  its own autograd Function) and the Function runs the layers above it, passing the gradient
  down to it.
- `ppo_loss_grad`: the loss of the heads' output and its gradient in a dozen fused ops.
- `backward_minibatch`: both, over a minibatch in row chunks that keep activations in cache.

Pure torch (never imports warp).
"""

from __future__ import annotations

import math

import torch

# Rows per forward/backward pass inside a minibatch: [rows, hidden] activations then fit in a
# core's L2 cache, which makes large minibatches several times faster on CPU.
CHUNK_ROWS = 4096

_TERMS = ("policy_loss", "value_loss", "entropy", "approx_kl", "clip_fraction")
_mkldnn_linear_relu = [True]


def _linear_activation(x: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor, activation: str) -> torch.Tensor:
    """activation(x @ weight.T + bias). In bfloat16 the ReLU runs inside oneDNN's matmul (the op
    torch.compile emits on CPU), saving a pass over the output; plain addmm + activation where
    that op is missing."""
    if activation == "relu" and x.dtype == torch.bfloat16 and _mkldnn_linear_relu[0]:
        try:
            return torch.ops.mkldnn._linear_pointwise(x, weight, bias, "relu", [], "")
        except (AttributeError, RuntimeError, NotImplementedError):
            _mkldnn_linear_relu[0] = False
    out = torch.addmm(bias, x, weight.t())
    return out.relu_() if activation == "relu" else out.tanh_()


class _FusedMLP(torch.autograd.Function):
    """trunk (Linear + activation per hidden layer), then both heads as one matmul.

    The function of `SharedPolicy.heads`, with a hand-written backward: fewer passes over the
    [B, hidden] activations than autograd's graph, and no gradient for the observations
    unless they require one.
    """

    @staticmethod
    def forward(ctx, obs, activation, dtype, head_weight, head_bias, *params):
        # Matmuls in `dtype` (float32 or bfloat16, float32 accumulation); float32 result.
        cast = (lambda t: t) if dtype == torch.float32 else (lambda t: t.to(dtype))
        inputs, x = [], cast(obs)
        weights = [cast(w) for w in params[0::2]]
        for i, weight in enumerate(weights):
            inputs.append(x)
            x = _linear_activation(x, weight, cast(params[2 * i + 1]), activation)
        head = cast(head_weight)
        ctx.activation = activation
        ctx.obs_dtype = obs.dtype
        ctx.save_for_backward(head, x, *inputs, *weights)
        if dtype == torch.float32:
            return torch.addmm(head_bias, x, head.t())
        return x.mm(head.t()).float().add_(head_bias)  # float32 bias: logits keep its precision

    @staticmethod
    def backward(ctx, grad_out):
        head_weight, hidden, *rest = ctx.saved_tensors
        layers = len(rest) // 2
        inputs, weights = rest[:layers], rest[layers:]
        grad_head_bias = grad_out.sum(0)
        grad_out = grad_out.contiguous().to(hidden.dtype)
        grad_head_weight = grad_out.t().mm(hidden).float()
        grad_x = grad_out.mm(head_weight)
        grads = [None] * (2 * layers)
        grad_obs = grad_x.to(ctx.obs_dtype) if layers == 0 and ctx.needs_input_grad[0] else None
        for i in reversed(range(layers)):
            out = hidden if i == layers - 1 else inputs[i + 1]
            if ctx.activation == "relu":
                grad_z = torch.ops.aten.threshold_backward(grad_x, out, 0.0)
            else:
                grad_z = grad_x * (1.0 - out * out)
            grads[2 * i] = grad_z.t().mm(inputs[i]).float()
            grads[2 * i + 1] = grad_z.sum(0).float()  # sum(dtype=float32) would copy grad_z first
            if i > 0 or ctx.needs_input_grad[0]:
                grad_x = grad_z.mm(weights[i])
                if i == 0:
                    grad_obs = grad_x.to(ctx.obs_dtype)
        return (grad_obs, None, None, grad_head_weight, grad_head_bias, *grads)


def mlp_heads(policy, obs: torch.Tensor) -> torch.Tensor:
    """`policy.heads(obs)` ([B, action_count + 1]: logits, then value) through `_FusedMLP`."""
    params = [p for layer in policy.trunk if isinstance(layer, torch.nn.Linear) for p in (layer.weight, layer.bias)]
    if policy.layout.packed:  # packed grid rows: the first layer reads them, the Function does the rest
        obs, params = policy.first_layer(obs), params[2:]
    head_weight = torch.cat([policy.policy_head.weight, policy.value_head.weight])
    head_bias = torch.cat([policy.policy_head.bias, policy.value_head.bias])
    return _FusedMLP.apply(obs, policy.config.activation, policy.compute_dtype, head_weight, head_bias, *params)


@torch.no_grad()
def ppo_loss_grad(
    heads: torch.Tensor,
    actions: torch.Tensor,
    old_logprob: torch.Tensor,
    advantages: torch.Tensor,
    old_value: torch.Tensor,
    returns: torch.Tensor,
    settings,
) -> tuple[torch.Tensor, dict[str, float]]:
    """`ppo.ppo_loss` as a function of the heads' output [n, A + 1], and its gradient by hand.

    Returns (d loss / d heads [n, A + 1], terms): terms holds loss, policy_loss, value_loss,
    entropy, approx_kl and clip_fraction as floats, as `ppo.ppo_loss` does.
    """
    s = settings
    count = heads.shape[0]
    logits = heads[:, :-1]
    value = heads[:, -1]
    log_probs = torch.log_softmax(logits, dim=-1)
    probs = log_probs.exp()
    index = actions.long().unsqueeze(-1)
    logprob = log_probs.gather(-1, index).squeeze(-1)
    entropy = -(probs * log_probs).sum(-1)
    log_ratio = logprob - old_logprob
    ratio = log_ratio.exp()
    clipped_ratio = ratio.clamp(1.0 - s.clip, 1.0 + s.clip)
    unclipped, clipped = -advantages * ratio, -advantages * clipped_ratio
    # d max(u, c) / d logprob: -A r where the unclipped term is the max or the ratio is inside
    # the clip range (then both terms are equal and move together), 0 where clipping wins.
    active = (unclipped >= clipped) | (ratio == clipped_ratio)
    g_logprob = torch.where(active, unclipped, 0.0) / count
    # d logprob / d logits = onehot(a) - p;  d entropy / d logits = -p (log p + H).
    grad = probs * (s.entropy_coef / count * (log_probs + entropy.unsqueeze(-1)) - g_logprob.unsqueeze(-1))
    grad.scatter_add_(-1, index, g_logprob.unsqueeze(-1))
    error = value - returns
    if s.clip_value_loss:
        value_clipped = old_value + (value - old_value).clamp(-s.clip, s.clip)
        error_clipped = value_clipped - returns
        use_clipped = error_clipped.square() > error.square()
        inside = (value - old_value).abs() < s.clip
        v_loss = 0.5 * torch.maximum(error.square(), error_clipped.square()).mean()
        g_value = torch.where(use_clipped, torch.where(inside, error_clipped, 0.0), error)
    else:
        v_loss = 0.5 * error.square().mean()
        g_value = error
    grad_heads = torch.cat([grad, (s.value_coef / count * g_value).unsqueeze(-1)], dim=-1)
    pg_loss = torch.maximum(unclipped, clipped).mean()
    terms = {
        "policy_loss": pg_loss.item(),
        "value_loss": v_loss.item(),
        "entropy": entropy.mean().item(),
        "approx_kl": float(((ratio - 1.0) - log_ratio).mean()),
        "clip_fraction": float(((ratio - 1.0).abs() > s.clip).float().mean()),
    }
    terms["loss"] = terms["policy_loss"] - s.entropy_coef * terms["entropy"] + s.value_coef * terms["value_loss"]
    return grad_heads, terms


def backward_minibatch(
    policy,
    batch: dict[str, torch.Tensor],
    rows: torch.Tensor,
    advantages: torch.Tensor,
    settings,
    where: str = "",
) -> dict[str, float]:
    """Adds to the parameters' `.grad` the gradient of the mean PPO loss over batch rows `rows`
    (int64 indices; `advantages` [len(rows)] already normalised) and returns its terms, as
    `ppo.ppo_loss(...)` then `loss.backward()` would.

    Works in chunks of at most CHUNK_ROWS rows (the same gradient up to float summation order).
    Raises FloatingPointError (naming `where`) before any backward of a non-finite loss.
    """
    parts = dict.fromkeys(_TERMS, 0.0)
    count = rows.numel()
    chunks = -(-count // CHUNK_ROWS)
    chunk_rows = -(-count // chunks)  # even chunks: 6144 -> 2 x 3072, not 4096 + 2048
    for lo in range(0, count, chunk_rows):
        hi = min(lo + chunk_rows, count)
        weight = (hi - lo) / count
        chunk = rows[lo:hi]

        def take(key):
            return batch[key].index_select(0, chunk)  # much faster than batch[key][chunk]

        heads = mlp_heads(policy, take("obs"))
        grad, terms = ppo_loss_grad(heads, take("actions"), take("logprobs"), advantages[lo:hi], take("values"),
                                    take("returns"), settings)
        for name in ("loss", "policy_loss", "value_loss", "entropy"):
            if not math.isfinite(terms[name]):
                raise FloatingPointError(f"non-finite {name} ({terms[name]}) {where}")
        heads.backward(grad.mul_(weight))
        for key in parts:
            parts[key] += weight * terms[key]
    return parts
