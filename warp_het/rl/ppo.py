"""PPO learner for the shared policy (clipped surrogate, like Unity ML-Agents / CleanRL).

Pure torch: this module must never import warp. Rollouts arrive as tensors; the
caller flattens `[T, B]` rollouts to `[N = T * B]` before `Learner.update`.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass

import torch
from torch import nn

from warp_het.cpus import update_threads
from warp_het.rl.memory import keep_freed_memory
from warp_het.rl.policy import SharedPolicy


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
    minibatch_count: int = 4
    """Number of minibatches per epoch, >= 1; must divide the batch size N."""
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


def compute_gae(
    rewards: torch.Tensor,
    values: torch.Tensor,
    truncated: torch.Tensor,
    last_value: torch.Tensor,
    gamma: float,
    lam: float,
    bootstrap_values: torch.Tensor | None = None,
    terminated: torch.Tensor | None = None,
) -> tuple[torch.Tensor, torch.Tensor]:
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

    Args:
        rewards: [T, B] float rewards.
        values: [T, B] float value estimates V(obs_t) from the rollout.
        truncated: [T, B] bool (or 0/1) time-limit flags.
        last_value: [B] value of the observation following row T - 1.
        gamma: discount factor.
        lam: GAE lambda.
        bootstrap_values: [T, B] value of the final observation wherever
            `truncated` is set (other entries are ignored); required if any
            truncation is not also a termination.
        terminated: optional [T, B] bool (or 0/1) termination flags.

    Returns:
        (advantages [T, B], returns [T, B]) in the dtype of `rewards`.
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


def clipped_policy_loss(
    logprob: torch.Tensor, old_logprob: torch.Tensor, advantages: torch.Tensor, clip: float
) -> torch.Tensor:
    """PPO clipped surrogate, to minimise: mean(max(-A * r, -A * clamp(r, 1 - clip, 1 + clip))).

    All inputs are [M]; r = exp(logprob - old_logprob). Returns a scalar.
    """
    ratio = (logprob - old_logprob).exp()
    unclipped = -advantages * ratio
    clipped = -advantages * ratio.clamp(1.0 - clip, 1.0 + clip)
    return torch.max(unclipped, clipped).mean()


def value_loss(
    value: torch.Tensor, old_value: torch.Tensor, returns: torch.Tensor, clip: float, clip_value: bool
) -> torch.Tensor:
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


# Rows per forward/backward pass inside a minibatch: [rows, hidden] activations then fit in a
# core's L2 cache, which makes large minibatches several times faster on CPU.
_CHUNK_ROWS = 4096
MAX_BEHAVIOUR_WEIGHT = 2.0
"""Cap of pi_start / pi_sampling in `Learner.update(proximal=True)` (a truncated importance
weight, as V-trace's rho-bar; rarely reached with a lag of one update)."""
# Minibatches smaller than this are updated on one torch thread.
_THREADED_MIN_ROWS = 2048

_BATCH_FLOAT_KEYS = ("obs", "logprobs", "values", "advantages", "returns")
_BATCH_KEYS = ("obs", "actions", "logprobs", "values", "advantages", "returns")


@torch.no_grad()
def ppo_loss_grad(
    heads: torch.Tensor,
    actions: torch.Tensor,
    old_logprob: torch.Tensor,
    advantages: torch.Tensor,
    old_value: torch.Tensor,
    returns: torch.Tensor,
    settings: PPOSettings,
) -> tuple[torch.Tensor, dict[str, float]]:
    """The PPO loss of `SharedPolicy.heads` output [n, A + 1] and its gradient, by hand.

    loss = mean(clipped surrogate) - entropy_coef * mean(entropy) + value_coef * value loss,
    exactly `clipped_policy_loss` / `value_loss` / the entropy of `SharedPolicy.evaluate`, but
    in a dozen fused tensor ops instead of an autograd graph of ~40 (the graph costs as much as
    the loss itself on CPU). Returns (d loss / d heads [n, A + 1], terms) where terms holds
    loss, policy_loss, value_loss, entropy, approx_kl and clip_fraction as floats.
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
    entropy_mean = entropy.mean()
    terms = {
        "policy_loss": pg_loss.item(),
        "value_loss": v_loss.item(),
        "entropy": entropy_mean.item(),
        "approx_kl": float(((ratio - 1.0) - log_ratio).mean()),
        "clip_fraction": float(((ratio - 1.0).abs() > s.clip).float().mean()),
    }
    terms["loss"] = terms["policy_loss"] - s.entropy_coef * terms["entropy"] + s.value_coef * terms["value_loss"]
    return grad_heads, terms


def backward_rows(
    policy: SharedPolicy,
    batch: dict[str, torch.Tensor],
    rows: torch.Tensor,
    advantages: torch.Tensor,
    settings: PPOSettings,
    minibatch_size: int,
    where: str = "",
) -> dict[str, float]:
    """Adds to the parameters' `.grad` the gradient of (len(rows) / minibatch_size) x the mean
    PPO loss over batch rows `rows` (int64 indices; `advantages` [len(rows)] already normalised).

    Works in chunks of rows, so [rows, hidden] activations stay in cache: the same gradient,
    up to float summation order, several times faster on CPU. Returns policy_loss, value_loss,
    entropy, approx_kl and clip_fraction weighted the same way (they sum to minibatch means).
    Raises FloatingPointError (naming `where`) before any backward of a non-finite loss.
    """
    s = settings
    parts = dict.fromkeys(("policy_loss", "value_loss", "entropy", "approx_kl", "clip_fraction"), 0.0)
    count = rows.numel()
    if count == 0:
        return parts
    chunks = -(-count // _CHUNK_ROWS)
    chunk_rows = -(-count // chunks)  # even chunks: 6144 -> 2 x 3072, not 4096 + 2048
    for lo in range(0, count, chunk_rows):
        hi = min(lo + chunk_rows, count)
        weight = (hi - lo) / minibatch_size
        chunk = rows[lo:hi]

        def take(key):
            return batch[key].index_select(0, chunk)  # much faster than batch[key][chunk]

        heads = policy.heads(take("obs"))
        grad, terms = ppo_loss_grad(heads, take("actions"), take("logprobs"), advantages[lo:hi], take("values"),
                                    take("returns"), s)
        for name in ("loss", "policy_loss", "value_loss", "entropy"):
            if not math.isfinite(terms[name]):
                raise FloatingPointError(f"non-finite {name} ({terms[name]}) {where}")
        heads.backward(grad.mul_(weight))
        for key in parts:
            parts[key] += weight * terms[key]
    return parts


class Learner:
    """Owns the optimizer and minibatch RNG, and runs PPO updates on a `SharedPolicy`.

    Attributes:
        policy: the `SharedPolicy` being trained (updated in place).
        settings: the `PPOSettings`.
        optimizer: torch Adam over `policy.parameters()` (lr may be annealed by the
            caller through `optimizer.param_groups`).
        generator: CPU torch.Generator (seeded with `seed`) for minibatch shuffles.
    """

    def __init__(self, policy: SharedPolicy, settings: PPOSettings, seed: int = 0, workers: int = 1) -> None:
        if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
            raise ValueError(f"workers must be an int >= 1, got {workers!r}")
        self.policy = policy
        self.settings = settings
        self.workers = workers
        keep_freed_memory()  # ~1.5x faster minibatches: no page faults on every activation
        # workers > 1: each minibatch's gradient is split over this process and workers - 1
        # helper processes (one thread each), summed here; see warp_het.rl.grad_workers.
        self._workers = None
        if workers > 1:
            from warp_het.rl.grad_workers import GradientWorkers

            self._workers = GradientWorkers(workers - 1, policy, settings)
        # fused: one kernel for all parameters, ~3x faster per step on CPU; same state dict format.
        self.optimizer = torch.optim.Adam(policy.parameters(), lr=settings.lr, eps=settings.adam_eps, fused=True)
        self.generator = torch.Generator(device="cpu")
        self.generator.manual_seed(seed)

    def _check_batch(self, batch: dict[str, torch.Tensor]) -> int:
        """Validate keys, shapes and finiteness; return the batch size N."""
        missing = [key for key in _BATCH_KEYS if key not in batch]
        if missing:
            raise KeyError(f"batch is missing {missing}; it needs {list(_BATCH_KEYS)}")
        obs = batch["obs"]
        obs_dim = self.policy.obs_dim
        if obs.ndim != 2 or obs.shape[1] != obs_dim:
            raise ValueError(f"batch['obs'] must have shape [N, {obs_dim}], got {list(obs.shape)}")
        size = obs.shape[0]
        for key in _BATCH_KEYS[1:]:
            if list(batch[key].shape) != [size]:
                raise ValueError(
                    f"batch[{key!r}] must be flat with shape [{size}] like obs, got {list(batch[key].shape)}"
                )
        for key in _BATCH_FLOAT_KEYS:
            if not batch[key].is_floating_point():
                raise ValueError(f"batch[{key!r}] must be a float tensor, got {batch[key].dtype}")
            # A finite sum (one cheap pass) proves every entry finite; only then is it skipped.
            if not math.isfinite(float(batch[key].sum())) and not bool(
                    torch.isfinite(batch[key]).all()):
                bad = int((~torch.isfinite(batch[key])).sum())
                raise FloatingPointError(
                    f"batch[{key!r}] contains {bad} non-finite (NaN/Inf) values; no update was made"
                )
        actions = batch["actions"]
        if actions.is_floating_point() or actions.dtype == torch.bool:
            raise ValueError(f"batch['actions'] must be an integer tensor, got {actions.dtype}")
        action_count = self.policy.config.action_count
        if size and (int(actions.min()) < 0 or int(actions.max()) >= action_count):
            raise ValueError(
                f"batch['actions'] must lie in [0, {action_count}), got range "
                f"[{int(actions.min())}, {int(actions.max())}]"
            )
        count = self.settings.minibatch_count
        if size == 0 or size % count != 0:
            raise ValueError(f"minibatch_count must divide the batch size {size}, got {count}")
        if self.settings.normalize_advantages and size // count < 2:
            raise ValueError(
                f"normalize_advantages needs minibatches of >= 2 samples, but batch size {size} "
                f"/ minibatch_count {count} gives {size // count}"
            )
        return size

    def update(self, batch: dict[str, torch.Tensor], shared: tuple | None = None,
               proximal: bool = False) -> dict[str, float]:
        """Run `epochs` x `minibatch_count` PPO steps on one flat batch.

        Args:
            batch: flat tensors of one rollout, N samples:
                obs [N, obs_dim] float, actions [N] int, logprobs [N], values [N],
                advantages [N], returns [N] (floats, all finite).
            shared: with gradient workers, (shared-memory segment name, {key: (byte offset,
                shape, numpy dtype name)}) for batch tensors that are views of that segment
                (e.g. a process runner group's rollout): the workers read those in place
                instead of receiving a copy.
            proximal: the batch was sampled by an older policy than the current one (e.g. one
                update behind, with overlapped sampling). Then the decoupled PPO objective of
                Hilton et al. (2022, "Batch size-invariance for policy optimization") is used:
                the ratio is clipped around the policy at the start of this update (its
                log-probs are computed first, one no-grad pass over the batch) rather than
                around the sampling policy, and each sample's advantage is weighted by
                pi_start / pi_sampling (capped at MAX_BEHAVIOUR_WEIGHT). Without it, samples
                whose ratio the previous update already pushed past the clip give no gradient.
                Adds behaviour_kl (KL(pi_sampling || pi_start), the (w - 1) - log w estimator
                with w = pi_start / pi_sampling) to the result.

        Returns:
            Means over all minibatch steps of policy_loss, value_loss, entropy,
            approx_kl (the (r - 1) - log r estimator), clip_fraction and grad_norm
            (global norm before clipping), plus explained_variance of the rollout
            `values` against `returns` over the whole batch (nan if returns are constant).

        Raises:
            FloatingPointError: a batch tensor, a loss, a gradient or an updated
                parameter is non-finite. The policy, optimizer and generator are
                then restored to their state before the call.
            ValueError / KeyError: malformed batch.
        """
        if self._workers is not None and self._workers.closed:
            # A previous update lost a worker (reported then); start fresh ones.
            from warp_het.rl.grad_workers import GradientWorkers

            self._workers = GradientWorkers(self.workers - 1, self.policy, self.settings)
        threads = torch.get_num_threads()
        small = batch["obs"].shape[0] // self.settings.minibatch_count < _THREADED_MIN_ROWS
        if self._workers is not None or small:
            # One thread per worker process, and for small minibatches (threads gain nothing
            # there); on a busy machine every multi-threaded op, however small, waits
            # milliseconds for its second thread to be scheduled.
            torch.set_num_threads(1)
        else:
            # Threads only while the CPUs are free: another job's processes would leave our
            # OpenMP threads spinning at every barrier (warp_het.cpus).
            torch.set_num_threads(update_threads(threads))
        try:
            size = self._check_batch(batch)
            snapshot = self._snapshot()
            try:
                return self._update(batch, size, shared, proximal)
            except BaseException:
                self._restore(snapshot)
                raise
        finally:
            torch.set_num_threads(threads)

    def _update(self, batch: dict[str, torch.Tensor], size: int, shared: tuple | None = None,
                proximal: bool = False) -> dict[str, float]:
        s = self.settings
        device = batch["obs"].device
        minibatch_size = size // s.minibatch_count
        totals = dict.fromkeys(
            ("policy_loss", "value_loss", "entropy", "approx_kl", "clip_fraction", "grad_norm"), 0.0
        )
        steps = 0
        behaviour_weights = behaviour_kl = None
        if proximal:
            start_logprobs = self.logprobs(batch["obs"], batch["actions"])
            log_weights = start_logprobs - batch["logprobs"]
            behaviour_kl = float((log_weights.exp() - 1.0 - log_weights).mean())  # k3 estimator, >= 0
            behaviour_weights = log_weights.exp_().clamp_(max=MAX_BEHAVIOUR_WEIGHT)
            batch = dict(batch, logprobs=start_logprobs)
            shared = None  # the workers need the new log-probs, not the rollout's
        pool = self._workers
        if pool is not None:
            pool.load_batch(batch, shared)
        elif batch["obs"].dtype != self.policy.compute_dtype:
            # One cast for all epochs (bfloat16 matmuls): half the bytes to gather per minibatch.
            batch = dict(batch, obs=batch["obs"].to(self.policy.compute_dtype))
        for epoch in range(s.epochs):
            order = torch.randperm(size, generator=self.generator).to(device)
            if pool is not None:
                pool.set_order(order)
            for index in range(s.minibatch_count):
                where = f"at epoch {epoch + 1}, minibatch {index + 1}; parameters left unchanged"
                start = index * minibatch_size
                idx = order[start:start + minibatch_size]
                advantages = batch["advantages"].index_select(0, idx)
                if s.normalize_advantages:
                    advantages = (advantages - advantages.mean()) / (advantages.std() + 1e-8)
                if behaviour_weights is not None:
                    # w * min(r A, clip(r) A) == min(r wA, clip(r) wA) for w >= 0
                    advantages = advantages * behaviour_weights.index_select(0, idx)

                self.optimizer.zero_grad(set_to_none=True)
                if pool is None:
                    parts = backward_rows(self.policy, batch, idx, advantages, s, minibatch_size, where)
                else:
                    parts = pool.backward(self.policy, batch, start, idx, advantages, where)

                params = [param for param in self.policy.parameters() if param.grad is not None]
                grad_norm = nn.utils.get_total_norm([param.grad for param in params])
                if not math.isfinite(float(grad_norm)):
                    for name, param in self.policy.named_parameters():
                        if param.grad is not None and not bool(torch.isfinite(param.grad).all()):
                            raise FloatingPointError(f"non-finite gradient in {name} {where}")
                    raise FloatingPointError(f"gradient norm overflows float32 {where}")
                nn.utils.clip_grads_with_norm_(params, s.max_grad_norm, grad_norm)
                self.optimizer.step()
                # One reduction over all parameters; look for the culprit only if it is not finite.
                total = torch.stack([param.detach().sum(dtype=torch.float64) for param in params]).sum()
                if not math.isfinite(float(total)):
                    for name, param in self.policy.named_parameters():
                        if not bool(torch.isfinite(param).all()):
                            raise FloatingPointError(
                                f"non-finite parameter {name} after the optimizer step {where}")

                for key, value in parts.items():
                    totals[key] += value
                totals["grad_norm"] += grad_norm.item()
                steps += 1
        self.optimizer.zero_grad(set_to_none=True)
        metrics = {key: total / steps for key, total in totals.items()}
        metrics["explained_variance"] = explained_variance(batch["values"], batch["returns"])
        if behaviour_kl is not None:
            metrics["behaviour_kl"] = behaviour_kl
        return metrics

    @torch.no_grad()
    def logprobs(self, obs: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """log pi(actions | obs) under the current policy, [N] float32 (in row chunks)."""
        out = torch.empty(obs.shape[0], dtype=torch.float32)
        index = actions.long().unsqueeze(-1)
        step = 4 * _CHUNK_ROWS
        for lo in range(0, obs.shape[0], step):
            logits = self.policy.heads(obs[lo:lo + step])[:, :self.policy.config.action_count]
            out[lo:lo + step] = torch.log_softmax(logits, -1).gather(-1, index[lo:lo + step]).squeeze(-1)
        return out

    def close(self) -> None:
        """Stops the gradient worker processes (if any); the learner then updates in-process."""
        if self._workers is not None:
            self._workers.close()
            self._workers = None

    def _snapshot(self) -> dict:
        return copy.deepcopy(self.state_dict())

    def _restore(self, snapshot: dict) -> None:
        self.optimizer.zero_grad(set_to_none=True)
        self.load_state_dict(snapshot)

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
