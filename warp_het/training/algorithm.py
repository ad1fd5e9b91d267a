"""The PPO training loop in RLlib's shape — collect, GAE, update, push weights — with evaluation and checkpoints.

    config = (PPOConfig()
              .environment(config=presets.two_type(), arena_count=512, seed=0)
              .env_runners(num_env_runners=2, backend="process")
              .training(lr=3e-4))
    with config.build() as algo:
        result = algo.train()                 # one iteration, a flat metrics dict
        algo.train_steps(2_000_000)           # until 2M agent-steps in total, with a tqdm bar
        algo.save("runs/het.pt")              # atomic: new file, then rename
        table = algo.evaluate(steps=1000)     # per-arena metrics on fresh arenas

The settings live in `warp_het.training.config` (re-exported here); the builder `PPOConfig` is
at the end of this module.

By default PPO is synchronous: the runners sample while the learner waits, then the learner
updates while the runners wait. With `env_runners(async_sampling=True)` (process and ray
backends) the runners sample rollout k+1 while the learner updates on rollout k, which was
sampled with the weights from before update k-1 (a policy lag of one update, corrected by the
decoupled PPO objective), so sampling and learning keep both cores busy.
"""

from __future__ import annotations

import os
import time
from dataclasses import fields, replace

import numpy as np
import torch

from warp_het import code_version
from warp_het.cpus import cpu_model
from warp_het.files import atomic_path
from warp_het.rl.metrics import summarize_metrics
from warp_het.rl.policy import PolicyConfig, SharedPolicy
from warp_het.rl.ppo import Learner, PPOSettings, compute_gae
from warp_het.sim.config import ArenaConfig
from warp_het.training.config import STRUCTURAL_SETTINGS, AlgorithmConfig, RunnerSettings
from warp_het.training.runners import RolloutBuffers, make_runners, runner_seed
from warp_het.validation import check_int

__all__ = ["Algorithm", "PPOConfig", "CHECKPOINT_FORMAT"]

CHECKPOINT_FORMAT = 1


class Algorithm:
    """Owns the learner (policy, Adam, minibatch RNG) and a RunnerGroup; see the module doc."""

    def __init__(self, config: AlgorithmConfig):
        if isinstance(config, PPOConfig):
            config = config.validate()
        self.config = config
        env, run, tr = config.environment, config.env_runners, config.training
        self.arena_config = env.config
        self.type_names = env.config.type_names
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(runner_seed(env.seed, 0, 3))
            self.policy = SharedPolicy(env.config.obs_layout, tr.policy)
        self.learner = Learner(self.policy, tr.ppo, seed=runner_seed(env.seed, 0, 4), threads=config.learner_threads())
        self.iteration = 0
        self.agent_steps = 0
        self.weights_version = 0
        self.time_total_s = 0.0
        self.runners = make_runners(env.config, env.arena_count, run, env.seed, tr.policy)
        self._pushed = False
        # async_sampling: rollouts are copied out of the runners' buffers into _local, so the
        # runners can write the next one during the update; _ready holds a rollout that
        # _drain() collected (before save, evaluate, ...) and the next train() uses.
        self._overlapped = run.async_sampling
        self._local = RolloutBuffers.allocate(self.runners.layout) if self._overlapped else None
        self._ready = None
        try:
            self._push()
        except BaseException:
            self.stop()
            raise

    # The loop ------------------------------------------------------------------------------
    def train(self) -> dict:
        """One iteration: sample every runner, GAE, PPO update, push the new weights.

        Returns a flat dict: iteration, agent_steps (total), agent_steps_per_s, time_sample_s,
        time_inference_s / time_sim_s (mean over runners, inside sampling), time_update_s,
        time_push_s, the learner's losses (policy_loss, value_loss, entropy, approx_kl,
        clip_fraction, grad_norm, explained_variance), lr, and the arena metrics of this
        rollout per 1000 steps per arena (see `summarize_metrics`).
        """
        return self._train()

    def execution(self) -> dict[str, object]:
        """What the run's numbers depend on beyond its settings (MLflow params, run summaries): the
        CPU model, the policy's matmul dtype and first grid layer as resolved on this machine, the
        learner's torch threads, and the code and libraries (`warp_het.code_version.record`: commit,
        tree state, code hash, versions, CPU flags, compiler). The same settings, seed and execution
        give the same run."""
        return {"cpu": cpu_model(), "dtype": str(self.policy.compute_dtype).removeprefix("torch."),
                "grid_layer": self.policy.grid_layer or "", "learner_threads": self.learner.threads,
                **code_version.record()}

    def _push(self) -> None:
        # Marked done only once every runner has the weights: an interrupted push (Ctrl-C) is
        # redone before the next sample or save, so no runner samples with stale weights.
        self._pushed = False
        self.runners.push_weights(self.policy, self.weights_version)
        self._pushed = True

    def _wait_copy(self) -> list[dict]:
        """Waits for the rollout in flight and copies it to `_local` (the runners may then
        overwrite their buffers)."""
        infos = self.runners.sample_wait()
        for name, array in self.runners.buffers.arrays().items():
            np.copyto(getattr(self._local, name), array)
        return infos

    def _drain(self) -> None:
        """Before any other call to the runners: collect the rollout in flight (kept for the
        next train())."""
        if self._overlapped and self.runners.sampling:
            self._ready = self._wait_copy()

    def _collect_overlapped(self) -> list[dict]:
        """This iteration's rollout (in `_local`); the runners already sample the next one."""
        if self._ready is not None:
            infos, self._ready = self._ready, None
        else:
            if not self.runners.sampling:
                if not self._pushed:
                    self._push()
                self.runners.sample_start()
            infos = self._wait_copy()
        if not self._pushed:
            self._push()  # the latest update's weights, before the next rollout starts
        self.runners.sample_start()
        return infos

    def _train(self) -> dict:
        s = self.config.training.ppo
        start = time.perf_counter()
        if self._overlapped:
            infos = self._collect_overlapped()
            buf = self._local
            allowed = {self.weights_version, self.weights_version - 1}
        else:
            if not self._pushed:
                self._push()
            infos = self.runners.sample_all()
            buf = self.runners.buffers
            allowed = {self.weights_version}
        sampled = time.perf_counter()
        stale = [i["runner_id"] for i in infos if i["weights_version"] not in allowed]
        if stale:
            raise RuntimeError(f"env runners {stale} sampled with stale weights (expected version "
                               f"{self.weights_version}{' or the one before' if self._overlapped else ''})")
        policy_lag = self.weights_version - min(i["weights_version"] for i in infos)
        rewards = torch.from_numpy(buf.rewards)
        values = torch.from_numpy(buf.values)
        advantages, returns = compute_gae(rewards, values, torch.from_numpy(buf.truncated),
                                          torch.from_numpy(buf.last_value), s.gamma, s.gae_lambda,
                                          bootstrap_values=torch.from_numpy(buf.bootstrap_values))
        batch = {
            "obs": torch.from_numpy(buf.obs).reshape(-1, buf.obs.shape[-1]),
            "actions": torch.from_numpy(buf.actions).reshape(-1),
            "logprobs": torch.from_numpy(buf.logprobs).reshape(-1),
            "values": values.reshape(-1),
            "advantages": advantages.reshape(-1),
            "returns": returns.reshape(-1),
        }
        lr = self._learning_rate()
        for group in self.learner.optimizer.param_groups:
            group["lr"] = lr
        stats = self.learner.update(batch, proximal=policy_lag > 0)
        del batch, rewards, values  # no views of the shared buffers outlive the update
        updated = time.perf_counter()
        steps = sum(i["agent_steps"] for i in infos)
        self.iteration += 1
        self.agent_steps += steps
        self.weights_version += 1
        if self._overlapped:
            self._pushed = False  # the runners are sampling; pushed before the next rollout
        else:
            self._push()
        done = time.perf_counter()
        self.time_total_s += done - start
        per_arena = {k: np.concatenate([i["metrics"][k] for i in infos]) for k in infos[0]["metrics"]}
        result = {
            "iteration": self.iteration,
            "agent_steps": self.agent_steps,
            "agent_steps_per_s": steps / (done - start),
            "time_iteration_s": done - start,
            "time_sample_s": sampled - start,
            "time_inference_s": float(np.mean([i["time_inference_s"] for i in infos])),
            "time_sim_s": float(np.mean([i["time_sim_s"] for i in infos])),
            "time_update_s": updated - sampled,
            "time_push_s": done - updated,
            "time_total_s": self.time_total_s,
            "lr": lr,
            "weights_version": self.weights_version,
            "policy_lag": policy_lag,
            "runner_restarts": sum(self.runners.restarts),
        }
        result.update(stats)
        result.update(summarize_metrics(per_arena, self.type_names))
        return result

    def _learning_rate(self) -> float:
        tr = self.config.training
        if not tr.lr_annealing:
            return tr.ppo.lr
        return tr.ppo.lr * max(0.0, 1.0 - self.agent_steps / tr.anneal_agent_steps)

    def train_steps(self, total_agent_steps: int, progress: bool = True, callback=None) -> list[dict]:
        """Trains until `agent_steps` (the lifetime total, so a resumed run continues towards the
        same target) reaches `total_agent_steps`; returns the iterations' results. An agent-step
        is one robot's decision (one `ArenaBatch.step` row: `decision_period` physics steps), so
        budgets count decisions, as ML-Agents' max_steps does.

        progress: a tqdm bar with agent-steps/s, reward and task completion per 1000 steps.
        callback(algo, result) runs after each iteration; a truthy return stops early.
        """
        from tqdm.auto import tqdm

        check_int("total_agent_steps", total_agent_steps, 0)
        history = []
        bar = tqdm(total=total_agent_steps, initial=min(self.agent_steps, total_agent_steps), unit="step",
                   unit_scale=True, disable=not progress, dynamic_ncols=True, desc="train")
        try:
            while self.agent_steps < total_agent_steps:
                result = self.train()
                history.append(result)
                bar.update(min(self.agent_steps, total_agent_steps) - bar.n)
                bar.set_postfix({"agent-steps/s": f"{result['agent_steps_per_s']:,.0f}",
                                 "reward/1000": f"{result['cum_reward_per_1000']:.1f}",
                                 "tasks/1000": f"{result['task_completion_per_1000']:.1f}"}, refresh=False)
                if callback is not None and callback(self, result):
                    break
        finally:
            bar.close()
        return history

    def evaluate(self, steps: int = 1000, arena_count: int | None = None, seed: int | None = None,
                 greedy: bool = False) -> dict:
        """Per-arena metrics (`ArenaBatch.metrics` arrays, global arena order) of the current
        policy over `steps` steps on evaluation arenas (default: as many as training) of
        evaluation seed `seed` (default: the training seed) — the numbers of
        `warp_het.training.evaluation.evaluate_policy` with the same arguments. Training state is
        untouched. `summarize_metrics(result, algo.type_names)` gives the means."""
        self._drain()
        if not self._pushed:
            self._push()  # overlapped sampling: the runners still hold the weights before the latest update
        return self.runners.evaluate(steps=steps, arena_count=arena_count, seed=seed, greedy=greedy)

    # Weights -------------------------------------------------------------------------------
    def get_weights(self) -> dict[str, torch.Tensor]:
        """A copy of the policy's state dict."""
        return {k: v.detach().clone() for k, v in self.policy.state_dict().items()}

    def set_weights(self, weights) -> None:
        """Loads policy weights (a state dict, e.g. another stage's `get_weights()`) and pushes
        them to the runners. The optimizer state is kept."""
        if not isinstance(weights, dict):
            raise ValueError(f"weights must be a state dict, got {type(weights).__name__}")
        own = self.policy.state_dict()
        bad = {k: (tuple(v.shape), tuple(own[k].shape)) for k, v in weights.items() if k in own and v.shape != own[k].shape}
        if set(weights) != set(own) or bad:
            raise ValueError(f"weights do not fit this policy (obs_dim {self.policy.obs_dim}, hidden_sizes "
                             f"{self.policy.config.hidden_sizes}): keys {sorted(weights)} vs {sorted(own)}, "
                             f"shape mismatches (given, expected) {bad}")
        with torch.no_grad():
            self.policy.load_state_dict(weights)
        self._drain()
        self._ready = None  # sampled by the old weights
        self.weights_version += 1
        self._push()

    # Checkpoints ---------------------------------------------------------------------------
    def save(self, path: str | os.PathLike) -> str:
        """Writes a checkpoint atomically (`warp_het.files.atomic_path`):
        policy, optimizer, learner generator, every runner's RNG and arena state, counters,
        config and format version. Returns the path.

        With `async_sampling` the rollout in flight is first collected (this run trains on it
        next); the checkpoint holds the arenas after it, so a run restored from it skips that
        one rollout (exact resumption is the inline backend's)."""
        path = os.fspath(path)
        self._drain()
        if not self._pushed:
            self._push()
        state = {
            "format_version": CHECKPOINT_FORMAT,
            "config": self.config.to_dict(),
            "learner": self.learner.state_dict(),
            "runners": [_pack(s) for s in self.runners.get_states()],
            "counters": {"iteration": self.iteration, "agent_steps": self.agent_steps,
                         "weights_version": self.weights_version, "time_total_s": self.time_total_s},
        }
        with atomic_path(path) as tmp, open(tmp, "wb") as handle:
            torch.save(state, handle)
        return path

    def restore(self, path: str | os.PathLike) -> None:
        """Loads a `save()` checkpoint; continues exactly as the saved run would have.

        Raises FileNotFoundError (with the path) if missing, ValueError naming every setting
        that differs in a way the state cannot follow (arena config, arena_count, seed,
        obs_dim, runner layout, policy sizes). Training hyper-parameters and backend may differ.
        """
        path = os.fspath(path)
        if not os.path.isfile(path):
            raise FileNotFoundError(f"checkpoint not found: {path}")
        state = torch.load(path, map_location="cpu", weights_only=True)
        if not isinstance(state, dict) or state.get("format_version") != CHECKPOINT_FORMAT:
            version = state.get("format_version") if isinstance(state, dict) else None
            raise ValueError(f"{path} is not a warp-het checkpoint of format {CHECKPOINT_FORMAT} (got {version!r})")
        self.check_compatible(state["config"], path)
        self._drain()
        self._ready = None
        self.learner.load_state_dict(state["learner"])
        self.runners.set_states([_unpack(s) for s in state["runners"]])
        counters = state["counters"]
        self.iteration = int(counters["iteration"])
        self.agent_steps = int(counters["agent_steps"])
        self.weights_version = int(counters["weights_version"])
        self.time_total_s = float(counters["time_total_s"])
        self._push()

    def check_compatible(self, saved: dict, source: str = "checkpoint") -> None:
        """ValueError naming the structural settings in which `saved` (a to_dict()) differs."""
        current = self.config.to_dict()
        keys = sorted(k for k in set(saved) | set(current) if k.startswith(STRUCTURAL_SETTINGS))
        diff = [f"{k}: checkpoint {_norm(saved.get(k))!r} != current {_norm(current.get(k))!r}"
                for k in keys if _norm(saved.get(k)) != _norm(current.get(k))]
        if diff:
            raise ValueError(f"{source} comes from another config; differing settings:\n  " + "\n  ".join(diff))

    # Lifetime ------------------------------------------------------------------------------
    def stop(self) -> None:
        """Shuts the runners down (no process or shared memory is left)."""
        self.runners.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.stop()


def _norm(value):
    if isinstance(value, list):
        return tuple(_norm(v) for v in value)
    if isinstance(value, tuple):
        return tuple(_norm(v) for v in value)
    return value


def _pack(runner_state: dict) -> dict:
    """Numpy arrays -> tensors (raw bytes + dtype + shape), so checkpoints load with weights_only."""
    def tensor(array):
        array = np.ascontiguousarray(array)
        return {"dtype": array.dtype.str, "shape": list(array.shape),
                "data": torch.from_numpy(array.reshape(-1).view(np.uint8).copy())}

    return {
        "generator": torch.from_numpy(np.asarray(runner_state["generator"], np.uint8).copy()),
        "weights_version": int(runner_state["weights_version"]),
        "arrays": {k: tensor(v) for k, v in runner_state["arrays"].items()},
    }


def _unpack(packed: dict) -> dict:
    def array(entry):
        return entry["data"].numpy().view(np.dtype(entry["dtype"])).reshape(entry["shape"])

    return {
        "generator": packed["generator"].numpy(),
        "weights_version": packed["weights_version"],
        "arrays": {k: array(v) for k, v in packed["arrays"].items()},
    }


class PPOConfig:
    """RLlib-style builder: every method returns the builder; `build()` makes the Algorithm."""

    def __init__(self, settings: AlgorithmConfig | None = None):
        self._settings = settings or AlgorithmConfig()

    def environment(self, config: ArenaConfig | None = None, arena_count: int | None = None,
                    seed: int | None = None) -> "PPOConfig":
        env = self._settings.environment
        changes = {k: v for k, v in (("config", config), ("arena_count", arena_count), ("seed", seed)) if v is not None}
        return self._replace(environment=replace(env, **changes))

    def env_runners(self, **changes) -> "PPOConfig":
        """num_env_runners, backend, rollout_length, timeout_s, restart_failed, max_restarts,
        async_sampling."""
        _check_known("env_runners", changes, {f.name for f in fields(RunnerSettings)})
        return self._replace(env_runners=replace(self._settings.env_runners, **changes))

    def training(self, **changes) -> "PPOConfig":
        """Any PPOSettings field (lr, epochs, minibatch_count, implementation, ...), PolicyConfig
        field (hidden_sizes, activation, compute_dtype), lr_annealing, anneal_agent_steps or
        learner_threads;
        any other name is a ValueError naming it and the allowed ones."""
        tr = self._settings.training
        ppo_names = {f.name for f in fields(PPOSettings)}
        policy_names = {f.name for f in fields(PolicyConfig)}
        own = {"lr_annealing", "anneal_agent_steps", "learner_threads"}
        _check_known("training", changes, ppo_names | policy_names | own)
        ppo = replace(tr.ppo, **{k: v for k, v in changes.items() if k in ppo_names})
        if "hidden_sizes" in changes and isinstance(changes["hidden_sizes"], list):
            changes["hidden_sizes"] = tuple(changes["hidden_sizes"])
        policy = replace(tr.policy, **{k: v for k, v in changes.items() if k in policy_names})
        return self._replace(training=replace(tr, ppo=ppo, policy=policy,
                                              **{k: v for k, v in changes.items() if k in own}))

    def _replace(self, **sections) -> "PPOConfig":
        # Cross-section checks (runners vs arenas, batch divisibility) run in build(), once all is set.
        self._settings = _unchecked_replace(self._settings, **sections)
        return self

    def validate(self) -> AlgorithmConfig:
        """The settings, checked across sections (raises ValueError naming the setting)."""
        s = self._settings
        return AlgorithmConfig(s.environment, s.env_runners, s.training)

    def to_dict(self) -> dict:
        return self._settings.to_dict()

    def build(self) -> Algorithm:
        return Algorithm(self.validate())

    def __repr__(self):
        return f"PPOConfig({self._settings!r})"


def _unchecked_replace(settings: AlgorithmConfig, **sections) -> AlgorithmConfig:
    """AlgorithmConfig with sections swapped, skipping cross-section checks (the builder may
    pass through invalid intermediate states, e.g. more runners before more arenas)."""
    out = object.__new__(AlgorithmConfig)
    for f in fields(AlgorithmConfig):
        object.__setattr__(out, f.name, sections.get(f.name, getattr(settings, f.name)))
    return out


def _check_known(section, changes, known):
    unknown = sorted(set(changes) - known)
    if unknown:
        raise ValueError(f"unknown {section} setting(s) {unknown}; allowed: {sorted(known)}")
