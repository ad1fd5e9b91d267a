"""The Ray backend: the same EnvRunner class as Ray actors, so a Ray cluster adds nodes with no code change."""

from __future__ import annotations

import os
import time

import numpy as np

from warp_het.training.runners.buffers import RolloutBuffers
from warp_het.training.runners.group import START_TIMEOUT_S, RunnerError, RunnerGroup

__all__ = ["RayRunnerGroup"]


def _first_line(error: BaseException) -> str:
    lines = [line.strip() for line in str(error).splitlines() if line.strip()]
    return lines[0][:200] if lines else type(error).__name__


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
