"""PPO for the shared policy as plain autograd code, CleanRL-shaped: this module is the specification.

    advantages, returns = compute_gae(...)        # reversed loop over the [T, B] rollout
    for epoch in range(epochs):                   # Learner.update, on the flattened batch
        for minibatch in shuffled(batch):
            normalise its advantages              # (times pi_start / pi_sampling if proximal)
            loss = ppo_loss(...)                  # clipped surrogate - entropy bonus + value loss
            loss.backward(); clip the gradient norm; Adam step

`PPOSettings(implementation="fused")` computes the same gradient with the hand-written
backward passes of `warp_het.rl.fused` (tested against `ppo_loss`). Pure torch: this module
never imports warp. The caller flattens `[T, B]` rollouts to `[N = T * B]` before the update.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass

import torch
from torch import nn

from warp_het.rl import fused
from warp_het.rl.batch import ROLLOUT_KEYS, check_batch
from warp_het.rl.policy import SharedPolicy
from warp_het.validation import check_int


IMPLEMENTATIONS = ("autograd", "fused")


@dataclass(frozen=True)
class PPOSettings:
    """Hyper-parameters of the PPO update."""

    lr: float = 3e-4
    """Adam learning rate, > 0."""
    gamma: float = 0.99
    """Discount factor, in [0, 1]."""
    gae_lambda: float = 0.95
    """GAE lambda, in [0, 1]."""
    clip: float = 0.2
    """PPO ratio clip epsilon (also the value clip range), > 0."""
    epochs: int = 3
    """Passes over the batch per update, >= 1."""
    minibatch_count: int = 32
    """Number of minibatches per epoch, >= 1; must divide the batch size N. 32 (3,072 samples each
    in the default layout): many small Adam steps learn faster per sample, and chunked backward
    keeps them cheap on CPU."""
    entropy_coef: float = 5e-3
    """Weight of the entropy bonus, >= 0."""
    value_coef: float = 0.5
    """Weight of the value loss, >= 0."""
    max_grad_norm: float = 0.5
    """Global gradient-norm clip, > 0 (math.inf disables clipping)."""
    normalize_advantages: bool = True
    """Standardise advantages per minibatch (needs minibatches of >= 2 samples)."""
    adam_eps: float = 1e-5
    """Adam epsilon, > 0."""
    clip_value_loss: bool = False
    """Use the clipped value loss max((v - R)^2, (v_clip - R)^2) with range `clip`."""
    implementation: str = "fused"
    """How the loss gradient is computed: "autograd" (`ppo_loss` then `loss.backward()`, the
    specification) or "fused" (`warp_het.rl.fused`: the same gradient by hand-written backward
    passes, faster on CPU; measured by `python -m warp_het.bench learner`)."""

    def __post_init__(self) -> None:
        def check(name: str, ok: bool, allowed: str) -> None:
            if not ok:
                raise ValueError(f"{name} must be {allowed}, got {getattr(self, name)!r}")

        def real(name: str) -> bool:
            value = getattr(self, name)
            return isinstance(value, (int, float)) and not isinstance(value, bool) and not math.isnan(value)

        def count(name: str) -> bool:
            value = getattr(self, name)
            return isinstance(value, int) and not isinstance(value, bool) and value >= 1

        check("lr", real("lr") and 0 < self.lr < math.inf, "a finite float > 0")
        check("gamma", real("gamma") and 0 <= self.gamma <= 1, "in [0, 1]")
        check("gae_lambda", real("gae_lambda") and 0 <= self.gae_lambda <= 1, "in [0, 1]")
        check("clip", real("clip") and 0 < self.clip < math.inf, "a finite float > 0")
        check("epochs", count("epochs"), "an int >= 1")
        check("minibatch_count", count("minibatch_count"), "an int >= 1")
        check("entropy_coef", real("entropy_coef") and 0 <= self.entropy_coef < math.inf, "a finite float >= 0")
        check("value_coef", real("value_coef") and 0 <= self.value_coef < math.inf, "a finite float >= 0")
        check("max_grad_norm", real("max_grad_norm") and self.max_grad_norm > 0, "a float > 0 (inf disables clipping)")
        check("normalize_advantages", isinstance(self.normalize_advantages, bool), "a bool")
        check("adam_eps", real("adam_eps") and 0 < self.adam_eps < math.inf, "a finite float > 0")
        check("clip_value_loss", isinstance(self.clip_value_loss, bool), "a bool")
        check("implementation", self.implementation in IMPLEMENTATIONS, f"one of {list(IMPLEMENTATIONS)}")


def compute_gae(rewards: torch.Tensor, values: torch.Tensor, truncated: torch.Tensor, last_value: torch.Tensor,
                gamma: float, lam: float, bootstrap_values: torch.Tensor | None = None,
                terminated: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
    """Generalised advantage estimation over a `[T, B]` rollout (T steps, B agents).

    Row t holds the transition (obs_t, action_t) -> reward_t. After step t the
    episode of agent b may end:

    * `terminated[t, b]`: a terminal state; the value target gets no bootstrap.
    * `truncated[t, b]`: a time limit; the target is bootstrapped with
      `gamma * bootstrap_values[t, b]` (value of the final observation, which
      the caller evaluated before the reset).

    In both cases row t + 1 starts a new episode, so no advantage flows back
    across the boundary. If both flags are set, termination wins. Otherwise the
    next value is `values[t + 1]`, or `last_value` after the last row.

        delta_t = r_t + gamma * next_value_t - V_t
        A_t     = delta_t + gamma * lam * (1 - ended_t) * A_{t+1}
        R_t     = A_t + V_t

    rewards, values (V(obs_t) from the rollout): [T, B] floats; truncated, terminated
    (optional): [T, B] bool or 0/1; last_value: [B], the value of the observation after row
    T - 1; bootstrap_values: [T, B], read where `truncated` is set (required if a truncation is
    not also a termination). Returns (advantages [T, B], returns [T, B]) in rewards' dtype.
    """
    if rewards.ndim != 2:
        raise ValueError(f"rewards must have shape [T, B], got {list(rewards.shape)}")
    steps, agents = rewards.shape
    shape = [steps, agents]
    for name, tensor in (("values", values), ("truncated", truncated),
                         ("bootstrap_values", bootstrap_values), ("terminated", terminated)):
        if tensor is not None and list(tensor.shape) != shape:
            raise ValueError(f"{name} must have shape {shape} like rewards, got {list(tensor.shape)}")
    if list(last_value.shape) != [agents]:
        raise ValueError(f"last_value must have shape [{agents}], got {list(last_value.shape)}")

    dtype = rewards.dtype
    trunc = truncated != 0
    term = terminated != 0 if terminated is not None else torch.zeros_like(trunc)
    bootstrap_needed = trunc & ~term
    if bootstrap_values is None:
        if bool(bootstrap_needed.any()):
            raise ValueError(
                "bootstrap_values is required when truncated has entries that are not also "
                "terminated (pass terminated=... for episodes that end without bootstrap)"
            )
        bootstrap_values = torch.zeros_like(rewards)
    values = values.to(dtype)
    bootstrap_values = bootstrap_values.to(dtype)
    ended = (trunc | term).to(dtype)

    advantages = torch.zeros_like(rewards)
    next_advantage = torch.zeros(agents, dtype=dtype, device=rewards.device)
    next_value = last_value.to(dtype)
    for t in reversed(range(steps)):
        # Value of what follows step t: 0 on termination, V(final obs) on truncation.
        target_value = torch.where(term[t], torch.zeros_like(next_value),
                                   torch.where(trunc[t], bootstrap_values[t], next_value))
        delta = rewards[t] + gamma * target_value - values[t]
        next_advantage = delta + gamma * lam * (1.0 - ended[t]) * next_advantage
        advantages[t] = next_advantage
        next_value = values[t]
    return advantages, advantages + values


def clipped_policy_loss(logprob: torch.Tensor, old_logprob: torch.Tensor, advantages: torch.Tensor,
                        clip: float) -> torch.Tensor:
    """PPO clipped surrogate, to minimise: mean(max(-A * r, -A * clamp(r, 1 - clip, 1 + clip))).

    All inputs are [M]; r = exp(logprob - old_logprob). Returns a scalar.
    """
    ratio = (logprob - old_logprob).exp()
    unclipped = -advantages * ratio
    clipped = -advantages * ratio.clamp(1.0 - clip, 1.0 + clip)
    return torch.max(unclipped, clipped).mean()


def value_loss(value: torch.Tensor, old_value: torch.Tensor, returns: torch.Tensor, clip: float,
               clip_value: bool) -> torch.Tensor:
    """0.5 * mean((v - R)^2); with `clip_value`, 0.5 * mean(max((v - R)^2, (v_clip - R)^2)).

    v_clip = old_value + clamp(value - old_value, -clip, clip). Inputs are [M]; returns a scalar.
    """
    loss = (value - returns) ** 2
    if clip_value:
        clipped = old_value + (value - old_value).clamp(-clip, clip)
        loss = torch.max(loss, (clipped - returns) ** 2)
    return 0.5 * loss.mean()


def explained_variance(predicted: torch.Tensor, target: torch.Tensor) -> float:
    """1 - Var(target - predicted) / Var(target) over [N] tensors; nan if Var(target) == 0."""
    target_var = target.var(unbiased=False)
    if float(target_var) == 0.0:
        return math.nan
    return float(1.0 - (target - predicted).var(unbiased=False) / target_var)


def ppo_loss(policy: SharedPolicy, minibatch: dict[str, torch.Tensor], advantages: torch.Tensor,
             settings: PPOSettings) -> tuple[torch.Tensor, dict[str, float]]:
    """The PPO loss of one minibatch, to minimise, and its terms as floats.

        loss = clipped surrogate - entropy_coef * mean entropy + value_coef * value loss

    `minibatch` holds obs, actions, logprobs (of the policy the ratio is clipped around),
    values (the rollout's, for the value clip) and returns, [M] each (obs [M, obs_width]);
    `advantages` [M] are the (normalised, weighted) advantages. Terms: loss, policy_loss,
    value_loss, entropy, approx_kl (the (r - 1) - log r estimator) and clip_fraction.
    """
    s = settings
    logprob, entropy, value = policy.evaluate(minibatch["obs"], minibatch["actions"])
    pg_loss = clipped_policy_loss(logprob, minibatch["logprobs"], advantages, s.clip)
    v_loss = value_loss(value, minibatch["values"], minibatch["returns"], s.clip, s.clip_value_loss)
    entropy_loss = entropy.mean()
    loss = pg_loss - s.entropy_coef * entropy_loss + s.value_coef * v_loss
    with torch.no_grad():
        log_ratio = logprob - minibatch["logprobs"]
        ratio = log_ratio.exp()
        approx_kl = ((ratio - 1.0) - log_ratio).mean()
        clip_fraction = ((ratio - 1.0).abs() > s.clip).float().mean()
    terms = {"loss": loss.item(), "policy_loss": pg_loss.item(), "value_loss": v_loss.item(),
             "entropy": entropy_loss.item(), "approx_kl": approx_kl.item(), "clip_fraction": clip_fraction.item()}
    return loss, terms


MAX_BEHAVIOUR_WEIGHT = 2.0
"""Cap of pi_start / pi_sampling in `Learner.update(proximal=True)` (a truncated importance
weight, as V-trace's rho-bar; rarely reached with a lag of one update)."""
# Minibatches smaller than this are updated on one torch thread.
_THREADED_MIN_ROWS = 2048
# Rows per no-grad pass of `Learner.logprobs`.
_LOGPROB_ROWS = 16384

_TERMS = ("policy_loss", "value_loss", "entropy", "approx_kl", "clip_fraction")


class Learner:
    """Runs PPO updates on `policy` (in place) with `optimizer` (Adam; the caller may anneal its
    lr through `optimizer.param_groups`) and `generator` (CPU, seeded: minibatch shuffles)."""

    def __init__(self, policy: SharedPolicy, settings: PPOSettings, seed: int = 0, threads: int = 1) -> None:
        self.policy = policy
        self.settings = settings
        # torch threads of every update with minibatches of >= _THREADED_MIN_ROWS rows (one below
        # that): fixed, so an update's result never depends on the machine's load.
        self.threads = check_int("threads", threads, 1)
        # fused: one kernel for all parameters; the same state dict format as the default Adam.
        self.optimizer = torch.optim.Adam(policy.parameters(), lr=settings.lr, eps=settings.adam_eps, fused=True)
        self.generator = torch.Generator(device="cpu")
        self.generator.manual_seed(seed)

    def update(self, batch: dict[str, torch.Tensor], proximal: bool = False) -> dict[str, float]:
        """Run `epochs` x `minibatch_count` PPO steps on one flat batch of N samples: obs
        [N, obs_width] float (the policy's stored rows: dense, or packed grid rows), actions [N] int, logprobs, values, advantages, returns [N] float.

        proximal: the batch was sampled by an older policy than the current one (one update
        behind, with overlapped sampling). Then the decoupled PPO objective of Hilton et al.
        (2022, "Batch size-invariance for policy optimization") is used: the ratio is clipped
        around the policy at the start of this update rather than around the sampling policy
        (else samples whose ratio the previous update already pushed past the clip give no
        gradient), and each sample's advantage is weighted by pi_start / pi_sampling (capped
        at MAX_BEHAVIOUR_WEIGHT). Adds behaviour_kl (KL(pi_sampling || pi_start), the
        (w - 1) - log w estimator with w = pi_start / pi_sampling) to the result.

        Returns the means over all minibatch steps of policy_loss, value_loss, entropy,
        approx_kl, clip_fraction and grad_norm (before clipping), and explained_variance of
        the rollout's values against the returns (nan if the returns are constant).

        Raises FloatingPointError if a batch tensor, a loss, a gradient or an updated parameter
        is non-finite (the policy, optimizer and generator are then restored to their state
        before the call); ValueError / KeyError for a malformed batch.
        """
        threads = torch.get_num_threads()
        # Threads gain nothing on small minibatches (and on a busy machine every multi-threaded op
        # waits for its second thread to be scheduled); the rule depends on the settings only.
        torch.set_num_threads(self.threads if batch["obs"].shape[0] // self.settings.minibatch_count
                              >= _THREADED_MIN_ROWS else 1)
        try:
            size = check_batch(batch, self.policy, self.settings)
            snapshot = copy.deepcopy(self.state_dict())
            try:
                return self._update(batch, size, proximal)
            except BaseException:
                self.optimizer.zero_grad(set_to_none=True)
                self.load_state_dict(snapshot)
                raise
        finally:
            torch.set_num_threads(threads)

    def _update(self, batch: dict[str, torch.Tensor], size: int, proximal: bool) -> dict[str, float]:
        s = self.settings
        minibatch_size = size // s.minibatch_count
        behaviour_weights = behaviour_kl = None
        if proximal:
            start_logprobs = self.logprobs(batch["obs"], batch["actions"])
            log_weights = start_logprobs - batch["logprobs"]
            behaviour_kl = float((log_weights.exp() - 1.0 - log_weights).mean())  # k3 estimator, >= 0
            behaviour_weights = log_weights.exp_().clamp_(max=MAX_BEHAVIOUR_WEIGHT)
            batch = dict(batch, logprobs=start_logprobs)
        # One cast for all epochs (e.g. bfloat16 matmuls): half the bytes to gather per minibatch.
        # Packed grid rows are bit patterns, never cast: the first layer reads their bytes.
        if not self.policy.layout.packed:
            batch = dict(batch, obs=batch["obs"].to(self.policy.compute_dtype))

        totals = dict.fromkeys((*_TERMS, "grad_norm"), 0.0)
        for epoch in range(s.epochs):
            order = torch.randperm(size, generator=self.generator).to(batch["obs"].device)
            for start in range(0, size, minibatch_size):
                where = f"at epoch {epoch + 1}, minibatch {start // minibatch_size + 1}; parameters left unchanged"
                idx = order[start:start + minibatch_size]
                advantages = batch["advantages"].index_select(0, idx)
                if s.normalize_advantages:
                    advantages = (advantages - advantages.mean()) / (advantages.std() + 1e-8)
                if behaviour_weights is not None:
                    # w * min(r A, clip(r) A) == min(r wA, clip(r) wA) for w >= 0
                    advantages = advantages * behaviour_weights.index_select(0, idx)

                self.optimizer.zero_grad(set_to_none=True)
                if s.implementation == "fused":
                    terms = fused.backward_minibatch(self.policy, batch, idx, advantages, s, where)
                else:
                    minibatch = {key: batch[key].index_select(0, idx) for key in ROLLOUT_KEYS}
                    loss, terms = ppo_loss(self.policy, minibatch, advantages, s)
                    for name in ("loss", "policy_loss", "value_loss", "entropy"):
                        if not math.isfinite(terms[name]):
                            raise FloatingPointError(f"non-finite {name} ({terms[name]}) {where}")
                    loss.backward()
                grad_norm = self._clip_gradients(where)
                self.optimizer.step()
                self._check_parameters(where)

                for key in _TERMS:
                    totals[key] += terms[key]
                totals["grad_norm"] += grad_norm
        self.optimizer.zero_grad(set_to_none=True)
        metrics = {key: total / (s.epochs * s.minibatch_count) for key, total in totals.items()}
        metrics["explained_variance"] = explained_variance(batch["values"], batch["returns"])
        if behaviour_kl is not None:
            metrics["behaviour_kl"] = behaviour_kl
        return metrics

    def _clip_gradients(self, where: str) -> float:
        """Clips the global gradient norm to max_grad_norm; returns the norm before clipping."""
        params = [param for param in self.policy.parameters() if param.grad is not None]
        grad_norm = nn.utils.get_total_norm([param.grad for param in params])
        if not math.isfinite(float(grad_norm)):
            for name, param in self.policy.named_parameters():
                if param.grad is not None and not bool(torch.isfinite(param.grad).all()):
                    raise FloatingPointError(f"non-finite gradient in {name} {where}")
            raise FloatingPointError(f"gradient norm overflows float32 {where}")
        nn.utils.clip_grads_with_norm_(params, self.settings.max_grad_norm, grad_norm)
        return grad_norm.item()

    def _check_parameters(self, where: str) -> None:
        """FloatingPointError naming the first non-finite parameter after an optimizer step."""
        # One reduction over all parameters; look for the culprit only if it is not finite.
        total = torch.stack([param.detach().sum(dtype=torch.float64) for param in self.policy.parameters()]).sum()
        if not math.isfinite(float(total)):
            for name, param in self.policy.named_parameters():
                if not bool(torch.isfinite(param).all()):
                    raise FloatingPointError(f"non-finite parameter {name} after the optimizer step {where}")

    @torch.no_grad()
    def logprobs(self, obs: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """log pi(actions | obs) under the current policy, [N] float32 (in row chunks)."""
        out = torch.empty(obs.shape[0], dtype=torch.float32)
        index = actions.long().unsqueeze(-1)
        for lo in range(0, obs.shape[0], _LOGPROB_ROWS):
            logits = self.policy.heads_inference(obs[lo:lo + _LOGPROB_ROWS])[:, :self.policy.config.action_count]
            out[lo:lo + _LOGPROB_ROWS] = torch.log_softmax(logits, -1).gather(-1, index[lo:lo + _LOGPROB_ROWS]).squeeze(-1)
        return out

    def state_dict(self) -> dict:
        """{"policy": ..., "optimizer": ..., "generator": ByteTensor} (references, not copies)."""
        return {
            "policy": self.policy.state_dict(),
            "optimizer": self.optimizer.state_dict(),
            "generator": self.generator.get_state(),
        }

    def load_state_dict(self, state: dict) -> None:
        """Restore policy weights (in place), optimizer state and generator state."""
        missing = [key for key in ("policy", "optimizer", "generator") if key not in state]
        if missing:
            raise KeyError(f"learner state is missing {missing}")
        with torch.no_grad():
            self.policy.load_state_dict(state["policy"])
        # Deep copy: torch would otherwise alias the given tensors and Adam updates them in place.
        self.optimizer.load_state_dict(copy.deepcopy(state["optimizer"]))
        self.generator.set_state(state["generator"])
