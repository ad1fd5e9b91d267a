"""The one evaluation: a policy run on fresh arenas, with one sampler and one seed rule.

Every evaluation of the project is `evaluate_policy`: `Algorithm.evaluate` (through its env
runners, each running it on its share of the arenas), the curriculum stages and
`python -m pipelines.evaluate`. The result does not depend on how arenas are split among
processes:

- arenas: evaluation seed `seed` builds `ArenaBatch(config, ..., seed=arena_seed(seed))`, whose
  arena a is keyed by (arena_seed(seed), a) like every batch; `arena_seed` shifts the seed so
  that evaluation arenas never share a random stream with the training arenas of seed `seed`;
- episodes: every arena starts at step 0 and they all end together (training batches stagger
  their arenas' first episodes; evaluation does not);
- actions: drawn by `warp_het.rl.policy.sample_actions` (the runners' sampler) from
  `policy.heads_inference`, with a uniform number that is a hash of (seed, global arena id,
  robot, step) — no generator whose state depends on the batch size; `greedy` takes the most
  likely action instead.

Evaluation runs torch on one thread (as a runner does), so the numbers are the same on every
machine and no OpenMP threads spin against other processes.
"""

from __future__ import annotations

import time

import numpy as np
import torch

from warp_het.rl.policy import sample_actions
from warp_het.sim.config import ArenaConfig

EVAL_STEPS = 1000
EVAL_SEED_OFFSET = 1_000_003  # evaluation arenas never share a random stream with training

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_MIX1 = np.uint64(0xBF58476D1CE4E5B9)
_MIX2 = np.uint64(0x94D049BB133111EB)


def arena_seed(seed: int) -> int:
    """The `ArenaBatch` seed of evaluation seed `seed`."""
    return (int(seed) + EVAL_SEED_OFFSET) % 2**31


def _splitmix64(x: np.ndarray) -> np.ndarray:
    x = x + _GOLDEN
    x = (x ^ (x >> np.uint64(30))) * _MIX1
    x = (x ^ (x >> np.uint64(27))) * _MIX2
    return x ^ (x >> np.uint64(31))


def action_uniforms(seed: int, first_arena: int, arena_count: int, robot_count: int, step: int) -> np.ndarray:
    """Uniform numbers in [0, 1), float64 [arena_count * robot_count]: row a * robot_count + r is
    a hash of (seed, first_arena + a, r, step), so any split of the arenas draws the same ones."""
    arena = np.arange(first_arena, first_arena + arena_count, dtype=np.uint64)
    robot = np.arange(robot_count, dtype=np.uint64)
    with np.errstate(over="ignore"):
        key = _splitmix64(_splitmix64(np.uint64(seed) * _MIX1 + np.uint64(step)) ^ arena)
        bits = _splitmix64(key[:, None] ^ (robot[None, :] * _MIX2)).reshape(-1)
    return (bits >> np.uint64(11)).astype(np.float64) * (1.0 / 2**53)


class UniformPolicy(torch.nn.Module):
    """The random baseline: every one of `action_count` actions equally likely (zero logits),
    evaluated through the same sampler and seed rule as a trained policy."""

    def __init__(self, action_count: int):
        super().__init__()
        self.action_count = int(action_count)

    def heads_inference(self, obs: torch.Tensor) -> torch.Tensor:
        """[B, action_count + 1] zeros: the logits, then the value (`SharedPolicy.heads_inference`)."""
        return torch.zeros(obs.shape[0], self.action_count + 1)


def evaluate_policy(
    policy,
    config: ArenaConfig,
    arena_count: int = 64,
    steps: int = EVAL_STEPS,
    seed: int = 0,
    greedy: bool = False,
    first_arena: int = 0,
    record_frames: int = 0,
    frame_every: int = 2,
) -> tuple[dict[str, np.ndarray], list[dict]]:
    """Runs `policy` (a `SharedPolicy` or `UniformPolicy`) `steps` decisions (`ArenaBatch.step` calls) on arenas first_arena ... first_arena +
    arena_count - 1 of evaluation seed `seed`.

    Returns the per-arena counters of `ArenaBatch.metrics` (plus `time_s`, the wall time of the
    steps) and, when `record_frames` > 0, up to that many snapshots of the first arena (copies
    of `state()` plus step and reward so far) taken every `frame_every` steps, for a GIF.
    The policy's training mode and the torch thread count are restored afterwards.
    """
    from warp_het.sim.arena import ArenaBatch  # imports warp: only where arenas are stepped

    for name, value, minimum in (("steps", steps, 1), ("arena_count", arena_count, 1), ("seed", seed, 0),
                                 ("first_arena", first_arena, 0)):
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
            raise ValueError(f"evaluation {name} must be an int >= {minimum}, got {value!r}")
    # All arenas start together at step 0 (no episode offsets, unlike training batches).
    batch = ArenaBatch(config, int(arena_count), seed=arena_seed(seed), first_arena=int(first_arena),
                       episode_offsets=False)
    obs = batch.reset()
    threads, was_training = torch.get_num_threads(), policy.training
    torch.set_num_threads(1)
    policy.eval()
    frames: list[dict] = []
    arena0_reward = 0.0
    start = time.perf_counter()
    try:
        with torch.inference_mode():
            for t in range(steps):
                logits = policy.heads_inference(torch.from_numpy(obs))[:, :-1]
                if greedy:
                    actions = logits.argmax(-1)
                else:
                    uniforms = action_uniforms(seed, batch.first_arena, batch.arena_count, batch.robot_count, t)
                    actions, _ = sample_actions(logits, torch.from_numpy(uniforms))
                obs, reward, _, _, _ = batch.step(actions.numpy().astype(np.int32))
                if record_frames:
                    arena0_reward += float(reward[: batch.robot_count].sum())
                    if len(frames) < record_frames and t % frame_every == 0:
                        state = {k: (v.copy() if k == "arena_bounds" else v[:1].copy())
                                 for k, v in batch.state().items()}
                        frames.append({"state": state, "step": t + 1, "reward": arena0_reward})
    finally:
        torch.set_num_threads(threads)
        policy.train(was_training)
    metrics = batch.metrics()
    metrics["time_s"] = np.float64(time.perf_counter() - start)
    return metrics, frames
