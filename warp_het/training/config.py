"""The configuration of a run: three frozen settings sections and the `AlgorithmConfig` they make.

EnvironmentSettings, RunnerSettings and TrainingSettings are gathered in a frozen
`AlgorithmConfig`; every setting is checked where it is set (ValueError naming it), the checks
across sections when the AlgorithmConfig is made. `to_dict()` flattens them for MLflow params
and checkpoints. The RLlib-style builder over them, `PPOConfig`, lives beside the `Algorithm` it
builds (training/algorithm.py).
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields

import torch

from warp_het.cpus import usable_cpus
from warp_het.rl.policy import PolicyConfig
from warp_het.rl.ppo import PPOSettings
from warp_het.sim.config import ArenaConfig
from warp_het.sim.presets import three_type
from warp_het.validation import check_int

__all__ = ["BACKENDS", "AlgorithmConfig", "EnvironmentSettings", "RunnerSettings", "TrainingSettings",
           "STRUCTURAL_SETTINGS"]

BACKENDS = ("inline", "process", "ray")
"""Where env runners run (RunnerSettings.backend; training/runners/ hosts each)."""


@dataclass(frozen=True)
class EnvironmentSettings:
    """What is simulated."""

    config: ArenaConfig = field(default_factory=three_type)
    """The arena (Table I 3-type het with STE by default)."""
    arena_count: int = 512
    """Arenas stepped in parallel, split among the env runners (12 robots each by default)."""
    seed: int = 0
    """Seeds arenas (keyed by seed and arena id), action sampling, policy init and minibatches."""

    def __post_init__(self):
        if not isinstance(self.config, ArenaConfig):
            raise ValueError(f"environment config must be an ArenaConfig, got {type(self.config).__name__}")
        check_int("arena_count", self.arena_count, 1)
        check_int("seed", self.seed, 0, 2**31)


@dataclass(frozen=True)
class RunnerSettings:
    """Who steps the arenas."""

    num_env_runners: int = 2
    """EnvRunners (processes / Ray actors); one core each while sampling."""
    backend: str = "process"
    """`inline` (this process), `process` (spawned, shared memory) or `ray` (Ray actors)."""
    rollout_length: int = 16
    """Steps per arena per iteration (T); a batch holds T * arena_count * robot_count samples
    (16 * 512 * 12 = 98,304 by default)."""
    timeout_s: float = 300.0
    """A runner that does not answer within this many seconds is an error (or is restarted)."""
    restart_failed: bool = False
    """Replace a runner that raises, dies or hangs (fresh arenas) instead of stopping."""
    max_restarts: int = 3
    """Restarts allowed per runner when `restart_failed`."""
    async_sampling: bool = False
    """Sample the next rollout while the learner updates on this one (process and ray
    backends only), so the runners' cores never idle during the update. The price is a policy
    lag of one update: a rollout is sampled with the weights from before the latest update,
    and the learner uses the decoupled PPO objective (`Learner.update(proximal=True)`). More
    agent-steps/s, a little less learning per sample (measured by `python -m warp_het.bench
    learning`, sync against async modes)."""

    def __post_init__(self):
        check_int("num_env_runners", self.num_env_runners, 1)
        if self.backend not in BACKENDS:
            raise ValueError(f"backend must be one of {BACKENDS}, got {self.backend!r}")
        check_int("rollout_length", self.rollout_length, 1)
        if isinstance(self.timeout_s, bool) or not isinstance(self.timeout_s, (int, float)) or not self.timeout_s > 0:
            raise ValueError(f"timeout_s must be a positive number, got {self.timeout_s!r}")
        if not isinstance(self.restart_failed, bool):
            raise ValueError(f"restart_failed must be a bool, got {self.restart_failed!r}")
        check_int("max_restarts", self.max_restarts, 0)
        if not isinstance(self.async_sampling, bool):
            raise ValueError(f"async_sampling must be a bool, got {self.async_sampling!r}")
        if self.async_sampling and self.backend == "inline":
            raise ValueError("async_sampling=True needs backend 'process' or 'ray' (inline runners "
                             "sample in the learner's process)")


@dataclass(frozen=True)
class TrainingSettings:
    """How the policy learns."""

    ppo: PPOSettings = field(default_factory=PPOSettings)
    """PPO hyper-parameters (`.training(lr=..., epochs=...)` sets these fields by name)."""
    policy: PolicyConfig = field(default_factory=PolicyConfig)
    """Network architecture (`.training(hidden_sizes=...)`)."""
    lr_annealing: bool = False
    """Anneal the learning rate linearly to 0 over `anneal_agent_steps`."""
    anneal_agent_steps: int | None = None
    """Agent-steps over which the learning rate is annealed (required with `lr_annealing`)."""
    learner_threads: int | None = None
    """torch threads of the learner's update, the same for the whole run, whatever else runs on
    the machine (bfloat16 matmuls round differently on 1 and 2 threads; a count that followed the
    load would make the result follow it). None: `AlgorithmConfig.learner_threads` picks them from
    the machine, once."""

    def __post_init__(self):
        if not isinstance(self.ppo, PPOSettings):
            raise ValueError(f"ppo must be PPOSettings, got {type(self.ppo).__name__}")
        if not isinstance(self.policy, PolicyConfig):
            raise ValueError(f"policy must be a PolicyConfig, got {type(self.policy).__name__}")
        if not isinstance(self.lr_annealing, bool):
            raise ValueError(f"lr_annealing must be a bool, got {self.lr_annealing!r}")
        if self.anneal_agent_steps is not None:
            check_int("anneal_agent_steps", self.anneal_agent_steps, 1)
        elif self.lr_annealing:
            raise ValueError("lr_annealing=True needs anneal_agent_steps (the agent-steps to anneal over)")
        if self.learner_threads is not None:
            check_int("learner_threads", self.learner_threads, 1)


@dataclass(frozen=True)
class AlgorithmConfig:
    """The whole, validated configuration of a run."""

    environment: EnvironmentSettings = field(default_factory=EnvironmentSettings)
    env_runners: RunnerSettings = field(default_factory=RunnerSettings)
    training: TrainingSettings = field(default_factory=TrainingSettings)

    def __post_init__(self):
        env, run, ppo = self.environment, self.env_runners, self.training.ppo
        if run.num_env_runners > env.arena_count:
            raise ValueError(f"num_env_runners ({run.num_env_runners}) must not exceed arena_count "
                             f"({env.arena_count}): every runner needs at least one arena")
        size = self.batch_size
        if size % ppo.minibatch_count:
            raise ValueError(
                f"minibatch_count ({ppo.minibatch_count}) must divide the batch size rollout_length "
                f"({run.rollout_length}) x arena_count ({env.arena_count}) x robots per arena "
                f"({env.config.robot_count}) = {size}")
        if ppo.normalize_advantages and size // ppo.minibatch_count < 2:
            raise ValueError(f"minibatch_count ({ppo.minibatch_count}) leaves minibatches of "
                             f"{size // ppo.minibatch_count} sample(s); normalize_advantages needs >= 2")

    def learner_threads(self) -> int:
        """The torch threads of this run's learner update: `training.learner_threads`, else the
        CPUs this process may use (at most torch's own count), less one per runner with
        `async_sampling` (the runners then keep their cores busy during the update, and a thread
        on a core a runner holds would wait at every OpenMP barrier). A property of the machine
        and the settings, never of its load; fixed for the run (docs/DESIGN.md §6)."""
        if self.training.learner_threads is not None:
            return self.training.learner_threads
        threads = max(1, min(torch.get_num_threads(), usable_cpus()))
        if self.env_runners.async_sampling:
            threads = max(1, min(threads, usable_cpus() - self.env_runners.num_env_runners))
        return threads

    @property
    def batch_size(self) -> int:
        """Samples per iteration: rollout_length x arena_count x robots per arena."""
        return self.env_runners.rollout_length * self.environment.arena_count * self.environment.config.robot_count

    def to_dict(self) -> dict:
        """Flat {"section.field": value} of every setting (plus obs_dim and batch_size)."""
        out = {f"environment.{k}": v for k, v in self.environment.config.to_dict().items()}
        out["environment.arena_count"] = self.environment.arena_count
        out["environment.seed"] = self.environment.seed
        out["environment.obs_dim"] = self.environment.config.obs_dim
        out.update({f"env_runners.{f.name}": getattr(self.env_runners, f.name) for f in fields(self.env_runners)})
        out.update({f"training.{f.name}": getattr(self.training.ppo, f.name) for f in fields(self.training.ppo)})
        out.update({f"training.{f.name}": getattr(self.training.policy, f.name) for f in fields(self.training.policy)})
        out["training.lr_annealing"] = self.training.lr_annealing
        out["training.anneal_agent_steps"] = self.training.anneal_agent_steps
        out["training.batch_size"] = self.batch_size
        return out


# Settings a checkpoint must share with the algorithm restoring it (the rest may change).
STRUCTURAL_SETTINGS = ("environment.", "env_runners.num_env_runners", "env_runners.rollout_length",
               "training.hidden_sizes", "training.activation", "training.action_count")
