"""Env runners: rollout buffers, the EnvRunner, and the inline / process / Ray backends that host it.

RLlib's split: an `EnvRunner` steps one `ArenaBatch` of many arenas with a copy of the policy
and writes rollouts into preallocated buffers; a `RunnerGroup` (`make_runners`) hosts runners
in one of three backends:

- `inline`: in the caller's process (debugging, tests);
- `process` (default): one spawned process per runner (`served`), all writing disjoint rows of
  one shared-memory rollout, weights through a second segment;
- `ray`: the same class as Ray actors, so `ray.init(address=...)` adds nodes with no code change.
"""

from __future__ import annotations

from warp_het.rl.policy import PolicyConfig
from warp_het.rl.runners.buffers import FIELD_NAMES, BufferLayout, RolloutBuffers, SharedBufferSpec
from warp_het.rl.runners.group import BACKENDS, RunnerError, RunnerGroup, split_arenas, warm_kernel_cache
from warp_het.rl.runners.inline import InlineRunnerGroup
from warp_het.rl.runners.process import ProcessRunnerGroup
from warp_het.rl.runners.ray_actors import RayRunnerGroup
from warp_het.rl.runners.runner import EnvRunner, flatten_weights, runner_seed
from warp_het.sim.config import ArenaConfig

__all__ = ["BACKENDS", "FIELD_NAMES", "BufferLayout", "EnvRunner", "InlineRunnerGroup", "ProcessRunnerGroup",
           "RayRunnerGroup", "RolloutBuffers", "RunnerError", "RunnerGroup", "SharedBufferSpec", "flatten_weights",
           "make_runners", "runner_seed", "split_arenas", "warm_kernel_cache"]

_GROUPS = {"inline": InlineRunnerGroup, "process": ProcessRunnerGroup, "ray": RayRunnerGroup}


def make_runners(backend: str, arena_config: ArenaConfig, arena_count: int, num_env_runners: int = 1,
                 seed: int = 0, policy_config: PolicyConfig = PolicyConfig(), rollout_length: int = 64,
                 timeout_s: float = 300.0, restart_failed: bool = False, max_restarts: int = 3,
                 runner_class=EnvRunner) -> RunnerGroup:
    """A `RunnerGroup` of `num_env_runners` runners of `backend` splitting `arena_count` arenas.

    runner_class: EnvRunner or a subclass (importable at module level, for process/ray).
    restart_failed: (process and ray backends) a runner that raises, dies or times out is
    replaced (fresh arenas, latest weights) up to `max_restarts` times, each restart recorded
    in `restart_log`, instead of closing the group and raising RunnerError / TimeoutError.
    """
    if backend not in _GROUPS:
        raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")
    return _GROUPS[backend](arena_config, arena_count, num_env_runners, seed, policy_config, rollout_length,
                            timeout_s, restart_failed, max_restarts, runner_class)
