"""RunnerGroup: the learner's handle on the runners of one backend, covering arenas [0, arena_count).

A group splits the arenas among `num_env_runners` runners (`split_arenas`), calls their methods
(`_begin` sends, `_finish` waits: the backends implement these two), keeps the weights version
and the restart policy: a runner that raises, dies or times out is replaced up to
`max_restarts` times (each restart in `restart_log`) before the group gives up with one
`RunnerError`.
"""

from __future__ import annotations

import time

import numpy as np

from warp_het.rl.policy import PolicyConfig, SharedPolicy
from warp_het.sim.config import ArenaConfig
from warp_het.training.config import RunnerSettings
from warp_het.training.runners.buffers import BufferLayout
from warp_het.training.runners.runner import EnvRunner, flatten_weights
from warp_het.validation import check_int

__all__ = ["RunnerError", "RunnerGroup", "split_arenas", "warm_kernel_cache"]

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


def split_arenas(arena_count: int, runner_count: int) -> list[tuple[int, int]]:
    """(first_arena, count) per runner: contiguous, as even as possible."""
    base, extra = divmod(arena_count, runner_count)
    out, first = [], 0
    for i in range(runner_count):
        count = base + (i < extra)
        out.append((first, count))
        first += count
    return out


def warm_kernel_cache(arena_config: ArenaConfig) -> None:
    """Compiles (or loads) every Warp kernel once in this process, so runner processes only load."""
    from warp_het.sim.arena import ArenaBatch

    batch = ArenaBatch(arena_config, 1)
    batch.reset()
    batch.step(np.zeros(batch.rows, np.int32))


class RunnerGroup:
    """Runners of one backend covering arenas [0, arena_count); the learner's handle on them.

    `buffers` is the whole rollout, [T, arena_count * robot_count, ...], runner i owning rows
    [row_start_i, row_stop_i). `settings` (a checked `RunnerSettings`) gives the runner count,
    rollout length, timeout and restart policy. Use as a context manager or call `close()`.
    """

    backend = "?"

    def __init__(self, arena_config: ArenaConfig, arena_count: int, settings: RunnerSettings, seed: int = 0,
                 policy_config: PolicyConfig = PolicyConfig(), runner_class=EnvRunner):
        if not isinstance(arena_config, ArenaConfig):
            raise ValueError(f"arena_config must be an ArenaConfig, got {type(arena_config).__name__}")
        check_int("arena_count", arena_count, 1)
        if settings.num_env_runners > arena_count:
            raise ValueError(f"num_env_runners ({settings.num_env_runners}) must not exceed arena_count "
                             f"({arena_count}): every runner needs at least one arena")
        self.arena_config = arena_config
        self.arena_count = int(arena_count)
        self.num_env_runners = settings.num_env_runners
        self.seed = int(seed)
        self.policy_config = policy_config
        self.rollout_length = settings.rollout_length
        self.timeout_s = float(settings.timeout_s)
        self.restart_failed = settings.restart_failed
        self.max_restarts = settings.max_restarts
        self.runner_class = runner_class
        self.restarts = [0] * self.num_env_runners
        self.restart_log: list[dict] = []
        """One entry per restart: runner, restart number, the failure that caused it, time."""
        robots = arena_config.robot_count
        self.splits = split_arenas(self.arena_count, self.num_env_runners)
        self.row_ranges = [(first * robots, (first + count) * robots) for first, count in self.splits]
        self.layout = BufferLayout(self.rollout_length, self.arena_count * robots, arena_config.obs_layout.width)
        self.param_count = sum(p.numel() for p in SharedPolicy(arena_config.obs_layout, policy_config).parameters())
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
        `warp_het.training.evaluation.evaluate_policy` over all of them."""
        arena_count = self.arena_count if arena_count is None else arena_count
        check_int("arena_count", arena_count, 1)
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
