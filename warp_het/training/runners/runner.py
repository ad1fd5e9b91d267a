"""The EnvRunner: one ArenaBatch of many arenas and a policy copy, sampling rollouts into buffers.

Arena a of a runner is global arena `first_arena + a`; its random stream is keyed by (seed,
global arena id), so dynamics do not depend on how arenas are split among runners. Actions are
`SharedPolicy.act` (the one sampler, `warp_het.rl.policy.sample_actions`) with one seeded
torch.Generator per runner, keyed by (seed, first_arena): samples are reproducible for a given
layout, and identical across backends for the same layout.
Evaluation does not use that generator: it is `warp_het.training.evaluation.evaluate_policy`.
A runner's batch staggers its arenas' first episodes (`ArenaBatch(episode_offsets=True)`), so
resets are spread over the steps and every rollout mixes episode phases.
"""

from __future__ import annotations

import time

import numpy as np
import torch

from warp_het.rl.policy import PolicyConfig, SharedPolicy
from warp_het.training.runners.buffers import BufferLayout, RolloutBuffers, SharedBufferSpec
from warp_het.sim.config import ArenaConfig
from warp_het.validation import check_int

__all__ = ["EnvRunner", "flatten_weights", "runner_seed"]


def runner_seed(seed: int, first_arena: int, purpose: int = 0) -> int:
    """Seed of a runner's action generator, keyed by (seed, first_arena, purpose)."""
    return int(np.random.SeedSequence([int(seed), int(first_arena), int(purpose)]).generate_state(1, np.uint64)[0] >> 1)


def flatten_weights(weights) -> np.ndarray:
    """A policy's parameters (module, state dict, tensor or array) as one flat float32 array."""
    if isinstance(weights, torch.nn.Module):
        weights = [p.detach() for p in weights.parameters()]
    elif isinstance(weights, dict):
        weights = list(weights.values())
    if isinstance(weights, (list, tuple)):
        return torch.cat([torch.as_tensor(w).reshape(-1).float() for w in weights]).numpy()
    return np.asarray(weights, np.float32).reshape(-1)


class EnvRunner:
    """One ArenaBatch of `arena_count` arenas (global ids first_arena...) and a policy copy.

    rollout_length: steps per arena per `sample` (the group passes `RunnerSettings.rollout_length`).
    buffers: None (allocate locally), a `RolloutBuffers` of matching layout (e.g. a row view of
    a group's buffers) or a `SharedBufferSpec` naming a shared segment (process backend).
    torch_threads: if given, `torch.set_num_threads` for this process (1 in runner processes).
    episode_offsets: start arena a's first episode at a step in [0, episode_length) keyed by
    (seed, global arena id) (see `ArenaBatch`); False: every arena starts at 0, in lock-step.
    """

    def __init__(
        self,
        arena_config: ArenaConfig,
        arena_count: int,
        first_arena: int = 0,
        seed: int = 0,
        policy_config: PolicyConfig = PolicyConfig(),
        *,
        rollout_length: int,
        buffers: RolloutBuffers | SharedBufferSpec | None = None,
        runner_id: int = 0,
        torch_threads: int | None = None,
        episode_offsets: bool = True,
    ):
        from warp_het.sim.arena import ArenaBatch  # warp stays out of the learner's imports until needed

        check_int("rollout_length", rollout_length, 1)
        if torch_threads is not None:
            torch.set_num_threads(torch_threads)
        self.runner_id = runner_id
        self.arena_config = arena_config
        self.seed = seed
        self.first_arena = first_arena
        self.rollout_length = rollout_length
        self.batch = ArenaBatch(arena_config, arena_count, seed=seed, first_arena=first_arena,
                                episode_offsets=episode_offsets)
        self.rows = self.batch.rows
        self.layout = BufferLayout(rollout_length, self.rows, self.batch.obs_width)
        self._own_buffers = None
        if buffers is None:
            self.buffers = RolloutBuffers.allocate(self.layout)
        elif isinstance(buffers, SharedBufferSpec):
            self._own_buffers = RolloutBuffers.attach(buffers.name, buffers.layout)
            self.buffers = self._own_buffers.row_view(buffers.row_start, buffers.row_stop)
        elif isinstance(buffers, RolloutBuffers):
            self.buffers = buffers
        else:
            raise ValueError(f"buffers must be None, RolloutBuffers or SharedBufferSpec, got {type(buffers).__name__}")
        if self.buffers.layout != self.layout:
            raise ValueError(f"buffers have layout {self.buffers.layout}, this runner needs {self.layout}")
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(runner_seed(seed, first_arena, 1))
            self.policy = SharedPolicy(arena_config.obs_layout, policy_config)
        self.policy.requires_grad_(False)
        self._params = list(self.policy.parameters())
        self.weights_version = -1
        self.generator = torch.Generator().manual_seed(runner_seed(seed, first_arena, 0))
        self._t = {name: torch.from_numpy(array) for name, array in self.buffers.arrays().items()}
        self.batch.reset()

    # Weights -------------------------------------------------------------------------------
    def set_weights(self, weights, version: int) -> int:
        """Loads a state dict, or a flat array/tensor of all parameters; returns `version`."""
        with torch.no_grad():
            if isinstance(weights, dict):
                self.policy.load_state_dict(weights)
            else:
                if isinstance(weights, torch.Tensor):
                    flat = weights.detach().float().reshape(-1)
                else:
                    flat = torch.as_tensor(np.asarray(weights, np.float32)).reshape(-1)
                expected = sum(p.numel() for p in self._params)
                if flat.numel() != expected:
                    raise ValueError(f"flat weights must have {expected} entries, got {flat.numel()}")
                offset = 0
                for param in self._params:  # copy: never alias the sender's (shared) memory
                    param.copy_(flat[offset:offset + param.numel()].view_as(param))
                    offset += param.numel()
        self.weights_version = int(version)
        return self.weights_version

    # Sampling ------------------------------------------------------------------------------
    def _values(self, obs: torch.Tensor) -> torch.Tensor:
        """V(obs) [rows] of stored obs rows [rows, obs_width] (the no-grad network)."""
        return self.policy.heads_inference(obs)[:, -1]

    def sample(self, return_buffers: bool = False) -> dict:
        """Steps the batch `rollout_length` times into the buffers; returns an info dict.

        One `ArenaBatch.step` is one decision (`decision_period` physics steps), so agent_steps
        = rollout_length x rows counts robot decisions, as ML-Agents' max_steps does.

        info: runner_id, weights_version, agent_steps, time_sample_s, time_inference_s (policy
        forward + action sampling), time_sim_s (ArenaBatch.step), metrics (per-arena counters
        of these steps, `ArenaBatch.metrics(reset=True)`), first_arena, arena_count and, with
        `return_buffers`, buffers (dict of the arrays, for backends without shared memory).
        """
        buf, t_ = self.buffers, self._t
        batch, gen = self.batch, self.generator
        steps = self.rollout_length
        np.copyto(buf.obs[0], batch.obs_np)  # the current observation: one copy per rollout
        time_inference = time_sim = 0.0
        start = time.perf_counter()
        with torch.inference_mode():
            for t in range(steps):
                tick = time.perf_counter()
                actions, logprob, value = self.policy.act(t_["obs"][t], generator=gen)
                t_["actions"][t].copy_(actions)
                t_["logprobs"][t].copy_(logprob)
                t_["values"][t].copy_(value)
                tock = time.perf_counter()
                time_inference += tock - tick
                # The kernels write the next observation straight into the next slot of the
                # (shared) rollout — after the last step into the batch's own obs_np, which
                # starts the next rollout — and the rewards into rewards[t]: no per-step copies.
                obs_now, _, _, truncated, info = batch.step(
                    buf.actions[t], obs_out=buf.obs[t + 1] if t + 1 < steps else None, reward_out=buf.rewards[t])
                time_sim += time.perf_counter() - tock
                buf.truncated[t] = truncated
                if "final_obs" in info:  # V(final obs) of the rows whose episode ended, 0 elsewhere
                    tick = time.perf_counter()
                    if truncated.all():
                        t_["bootstrap_values"][t].copy_(self._values(torch.from_numpy(info["final_obs"])))
                    else:
                        ended = torch.from_numpy(np.flatnonzero(truncated))
                        buf.bootstrap_values[t] = 0.0
                        t_["bootstrap_values"][t].index_copy_(
                            0, ended, self._values(torch.from_numpy(info["final_obs"])[ended]))
                    time_inference += time.perf_counter() - tick
                else:
                    buf.bootstrap_values[t] = 0.0
            tick = time.perf_counter()
            t_["last_value"].copy_(self._values(torch.from_numpy(obs_now)))
            time_inference += time.perf_counter() - tick
        out = {
            "runner_id": self.runner_id,
            "weights_version": self.weights_version,
            "first_arena": self.first_arena,
            "arena_count": self.batch.arena_count,
            "agent_steps": self.rollout_length * self.rows,
            "time_sample_s": time.perf_counter() - start,
            "time_inference_s": time_inference,
            "time_sim_s": time_sim,
            "metrics": self.batch.metrics(reset=True),
        }
        if return_buffers:
            out["buffers"] = {name: array.copy() for name, array in buf.arrays().items()}
        return out

    def evaluate(self, steps: int = 1000, arena_count: int | None = None, first_arena: int | None = None,
                 seed: int | None = None, greedy: bool = False) -> dict:
        """`warp_het.training.evaluation.evaluate_policy` of the current policy on arenas first_arena ...
        (default: this runner's arena count and ids) of evaluation seed `seed` (default: the
        training seed); returns their per-arena metrics. The training batch is not touched."""
        from warp_het.training.evaluation import evaluate_policy

        metrics, _ = evaluate_policy(self.policy, self.arena_config,
                                     arena_count=self.batch.arena_count if arena_count is None else arena_count,
                                     steps=steps, seed=self.seed if seed is None else seed, greedy=greedy,
                                     first_arena=self.first_arena if first_arena is None else first_arena)
        return metrics

    # State for checkpoints -----------------------------------------------------------------
    def get_state(self) -> dict:
        """Everything needed to continue exactly: generator state, weights version and the
        arena batch's `state_dict()` (state arrays, counters, each arena's episode step)."""
        return {
            "generator": self.generator.get_state().numpy().copy(),
            "weights_version": self.weights_version,
            "arrays": self.batch.state_dict(),
        }

    def set_state(self, state: dict) -> None:
        """Restores a `get_state()` of a runner with the same config and arena range."""
        self.batch.load_state_dict(state["arrays"])  # checks names, shapes and dtypes; recomputes the observation
        self.generator.set_state(torch.as_tensor(np.asarray(state["generator"], np.uint8)))
        self.weights_version = int(state["weights_version"])

    def ping(self) -> int:
        return self.runner_id

    def close(self) -> None:
        self._t = {}
        if self._own_buffers is not None:
            self.buffers = None
            self._own_buffers.close()
            self._own_buffers = None
