"""Shared actor-critic policy used by every robot (paper Table II network).

One network is shared by all heterogeneous agents: the agent's type is part of
its observation, never a separate set of weights.

    obs [B, obs_dim] -> Linear(256) -> ReLU -> (policy head Linear(3) -> logits [B, 3],
                                               value head  Linear(1) -> value  [B])

With the grid sensor the input is Table II's 8,010 floats, but observations arrive packed
(`warp_het.obs_layout.ObsLayout`: [B, 410] float32 words holding the vector part and one byte
per cell): `SharedPolicy(layout)` takes those rows, and its first layer runs on them directly
(`warp_het.rl.grid_input`, method `PolicyConfig.grid_layer`); the weights are the dense
network's, so a checkpoint loads in either form.

This module depends on torch only (the learner never imports warp).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn

from warp_het.cpus import torch_cpu_supports
from warp_het.rl import fused, grid_input
from warp_het.obs_layout import ObsLayout

_ACTIVATIONS: dict[str, type[nn.Module]] = {"relu": nn.ReLU, "tanh": nn.Tanh}


@dataclass(frozen=True)
class PolicyConfig:
    """Architecture of the shared policy network."""

    hidden_sizes: tuple[int, ...] = (256,)
    """Widths of the shared trunk's hidden layers (Table II: one layer of 256)."""
    activation: str = "relu"
    """Trunk nonlinearity, one of "relu" or "tanh"."""
    action_count: int = 3
    """Number of discrete actions (logits produced by the policy head)."""
    compute_dtype: str = "auto"
    """Dtype of the network's matrix products, one of "auto", "float32" or "bfloat16".

    Parameters, optimizer state, logits and values stay float32 either way; "bfloat16" runs
    the matmuls (forward and backward) in bfloat16 with float32 accumulation, like mixed-
    precision training on GPUs. "auto" picks bfloat16 where the CPU has bfloat16 matrix
    instructions (AMX or AVX512-BF16) and float32 elsewhere.
    """
    grid_layer: str = "auto"
    """How the first layer reads packed grid rows (unused for dense observations), one of
    "auto", "dense", "dense_by_tag" or "set_cells" (`warp_het.rl.grid_input`; all compute the
    same Linear). "auto" is the fastest measured for the CPU and compute dtype
    (`grid_input.auto_grid_layer`, by `python -m warp_het.bench grid-layer`): "dense_by_tag" in
    bfloat16 on a CPU with AMX, "set_cells" (a C++ kernel over the set cells, built once per
    machine, float32; falls back to "dense_by_tag" with a warning where it cannot be built)
    everywhere else."""

    def __post_init__(self) -> None:
        if not isinstance(self.hidden_sizes, tuple):
            raise ValueError(
                f"hidden_sizes must be a tuple of positive ints, got {self.hidden_sizes!r}"
            )
        for size in self.hidden_sizes:
            if isinstance(size, bool) or not isinstance(size, int) or size < 1:
                raise ValueError(
                    f"hidden_sizes must contain positive ints, got {self.hidden_sizes!r}"
                )
        if self.activation not in _ACTIVATIONS:
            raise ValueError(
                f"activation must be one of {sorted(_ACTIVATIONS)}, got {self.activation!r}"
            )
        if isinstance(self.action_count, bool) or not isinstance(self.action_count, int) or self.action_count < 2:
            raise ValueError(f"action_count must be an int >= 2, got {self.action_count!r}")
        if self.compute_dtype not in COMPUTE_DTYPES:
            raise ValueError(
                f"compute_dtype must be one of {list(COMPUTE_DTYPES)}, got {self.compute_dtype!r}"
            )
        grid_input.check_grid_layer(self.grid_layer)  # validates only: building a kernel waits for a policy

    def resolved_dtype(self) -> torch.dtype:
        """The torch dtype `compute_dtype` stands for on this machine."""
        if self.compute_dtype == "auto":
            return torch.bfloat16 if bfloat16_matmul_is_fast() else torch.float32
        return COMPUTE_DTYPES[self.compute_dtype]


COMPUTE_DTYPES = {"auto": None, "float32": torch.float32, "bfloat16": torch.bfloat16}


def bfloat16_matmul_is_fast() -> bool:
    """True where the CPU has bfloat16 matrix instructions (Intel AMX tiles or AVX512-BF16)."""
    return torch_cpu_supports("amx_tile", "avx512_bf16")


def sample_actions(logits: torch.Tensor, uniforms: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """The one action sampler (env runners through `SharedPolicy.act`, and the evaluation).

    Inverse CDF: row i takes the first action whose cumulative probability exceeds
    `uniforms[i]` (clamped to the last action against rounding). The random numbers come from
    the caller, so each keeps its own source: a runner's seeded torch.Generator (float32
    `torch.rand`), the evaluation's hash of (seed, arena, robot, step) (float64), which makes
    its numbers independent of how arenas are split among processes.

    Args:
        logits: [B, action_count] float32 logits.
        uniforms: [B] numbers in [0, 1); the probabilities are computed in their dtype.

    Returns:
        actions int64 [B], logprob [B] (logits' dtype) of those actions.
    """
    log_probs = torch.log_softmax(logits.to(uniforms.dtype), dim=-1)
    cdf = log_probs.exp().cumsum_(-1)
    actions = (cdf < uniforms.unsqueeze(-1)).sum(-1).clamp_(max=logits.shape[-1] - 1)
    logprob = log_probs.gather(-1, actions.unsqueeze(-1)).squeeze(-1)
    return actions, logprob.to(logits.dtype)


def _orthogonal(layer: nn.Linear, gain: float) -> nn.Linear:
    """Orthogonal weight init with `gain`, zero bias (CleanRL `layer_init`)."""
    nn.init.orthogonal_(layer.weight, gain)
    nn.init.zeros_(layer.bias)
    return layer


class SharedPolicy(nn.Module):
    """Actor-critic with a shared trunk, a categorical policy head and a value head.

    Attributes:
        obs_dim: length of one observation vector (the dense input: 8,010 with the grid).
        layout: the `ObsLayout` of the rows it takes (`ObsLayout.dense(obs_dim)` for an int).
        obs_width: float32 words per input row, `layout.width` (== obs_dim unless packed).
        grid_layer: the method of the first layer on packed rows (None for dense rows).
        config: the `PolicyConfig` the network was built from.
        trunk: `nn.Sequential` of Linear/activation pairs (parameter names
            `trunk.0.weight`, `trunk.2.weight`, ...).
        policy_head: Linear(last hidden -> action_count), init gain 0.01.
        value_head: Linear(last hidden -> 1), init gain 1.0.
    """

    def __init__(self, obs: int | ObsLayout, config: PolicyConfig = PolicyConfig()) -> None:
        super().__init__()
        if not isinstance(obs, ObsLayout):
            if isinstance(obs, bool) or not isinstance(obs, int) or obs < 1:
                raise ValueError(f"obs_dim must be a positive int, got {obs!r}")
            obs = ObsLayout.dense(obs)
        if obs.dim < 1:
            raise ValueError(f"obs_dim must be a positive int, got {obs.dim!r}")
        self.layout = obs
        self.obs_dim = obs.dim
        self.obs_width = obs.width
        self.config = config
        self.compute_dtype = config.resolved_dtype()
        # resolved here (and "set_cells" built) in the process that makes the first policy, so the
        # runner processes started after it load the built kernel
        self.grid_layer = (grid_input.resolve_grid_layer(config.grid_layer, self.compute_dtype) if obs.packed
                           else None)
        layers: list[nn.Module] = []
        width = self.obs_dim
        for size in config.hidden_sizes:
            layers.append(_orthogonal(nn.Linear(width, size), math.sqrt(2.0)))
            layers.append(_ACTIVATIONS[config.activation]())
            width = size
        self.trunk = nn.Sequential(*layers)
        self.policy_head = _orthogonal(nn.Linear(width, config.action_count), 0.01)
        self.value_head = _orthogonal(nn.Linear(width, 1), 1.0)

    def forward(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """obs [B, obs_width] -> (logits [B, action_count], value [B]), through `heads`."""
        out = self.heads(obs)
        count = self.config.action_count
        return out[:, :count], out[:, count]

    def heads(self, obs: torch.Tensor) -> torch.Tensor:
        """obs [B, obs_width] -> [B, action_count + 1]: the logits, then the value (one tensor).

        The specification: plain autograd ops in every grad mode (the PPO loss of
        `implementation="autograd"` differentiates it). Matmuls in `compute_dtype`, logits and
        value in float32 (float32 head bias). Packed rows (float32 words, only ever copied) enter
        through `first_layer`, the Linear on their dense form. Sampling and evaluation call
        `heads_inference` instead, the same function by the fused network.
        """
        self._check_obs(obs)
        dtype = self.compute_dtype
        x, layers = obs, list(self.trunk)
        if self.layout.packed:
            x, layers = self.first_layer(obs), layers[2:]
        for layer in layers:
            if isinstance(layer, nn.Linear):
                x = F.linear(x.to(dtype), layer.weight.to(dtype), layer.bias.to(dtype))
            else:
                x = layer(x)
        head_weight = torch.cat([self.policy_head.weight, self.value_head.weight])
        head_bias = torch.cat([self.policy_head.bias, self.value_head.bias])
        return F.linear(x, head_weight.to(dtype)).float() + head_bias

    @torch.no_grad()
    def heads_inference(self, obs: torch.Tensor) -> torch.Tensor:
        """`heads(obs)` without gradients, by `fused.mlp_heads` (the bfloat16 ReLU fused into
        its matmul), for the no-grad passes: `act`, the runners' values, the evaluation. Equal
        to `heads` to float32 rounding (tests/test_policy.py)."""
        self._check_obs(obs)
        return fused.mlp_heads(self, obs)

    def _check_obs(self, obs: torch.Tensor) -> None:
        if obs.ndim != 2 or obs.shape[1] != self.obs_width:
            raise ValueError(
                f"obs must have shape [B, {self.obs_width}], got {list(obs.shape)}"
            )

    def first_layer(self, rows: torch.Tensor) -> torch.Tensor:
        """activation(Linear trunk.0) of packed rows [B, obs_width], [B, hidden] in
        `compute_dtype`: `grid_input.grid_linear` by `grid_layer`."""
        layer = self.trunk[0]
        z = grid_input.grid_linear(rows, self.layout, layer.weight, layer.bias, self.grid_layer, self.compute_dtype)
        return self.trunk[1](z.to(self.compute_dtype))

    @torch.no_grad()
    def act(
        self, obs: torch.Tensor, generator: torch.Generator | None = None
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Sample actions for a batch of observations (what an env runner does every step).

        Args:
            obs: [B, obs_width] float observations (stored rows, see `layout`).
            generator: optional torch.Generator (on obs' device) drawing the float32 uniforms
                of `sample_actions`; the global RNG is used when None.

        Returns:
            actions int64 [B], logprob [B] of those actions, value [B].
        """
        heads = self.heads_inference(obs)
        uniforms = torch.rand(obs.shape[0], generator=generator, device=obs.device)
        actions, logprob = sample_actions(heads[:, :-1], uniforms)
        return actions, logprob, heads[:, -1]

    def evaluate(
        self, obs: torch.Tensor, actions: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Score given actions (with gradients) for the PPO loss.

        Args:
            obs: [B, obs_width] float observations (stored rows).
            actions: [B] integer actions in [0, action_count).

        Returns:
            logprob [B] of `actions`, entropy [B] of the policy, value [B].
        """
        logits, value = self(obs)
        log_probs = torch.log_softmax(logits, dim=-1)
        logprob = log_probs.gather(-1, actions.long().unsqueeze(-1)).squeeze(-1)
        entropy = -(log_probs.exp() * log_probs).sum(-1)
        return logprob, entropy, value
