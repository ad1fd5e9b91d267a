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
from warp_het.sim.config import ArenaConfig
from warp_het.training.config import RunnerSettings
from warp_het.training.runners.buffers import FIELD_NAMES, BufferLayout, RolloutBuffers, SharedBufferSpec
from warp_het.training.runners.group import RunnerError, RunnerGroup, split_arenas, warm_kernel_cache
from warp_het.training.runners.inline import InlineRunnerGroup
from warp_het.training.runners.process import ProcessRunnerGroup
from warp_het.training.runners.ray_actors import RayRunnerGroup
from warp_het.training.runners.runner import EnvRunner, flatten_weights, runner_seed

__all__ = ["FIELD_NAMES", "BufferLayout", "EnvRunner", "InlineRunnerGroup", "ProcessRunnerGroup",
           "RayRunnerGroup", "RolloutBuffers", "RunnerError", "RunnerGroup", "SharedBufferSpec", "flatten_weights",
           "make_runners", "runner_seed", "split_arenas", "warm_kernel_cache"]

_GROUPS = {"inline": InlineRunnerGroup, "process": ProcessRunnerGroup, "ray": RayRunnerGroup}


def make_runners(arena_config: ArenaConfig, arena_count: int, settings: RunnerSettings | None = None,
                 seed: int = 0, policy_config: PolicyConfig = PolicyConfig(), runner_class=EnvRunner) -> RunnerGroup:
    """A `RunnerGroup` of `settings.num_env_runners` runners of `settings.backend` splitting
    `arena_count` arenas.

    settings: a `warp_het.training.config.RunnerSettings` (None: its defaults, the one place they are
    defined): backend, runner count, rollout length, timeout and restart policy. With
    `restart_failed` (process and ray backends) a runner that raises, dies or times out is
    replaced (fresh arenas, latest weights) up to `max_restarts` times, each restart recorded
    in `restart_log`, instead of closing the group and raising RunnerError / TimeoutError.
    runner_class: EnvRunner or a subclass (importable at module level, for process/ray).
    """
    if settings is None:
        settings = RunnerSettings()
    return _GROUPS[settings.backend](arena_config, arena_count, settings, seed, policy_config, runner_class)
