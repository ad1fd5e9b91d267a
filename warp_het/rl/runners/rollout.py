"""EnvRunners: step an ArenaBatch with a copy of the shared policy and record rollouts.

An `EnvRunner` owns one `ArenaBatch` of many arenas and a copy of the policy. `sample()` steps
it `rollout_length` times, writing observations, actions, log-probs, values, rewards and
truncation flags into preallocated `RolloutBuffers` (float32 / int32 / bool numpy arrays,
[T, rows, ...]); the same class runs in three backends (`make_runners`):

- `inline`: in the caller's process (debugging, tests);
- `process` (default): one spawned process per runner; all runners write disjoint row ranges
  of ONE shared-memory segment, so the learner sees a single [T, total_rows, ...] rollout with
  no copies and no per-step pickling; weights go through a second shared segment, once per
  iteration;
- `ray`: the same class as Ray actors (`ray.remote(num_cpus=1)(EnvRunner)`), so
  `ray.init(address=...)` adds nodes with no code change; rollouts come back through the object
  store and are copied into the group's buffers.

Arena a of runner i is global arena `first_arena_i + a`; its random stream is keyed by
(seed, global arena id), so dynamics do not depend on the split. Actions are sampled with one
seeded torch.Generator per runner, keyed by (seed, first_arena): samples are reproducible for a
given layout, and identical across backends for the same layout.
"""

from __future__ import annotations

import os
import signal
import sys
import time
import traceback
import weakref
from dataclasses import dataclass
from multiprocessing import get_context

import numpy as np
import torch

from warp_het.sim.config import ArenaConfig
from warp_het.rl.memory import keep_freed_memory
from warp_het.rl.policy import PolicyConfig, SharedPolicy
from warp_het.shm import Segment, attach_segment, create_segment, sweep_stale_segments, unlink_name
from warp_het.signals import ignore_stop_signals, shielded

__all__ = ["BACKENDS", "BufferLayout", "EnvRunner", "RolloutBuffers", "RunnerError", "RunnerGroup",
           "SharedBufferSpec", "make_runners", "split_arenas", "warm_kernel_cache"]

BACKENDS = ("inline", "process", "ray")

# (name, dtype, per-row trailing shape, has a time axis)
_FIELDS = (
    ("obs", np.float32, "obs", True),
    ("actions", np.int32, None, True),
    ("logprobs", np.float32, None, True),
    ("values", np.float32, None, True),
    ("rewards", np.float32, None, True),
    ("truncated", np.bool_, None, True),
    ("bootstrap_values", np.float32, None, True),
    ("last_value", np.float32, None, False),
)
FIELD_NAMES = tuple(f[0] for f in _FIELDS)
_ALIGN = 64
# Seconds a new runner process may take to import torch + warp and build its arenas.
START_TIMEOUT_S = 300.0


class RunnerError(RuntimeError):
    """A runner raised or died; `runner_id` says which, `remote_traceback` holds its traceback.

    `summary` is one line (which runner, what happened); `str()` adds the runner's traceback.
    """

    def __init__(self, runner_id: int, message: str, remote_traceback: str = ""):
        self.runner_id = runner_id
        self.remote_traceback = remote_traceback
        self.summary = f"env runner {runner_id}: {message}"
        text = self.summary
        if remote_traceback:
            text += f"\n--- traceback of env runner {runner_id} ---\n{remote_traceback.rstrip()}"
        super().__init__(text)

    def gave_up(self, restarts: int) -> "RunnerError":
        """The same failure, after `restarts` restarts of this runner were used up."""
        error = RunnerError(self.runner_id, self.summary.split(": ", 1)[1] +
                            f"; not restarted (restarts used: {restarts}, limit max_restarts)", self.remote_traceback)
        return error


def _last_line(error: BaseException) -> str:
    """One line saying what went wrong with a runner (no traceback)."""
    return getattr(error, "summary", None) or str(error).splitlines()[0]


# ------------------------------------------------------------------------------- buffers
@dataclass(frozen=True)
class BufferLayout:
    """Shapes of one rollout: T = rollout_length steps of `rows` agents with `obs_dim` features."""

    rollout_length: int
    rows: int
    obs_dim: int

    def shape(self, name: str) -> tuple[int, ...]:
        for field, _, trailing, timed in _FIELDS:
            if field == name:
                shape = (self.rows, self.obs_dim) if trailing == "obs" else (self.rows,)
                return (self.rollout_length, *shape) if timed else shape
        raise KeyError(name)

    def offsets(self) -> dict[str, int]:
        """Byte offset of each field in one flat (shared) block, 64-byte aligned."""
        out, offset = {}, 0
        for name, dtype, _, _ in _FIELDS:
            out[name] = offset
            size = int(np.prod(self.shape(name))) * np.dtype(dtype).itemsize
            offset += -(-size // _ALIGN) * _ALIGN
        return out

    @property
    def nbytes(self) -> int:
        name, dtype, _, _ = _FIELDS[-1]
        return self.offsets()[name] + int(np.prod(self.shape(name))) * np.dtype(dtype).itemsize


class RolloutBuffers:
    """The arrays of one rollout (numpy views of one flat block, local or shared memory).

    obs float32 [T, rows, obs_dim]; actions int32 [T, rows]; logprobs, values, rewards float32
    [T, rows]; truncated bool [T, rows] (episode truncated after step t); bootstrap_values
    float32 [T, rows] (value of the final observation where truncated, else 0); last_value
    float32 [rows] (value of the observation after the last step).
    """

    def __init__(self, layout: BufferLayout, block, shm: Segment | None = None, owner: bool = False):
        self.layout = layout
        self.shm = shm
        self.owner = owner
        offsets = layout.offsets()
        for name, dtype, _, _ in _FIELDS:
            shape = layout.shape(name)
            count = int(np.prod(shape))
            setattr(self, name, np.frombuffer(block, dtype=dtype, count=count, offset=offsets[name]).reshape(shape))

    @classmethod
    def allocate(cls, layout: BufferLayout) -> "RolloutBuffers":
        """Buffers in this process's memory."""
        return cls(layout, np.zeros(max(layout.nbytes, 1), np.uint8))

    @classmethod
    def create_shared(cls, layout: BufferLayout) -> "RolloutBuffers":
        """Buffers in a new shared-memory segment owned (and unlinked on `unlink`) by the caller."""
        shm = create_segment(layout.nbytes)
        return cls(layout, shm.buf, shm, owner=True)

    @classmethod
    def attach(cls, name: str, layout: BufferLayout) -> "RolloutBuffers":
        """Buffers in an existing shared-memory segment."""
        shm = attach_segment(name)
        return cls(layout, shm.buf, shm)

    def row_view(self, start: int, stop: int) -> "RolloutBuffers":
        """A view of rows [start, stop) of every field (contiguous per step)."""
        view = object.__new__(RolloutBuffers)
        view.layout = BufferLayout(self.layout.rollout_length, stop - start, self.layout.obs_dim)
        view.shm, view.owner = None, False
        for name, _, _, timed in _FIELDS:
            array = getattr(self, name)
            setattr(view, name, array[:, start:stop] if timed else array[start:stop])
        return view

    def arrays(self) -> dict[str, np.ndarray]:
        return {name: getattr(self, name) for name in FIELD_NAMES}

    def close(self) -> None:
        """Drops the views and detaches from the shared segment (if any)."""
        for name in FIELD_NAMES:
            self.__dict__.pop(name, None)
        if self.shm is not None:
            try:
                self.shm.close()
            except BufferError:  # a view escaped; the mapping goes away with the process
                pass

    def unlink(self) -> None:
        """Closes and, if this object created the segment, removes it from /dev/shm."""
        self.close()
        if self.shm is not None and self.owner:
            self.owner = False
            try:
                self.shm.unlink()
            except FileNotFoundError:
                pass


@dataclass(frozen=True)
class SharedBufferSpec:
    """Where a process runner finds its buffers: rows [row_start, row_stop) of a shared segment."""

    name: str
    layout: BufferLayout
    row_start: int
    row_stop: int


# ------------------------------------------------------------------------------- runner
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

    buffers: None (allocate locally), a `RolloutBuffers` of matching layout (e.g. a row view of
    a group's buffers) or a `SharedBufferSpec` naming a shared segment (process backend).
    torch_threads: if given, `torch.set_num_threads` for this process (1 in runner processes).
    """

    def __init__(
        self,
        arena_config: ArenaConfig,
        arena_count: int,
        first_arena: int = 0,
        seed: int = 0,
        policy_config: PolicyConfig = PolicyConfig(),
        rollout_length: int = 64,
        buffers: RolloutBuffers | SharedBufferSpec | None = None,
        runner_id: int = 0,
        torch_threads: int | None = None,
    ):
        from warp_het.sim.arena import ArenaBatch  # warp stays out of the learner's imports until needed

        if isinstance(rollout_length, bool) or not isinstance(rollout_length, int) or rollout_length < 1:
            raise ValueError(f"rollout_length must be a positive int, got {rollout_length!r}")
        if torch_threads is not None:
            torch.set_num_threads(torch_threads)
        self.runner_id = runner_id
        self.arena_config = arena_config
        self.seed = seed
        self.first_arena = first_arena
        self.rollout_length = rollout_length
        self.batch = ArenaBatch(arena_config, arena_count, seed=seed, first_arena=first_arena)
        self.rows = self.batch.rows
        self.obs_dim = self.batch.obs_dim
        self.layout = BufferLayout(rollout_length, self.rows, self.obs_dim)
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
            self.policy = SharedPolicy(self.obs_dim, policy_config)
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
    def _act(self, obs: torch.Tensor, generator: torch.Generator, greedy: bool = False):
        """Actions (int64), log-probs and values for obs [rows, obs_dim] (inverse-CDF sampling)."""
        logits, value = self.policy(obs)
        log_probs = torch.log_softmax(logits, dim=-1)
        if greedy:
            actions = logits.argmax(-1)
        else:
            cdf = log_probs.exp().cumsum_(-1)
            draw = torch.rand(obs.shape[0], 1, generator=generator)
            actions = (cdf < draw).sum(-1).clamp_(max=logits.shape[-1] - 1)
        return actions, log_probs.gather(-1, actions.unsqueeze(-1)).squeeze(-1), value

    def sample(self, return_buffers: bool = False) -> dict:
        """Steps the batch `rollout_length` times into the buffers; returns an info dict.

        info: runner_id, weights_version, agent_steps, time_sample_s, time_inference_s (policy
        forward + action sampling), time_sim_s (ArenaBatch.step), metrics (per-arena counters
        of these steps, `ArenaBatch.metrics(reset=True)`), first_arena, arena_count and, with
        `return_buffers`, buffers (dict of the arrays, for backends without shared memory).
        """
        buf, t_ = self.buffers, self._t
        batch, gen = self.batch, self.generator
        obs_now = batch.obs_np
        time_inference = time_sim = 0.0
        start = time.perf_counter()
        with torch.inference_mode():
            for t in range(self.rollout_length):
                np.copyto(buf.obs[t], obs_now)
                tick = time.perf_counter()
                actions, logprob, value = self._act(t_["obs"][t], gen)
                t_["actions"][t].copy_(actions)
                t_["logprobs"][t].copy_(logprob)
                t_["values"][t].copy_(value)
                tock = time.perf_counter()
                time_inference += tock - tick
                obs_now, reward, _, truncated, info = batch.step(buf.actions[t])
                time_sim += time.perf_counter() - tock
                np.copyto(buf.rewards[t], reward)
                buf.truncated[t] = truncated
                if "final_obs" in info:
                    tick = time.perf_counter()
                    t_["bootstrap_values"][t].copy_(self.policy(torch.from_numpy(info["final_obs"]))[1])
                    time_inference += time.perf_counter() - tick
                else:
                    buf.bootstrap_values[t] = 0.0
            tick = time.perf_counter()
            t_["last_value"].copy_(self.policy(torch.from_numpy(obs_now))[1])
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
        """`warp_het.rl.evaluation.evaluate_policy` of the current policy on arenas first_arena ...
        (default: this runner's arena count and ids) of evaluation seed `seed` (default: the
        training seed); returns their per-arena metrics. The training batch is not touched."""
        from warp_het.rl.evaluation import evaluate_policy

        metrics, _ = evaluate_policy(self.policy, self.arena_config,
                                     arena_count=self.batch.arena_count if arena_count is None else arena_count,
                                     steps=steps, seed=self.seed if seed is None else seed, greedy=greedy,
                                     first_arena=self.first_arena if first_arena is None else first_arena)
        return metrics

    # State for checkpoints -----------------------------------------------------------------
    def get_state(self) -> dict:
        """Everything needed to continue exactly: generator state, weights version and the
        ArenaBatch's full state (every Warp array, incl. arena_rng, counters and the current obs)."""
        import warp as wp

        arrays = {name: value.numpy().copy() for name, value in vars(self.batch).items()
                  if isinstance(value, wp.array)}
        return {
            "generator": self.generator.get_state().numpy().copy(),
            "weights_version": self.weights_version,
            "episode_step": self.batch.episode_step,
            "arrays": arrays,
        }

    def set_state(self, state: dict) -> None:
        """Restores a `get_state()` of a runner with the same config and arena range."""
        import warp as wp

        current = {name: value for name, value in vars(self.batch).items() if isinstance(value, wp.array)}
        arrays = state["arrays"]
        if set(arrays) != set(current):
            raise ValueError(f"runner state holds arrays {sorted(arrays)}, this ArenaBatch has {sorted(current)}")
        for name, value in arrays.items():
            target = current[name].numpy()
            value = np.asarray(value)
            if value.shape != target.shape:
                raise ValueError(f"runner state array {name} has shape {value.shape}, expected {target.shape}")
            np.copyto(target, value.view(target.dtype) if value.dtype != target.dtype else value)
        self.batch.episode_step = int(state["episode_step"])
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


# ------------------------------------------------------------------------------- groups
def split_arenas(arena_count: int, runner_count: int) -> list[tuple[int, int]]:
    """(first_arena, count) per runner: contiguous, as even as possible."""
    base, extra = divmod(arena_count, runner_count)
    out, first = [], 0
    for i in range(runner_count):
        count = base + (i < extra)
        out.append((first, count))
        first += count
    return out


def _check_int(name, value, minimum=1):
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise ValueError(f"{name} must be an int >= {minimum}, got {value!r}")


def warm_kernel_cache(arena_config: ArenaConfig) -> None:
    """Compiles (or loads) every Warp kernel once in this process, so runner processes only load."""
    from warp_het.sim.arena import ArenaBatch

    batch = ArenaBatch(arena_config, 1)
    batch.reset()
    batch.step(np.zeros(batch.rows, np.int32))


class RunnerGroup:
    """Runners of one backend covering arenas [0, arena_count); the learner's handle on them.

    `buffers` is the whole rollout, [T, arena_count * robot_count, ...], runner i owning rows
    [row_start_i, row_stop_i). Use as a context manager or call `close()`.
    """

    backend = "?"

    def __init__(self, arena_config: ArenaConfig, arena_count: int, num_env_runners: int, seed: int = 0,
                 policy_config: PolicyConfig = PolicyConfig(), rollout_length: int = 64, timeout_s: float = 300.0,
                 restart_failed: bool = False, max_restarts: int = 3, runner_class=EnvRunner):
        if not isinstance(arena_config, ArenaConfig):
            raise ValueError(f"arena_config must be an ArenaConfig, got {type(arena_config).__name__}")
        _check_int("arena_count", arena_count)
        _check_int("num_env_runners", num_env_runners)
        _check_int("rollout_length", rollout_length)
        if num_env_runners > arena_count:
            raise ValueError(f"num_env_runners ({num_env_runners}) must not exceed arena_count ({arena_count}): "
                             f"every runner needs at least one arena")
        if not (isinstance(timeout_s, (int, float)) and timeout_s > 0):
            raise ValueError(f"timeout_s must be a positive number, got {timeout_s!r}")
        self.arena_config = arena_config
        self.arena_count = int(arena_count)
        self.num_env_runners = int(num_env_runners)
        self.seed = int(seed)
        self.policy_config = policy_config
        self.rollout_length = int(rollout_length)
        self.timeout_s = float(timeout_s)
        self.restart_failed = bool(restart_failed)
        self.max_restarts = int(max_restarts)
        self.runner_class = runner_class
        self.restarts = [0] * self.num_env_runners
        self.restart_log: list[dict] = []
        """One entry per restart: runner, restart number, the failure that caused it, time."""
        robots = arena_config.robot_count
        self.splits = split_arenas(self.arena_count, self.num_env_runners)
        self.row_ranges = [(first * robots, (first + count) * robots) for first, count in self.splits]
        self.layout = BufferLayout(self.rollout_length, self.arena_count * robots, arena_config.obs_dim)
        self.param_count = sum(p.numel() for p in SharedPolicy(arena_config.obs_dim, policy_config).parameters())
        self.weights_version = -1
        self._last_weights = None
        self._in_flight = None
        self.closed = False

    def _may_restart(self, i: int) -> bool:
        return self.restart_failed and self.restarts[i] < self.max_restarts

    def _note_restart(self, i: int, error: BaseException) -> None:
        self.restarts[i] += 1
        self.restart_log.append({"runner": i, "restart": self.restarts[i], "max_restarts": self.max_restarts,
                                 "cause": _last_line(error), "time": time.time()})

    def _give_up(self, i: int, error: BaseException) -> BaseException:
        """The error to raise when runner i fails and may not be restarted."""
        if self.restart_failed and isinstance(error, RunnerError):
            return error.gave_up(self.restarts[i])
        return error

    def runner_kwargs(self, i: int) -> dict:
        first, count = self.splits[i]
        return dict(arena_config=self.arena_config, arena_count=count, first_arena=first, seed=self.seed,
                    policy_config=self.policy_config, rollout_length=self.rollout_length, runner_id=i)

    # Backend hooks: `_begin` sends `method` with args[i] to the runners `only` (default all)
    # without waiting and returns a handle; `_finish(handle)` waits for the results (in order).
    def _begin(self, method: str, args: list[tuple], only: list[int] | None = None):
        if self.closed:
            raise RuntimeError("the runner group is closed")
        return method, args, only

    def _finish(self, handle) -> list:
        return self._call_now(*handle)

    def _call_now(self, method: str, args: list[tuple], only: list[int] | None = None) -> list:
        raise NotImplementedError

    def _call_all(self, method: str, args: list[tuple], only: list[int] | None = None) -> list:
        if self._in_flight is not None:
            raise RuntimeError(f"cannot call {method!r} while a sample is in flight; call sample_wait() first")
        return self._finish(self._begin(method, args, only))

    def sample_all(self) -> list[dict]:
        """Every runner samples one rollout into `buffers`; returns their info dicts (runner order)."""
        return self._call_all("sample", [()] * self.num_env_runners)

    def sample_start(self) -> None:
        """Starts one rollout on every runner and returns at once (process and ray backends:
        the runners sample while the caller works; inline: the sample runs in `sample_wait`).
        `buffers` must not be read, nor the runners called, until `sample_wait()` returns."""
        if self._in_flight is not None:
            raise RuntimeError("a sample is already in flight; call sample_wait() first")
        self._in_flight = self._begin("sample", [()] * self.num_env_runners)

    def sample_wait(self) -> list[dict]:
        """Waits for the rollout `sample_start` began; returns the info dicts like `sample_all`."""
        if self._in_flight is None:
            raise RuntimeError("no sample in flight; call sample_start() first")
        handle, self._in_flight = self._in_flight, None
        return self._finish(handle)

    @property
    def sampling(self) -> bool:
        """True between `sample_start()` and `sample_wait()`."""
        return self._in_flight is not None

    def push_weights(self, weights, version: int) -> None:
        """Sends the policy (module, state dict or flat array) to every runner, tagged `version`."""
        flat = flatten_weights(weights)
        if flat.size != self.param_count:
            raise ValueError(f"weights must have {self.param_count} parameters, got {flat.size}")
        self._last_weights = flat.copy()
        self._push(flat, int(version))
        self.weights_version = int(version)

    def _push(self, flat: np.ndarray, version: int) -> None:
        self._call_all("set_weights", [(flat, version)] * self.num_env_runners)

    def get_states(self) -> list[dict]:
        """Every runner's `get_state()` (for checkpoints)."""
        return self._call_all("get_state", [()] * self.num_env_runners)

    def set_states(self, states: list[dict]) -> None:
        if len(states) != self.num_env_runners:
            raise ValueError(f"got {len(states)} runner states for {self.num_env_runners} runners")
        self._call_all("set_state", [(s,) for s in states])

    def evaluate(self, steps: int = 1000, arena_count: int | None = None, seed: int | None = None,
                 greedy: bool = False) -> dict:
        """Per-arena metrics of `arena_count` evaluation arenas (default: as many as training) of
        evaluation seed `seed` (default: the training seed), split among the runners like
        training arenas; arrays are in global arena order, identical to one
        `warp_het.rl.evaluation.evaluate_policy` over all of them."""
        arena_count = self.arena_count if arena_count is None else arena_count
        _check_int("arena_count", arena_count)
        seed = self.seed if seed is None else seed
        n = min(self.num_env_runners, arena_count)
        splits = split_arenas(arena_count, n) + [(0, 0)] * (self.num_env_runners - n)
        args = [(steps, count, first, seed, greedy) for first, count in splits]
        results = self._call_all("evaluate", args, only=list(range(n)))
        out = {key: np.concatenate([r[key] for r in results]) for key in results[0] if key != "time_s"}
        out["time_s"] = max(float(r["time_s"]) for r in results)
        return out

    def close(self) -> None:
        self.closed = True

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


class InlineRunnerGroup(RunnerGroup):
    """Runners in this process, stepped one after the other."""

    backend = "inline"

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.buffers = RolloutBuffers.allocate(self.layout)
        self.runners = [self.runner_class(**self.runner_kwargs(i), buffers=self.buffers.row_view(*self.row_ranges[i]))
                        for i in range(self.num_env_runners)]

    def _call_now(self, method, args, only=None):
        ids = range(self.num_env_runners) if only is None else only
        if self.closed:
            raise RuntimeError("the runner group is closed")
        out = []
        threads = torch.get_num_threads()
        torch.set_num_threads(1)  # like a runner process: inline and process samples agree bit for bit
        try:
            for i in ids:
                try:
                    out.append(getattr(self.runners[i], method)(*args[i]))
                except Exception as error:
                    raise RunnerError(i, f"{method} raised {type(error).__name__}: {error}",
                                      traceback.format_exc()) from error
        finally:
            torch.set_num_threads(threads)
        return out

    def close(self):
        if not self.closed:
            for runner in self.runners:
                runner.close()
        super().close()


# Process backend --------------------------------------------------------------------------
def _runner_main(conn, runner_class, kwargs, weights_name, param_count):
    """Entry point of a runner process: build the runner, then serve commands until told to stop.

    Stop signals are the learner's to handle (it saves the runners' states first). If the
    learner dies (its pipe closes, or a reply cannot be sent), the runner exits quietly and, as
    the last one with the learner's segment names, removes them from /dev/shm.
    """
    ignore_stop_signals()
    keep_freed_memory()
    parent_pid = os.getppid()
    segment_names = [weights_name] + ([kwargs["buffers"].name] if isinstance(kwargs.get("buffers"),
                                                                             SharedBufferSpec) else [])

    def reply(message) -> bool:
        try:
            conn.send(message)
            return True
        except (OSError, EOFError):  # BrokenPipeError: the learner is gone
            return False

    runner = weights = flat = None
    orphaned = False
    try:
        try:
            runner = runner_class(**kwargs)
            weights = attach_segment(weights_name)
            flat = np.frombuffer(weights.buf, np.float32, count=param_count)
        except BaseException:
            orphaned = not reply(("error", traceback.format_exc()))
            return
        orphaned = not reply(("ok", os.getpid()))
        while not orphaned:
            try:
                method, args = conn.recv()
            except (EOFError, OSError):
                orphaned = True
                break
            if method == "close":
                break
            try:
                if method == "set_weights":
                    result = runner.set_weights(flat, *args)
                else:
                    result = getattr(runner, method)(*args)
                orphaned = not reply(("ok", result))
            except BaseException:
                orphaned = not reply(("error", traceback.format_exc()))
    finally:
        flat = None
        try:
            if runner is not None:
                runner.close()
            if weights is not None:
                weights.close()
        except BaseException:
            pass
        conn.close()
        if orphaned and _parent_died(parent_pid):  # the learner died: nobody else will clean up
            for name in segment_names:
                unlink_name(name)
        # Skip interpreter teardown (torch + warp take seconds); nothing is left to flush but stdio.
        try:
            sys.stdout.flush()
            sys.stderr.flush()
        finally:
            os._exit(0)


def _parent_died(parent_pid: int, wait_s: float = 5.0) -> bool:
    """True once this process has been re-parented (its parent exited). A dying parent's pipes
    close before the kernel re-parents its children, so wait a moment for that to show."""
    deadline = time.monotonic() + wait_s
    while os.getppid() == parent_pid:
        if time.monotonic() > deadline:
            return False
        time.sleep(0.01)
    return True


def _cleanup_processes(processes, conns, segments):
    """Stops runner processes and removes shared segments; safe to call twice (finalizer)."""
    for conn in conns:
        if conn is not None:
            try:
                conn.send(("close", ()))
            except Exception:
                pass
    deadline = time.monotonic() + 5.0
    for proc in processes:
        if proc is not None:
            proc.join(max(0.0, deadline - time.monotonic()))
    for proc in processes:
        if proc is not None and proc.is_alive():
            proc.terminate()
            proc.join(1.0)
        if proc is not None and proc.is_alive():
            proc.kill()
            proc.join(1.0)
    for conn in conns:
        if conn is not None:
            conn.close()
    for segment in segments:
        segment.unlink()
    processes.clear()
    conns.clear()
    segments.clear()


class ProcessRunnerGroup(RunnerGroup):
    """One spawned process per runner; rollouts and weights in shared memory, commands on pipes."""

    backend = "process"

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self._ctx = get_context("spawn")
        self._processes, self._conns, self._segments = [], [], []
        self._finalizer = weakref.finalize(self, _cleanup_processes, self._processes, self._conns, self._segments)
        try:
            self.buffers = RolloutBuffers.create_shared(self.layout)
            self._segments.append(self.buffers)
            self._weights_shm = create_segment(self.param_count * 4)
            self._segments.append(_Segment(self._weights_shm))
            self._weights = np.frombuffer(self._weights_shm.buf, np.float32, count=self.param_count)
            warm_kernel_cache(self.arena_config)
            sweep_stale_segments()  # what a SIGKILL of an earlier process group left in /dev/shm
            for i in range(self.num_env_runners):
                self._processes.append(None)
                self._conns.append(None)
                self._start(i)
            for i in range(self.num_env_runners):
                self._receive(i, "start", time.monotonic() + max(self.timeout_s, START_TIMEOUT_S))
        except BaseException:
            self.close()
            raise

    @property
    def pids(self) -> list[int]:
        return [proc.pid for proc in self._processes]

    @property
    def segment_names(self) -> list[str]:
        return [self.buffers.shm.name, self._weights_shm.name]

    def _start(self, i: int) -> None:
        parent, child = self._ctx.Pipe()
        kwargs = self.runner_kwargs(i)
        kwargs["buffers"] = SharedBufferSpec(self.buffers.shm.name, self.layout, *self.row_ranges[i])
        kwargs["torch_threads"] = 1
        proc = self._ctx.Process(target=_runner_main, name=f"warp-het-runner-{i}", daemon=True,
                                 args=(child, self.runner_class, kwargs, self._weights_shm.name, self.param_count))
        proc.start()
        child.close()
        self._processes[i], self._conns[i] = proc, parent

    def _receive(self, i: int, method: str, deadline: float):
        """Waits for runner i's answer to `method`; raises RunnerError / TimeoutError."""
        conn, proc = self._conns[i], self._processes[i]
        while True:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise TimeoutError(f"env runner {i} (pid {proc.pid}) did not answer {method!r} within "
                                   f"{self.timeout_s:g} s (timeout_s)")
            try:
                if conn.poll(min(remaining, 0.25)):
                    status, payload = conn.recv()
                    break
            except (EOFError, OSError):
                proc.join(1.0)
                raise RunnerError(i, f"process {proc.pid} died during {method!r} with exit code "
                                  f"{proc.exitcode}{_signal_name(proc.exitcode)}") from None
            if not proc.is_alive() and not conn.poll(0):
                raise RunnerError(i, f"process {proc.pid} died during {method!r} with exit code "
                                  f"{proc.exitcode}{_signal_name(proc.exitcode)}")
        if status == "error":
            raise RunnerError(i, f"{method!r} raised in the runner process", payload)
        return payload

    def _begin(self, method, args, only=None):
        if self.closed:
            raise RuntimeError("the runner group is closed")
        ids = list(range(self.num_env_runners)) if only is None else list(only)
        sent = []
        try:
            for i in ids:
                self._send(i, method, args[i])
                sent.append(i)
        except KeyboardInterrupt:
            self._drain(method, sent)
            raise
        except BaseException:
            self.close()
            raise
        return method, args, ids, time.monotonic() + self.timeout_s

    def _finish(self, handle):
        method, args, ids, deadline = handle
        results = {}
        pending = list(ids)
        try:
            while pending:
                i = pending[0]
                try:
                    results[i] = self._receive(i, method, deadline)
                except (RunnerError, TimeoutError) as error:
                    if not self._may_restart(i):
                        raise self._give_up(i, error) from None
                    self._restart(i, error)
                    self._send(i, method, args[i])
                    deadline = max(deadline, time.monotonic() + self.timeout_s)
                    continue
                pending.pop(0)
        except KeyboardInterrupt:
            self._drain(method, pending)
            raise
        except BaseException:
            self.close()
            raise
        return [results[i] for i in ids]

    def _drain(self, method, ids):
        """After Ctrl-C: lets runners `ids` finish `method`, so the group stays consistent."""
        with shielded():
            try:
                deadline = time.monotonic() + self.timeout_s
                for i in ids:
                    self._receive(i, method, deadline)
            except BaseException:
                self.close()

    def _send(self, i, method, args):
        if method == "set_weights":
            flat, version = args
            if flat is not self._weights:
                np.copyto(self._weights, flat)
            args = (version,)
        try:
            self._conns[i].send((method, args))
        except (OSError, BrokenPipeError) as error:
            proc = self._processes[i]
            proc.join(1.0)
            failure = RunnerError(i, f"process {proc.pid} cannot be sent {method!r} ({error}); exit code "
                                     f"{proc.exitcode}{_signal_name(proc.exitcode)}")
            if not self._may_restart(i):
                raise self._give_up(i, failure) from None
            self._restart(i, failure)
            self._conns[i].send((method, args))

    def _restart(self, i: int, error: BaseException) -> None:
        """Replaces runner i by a fresh process (new arenas, the latest weights)."""
        self._note_restart(i, error)
        proc = self._processes[i]
        if proc.is_alive():
            proc.kill()
        proc.join(2.0)
        self._conns[i].close()
        self._start(i)
        self._receive(i, "start", time.monotonic() + max(self.timeout_s, START_TIMEOUT_S))
        if self._last_weights is not None:
            self._conns[i].send(("set_weights", (self.weights_version,)))
            self._receive(i, "set_weights", time.monotonic() + self.timeout_s)

    def close(self):
        if not self.closed:
            self.closed = True
            self._weights = None
            self._finalizer()


class _Segment:
    """Adapter so a bare SharedMemory can sit in the cleanup list beside RolloutBuffers."""

    def __init__(self, shm):
        self.shm = shm

    def unlink(self):
        try:
            self.shm.close()
        except BufferError:
            pass
        try:
            self.shm.unlink()
        except FileNotFoundError:
            pass


def _first_line(error: BaseException) -> str:
    lines = [line.strip() for line in str(error).splitlines() if line.strip()]
    return lines[0][:200] if lines else type(error).__name__


def _signal_name(exitcode) -> str:
    if exitcode is not None and exitcode < 0:
        try:
            return f" (killed by {signal.Signals(-exitcode).name})"
        except ValueError:
            pass
    return ""


# Ray backend ------------------------------------------------------------------------------
class RayRunnerGroup(RunnerGroup):
    """Runners as Ray actors (`ray.remote(num_cpus=1)(EnvRunner)`); needs the [ray] extra.

    Uses the running Ray (e.g. `ray.init(address=...)` for a cluster) or starts a local one,
    which `close()` then shuts down.
    """

    backend = "ray"

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        try:
            import ray
        except ImportError as error:
            raise ImportError("backend='ray' needs Ray: pip install 'warp-het[ray]'") from error
        self._ray = ray
        self._started_ray = False
        if not ray.is_initialized():
            ray.init(num_cpus=max(os.cpu_count() or 1, self.num_env_runners), include_dashboard=False,
                     log_to_driver=False)
            self._started_ray = True
        self.buffers = RolloutBuffers.allocate(self.layout)
        self._actor_class = ray.remote(num_cpus=1)(self.runner_class)
        self.actors = [self._new_actor(i) for i in range(self.num_env_runners)]
        try:
            self._call_all("ping", [()] * self.num_env_runners)
        except BaseException:
            self.close()
            raise

    def _new_actor(self, i: int):
        return self._actor_class.remote(**self.runner_kwargs(i), torch_threads=1)

    def _restart(self, i: int, error: BaseException) -> None:
        """Replaces actor i by a fresh one (new arenas, the latest weights)."""
        ray = self._ray
        self._note_restart(i, error)
        try:
            ray.kill(self.actors[i])
        except Exception:
            pass
        self.actors[i] = self._new_actor(i)
        if self._last_weights is not None:
            ray.get(self.actors[i].set_weights.remote(self._last_weights, self.weights_version),
                    timeout=max(self.timeout_s, START_TIMEOUT_S))
        else:
            ray.get(self.actors[i].ping.remote(), timeout=max(self.timeout_s, START_TIMEOUT_S))

    def _invoke(self, i, method, args):
        if method == "sample":
            return self.actors[i].sample.remote(return_buffers=True)
        return getattr(self.actors[i], method).remote(*args)

    def _begin(self, method, args, only=None):
        ray = self._ray
        if self.closed:
            raise RuntimeError("the runner group is closed")
        ids = list(range(self.num_env_runners)) if only is None else list(only)
        if method == "set_weights":
            ref = ray.put(args[ids[0]][0])
            args = {i: (ref, args[i][1]) for i in ids}
        return method, ids, {i: self._invoke(i, method, args[i]) for i in ids}, args

    def _finish(self, handle):
        ray = self._ray
        method, ids, refs, args = handle
        results = {}
        deadline = time.monotonic() + self.timeout_s
        pending = list(ids)
        while pending:
            i = pending[0]
            try:
                results[i] = ray.get(refs[i], timeout=max(0.0, deadline - time.monotonic()))
                pending.pop(0)
                continue
            except ray.exceptions.GetTimeoutError:
                error = TimeoutError(f"env runner {i} (ray actor) did not answer {method!r} within "
                                     f"{self.timeout_s:g} s (timeout_s)")
            except ray.exceptions.RayActorError as caught:
                error = RunnerError(i, f"ray actor died during {method!r} ({_first_line(caught)})", str(caught))
            except ray.exceptions.RayTaskError as caught:
                error = RunnerError(i, f"{method!r} raised in the ray actor", str(caught))
            if not self._may_restart(i):
                self.close()
                raise self._give_up(i, error) from None
            try:
                self._restart(i, error)
            except BaseException:
                self.close()
                raise
            refs[i] = self._invoke(i, method, args[i])
            deadline = max(deadline, time.monotonic() + self.timeout_s)
        if method == "sample":
            for i in ids:
                view = self.buffers.row_view(*self.row_ranges[i])
                for name, array in results[i].pop("buffers").items():
                    np.copyto(getattr(view, name), array)
        return [results[i] for i in ids]

    def close(self):
        if not self.closed:
            self.closed = True
            for actor in getattr(self, "actors", []):
                try:
                    self._ray.kill(actor)
                except Exception:
                    pass
            self.actors = []
            if self._started_ray:
                self._ray.shutdown()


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
