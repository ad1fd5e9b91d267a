"""The process backend (the default): one served process per runner, rollouts and weights in shared memory.

All runners write disjoint row ranges of ONE shared-memory segment, so the learner sees a single
[T, total_rows, ...] rollout with no copies and no per-step pickling; the weights go through a
second segment, once per iteration. Each runner is a `warp_het.training.runners.served` child.
"""

from __future__ import annotations

import functools
import time
import weakref
from multiprocessing import get_context

import numpy as np

from warp_het.rl.memory import keep_freed_memory
from warp_het.training.runners.buffers import RolloutBuffers, SharedBufferSpec
from warp_het.training.runners.group import START_TIMEOUT_S, RunnerError, RunnerGroup, warm_kernel_cache
from warp_het.training.runners.served import ChildDied, ChildFailed, ServedProcess, stop_all
from warp_het.shm import Segment, attach_segment, create_segment, sweep_stale_segments
from warp_het.signals import shielded

__all__ = ["ProcessRunnerGroup"]


class _RunnerInProcess:
    """A runner in its process; `set_weights(version)` reads the parameters from the weights segment."""

    def __init__(self, runner_class, kwargs: dict, weights_name: str, param_count: int):
        self.runner = runner_class(**kwargs)
        self._segment = attach_segment(weights_name)
        self._flat = np.frombuffer(self._segment.buf, np.float32, count=param_count)

    def set_weights(self, version: int) -> int:
        return self.runner.set_weights(self._flat, version)

    def __getattr__(self, name):
        return getattr(self.runner, name)

    def close(self) -> None:
        self._flat = None
        self.runner.close()
        self._segment.close()


def _cleanup(children: list, segments: list) -> None:
    """Stops the runner processes and removes the shared segments; safe to call twice (finalizer)."""
    stop_all(children)
    for segment in segments:
        if isinstance(segment, Segment):
            try:
                segment.close()
            except BufferError:  # a view escaped; the mapping goes away with the process
                pass
        segment.unlink()
    children.clear()
    segments.clear()


class ProcessRunnerGroup(RunnerGroup):
    """One spawned process per runner; rollouts and weights in shared memory, commands on pipes."""

    backend = "process"

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self._ctx = get_context("spawn")
        self._children: list[ServedProcess | None] = []
        self._segments: list = []
        self._finalizer = weakref.finalize(self, _cleanup, self._children, self._segments)
        try:
            self.buffers = RolloutBuffers.create_shared(self.layout)
            self._segments.append(self.buffers)
            self._weights_shm = create_segment(self.param_count * 4)
            self._segments.append(self._weights_shm)
            self._weights = np.frombuffer(self._weights_shm.buf, np.float32, count=self.param_count)
            warm_kernel_cache(self.arena_config)
            sweep_stale_segments()  # what a SIGKILL of an earlier process group left in /dev/shm
            for i in range(self.num_env_runners):
                self._children.append(None)
                self._start(i)
            for i in range(self.num_env_runners):
                self._receive(i, "start", time.monotonic() + max(self.timeout_s, START_TIMEOUT_S))
        except BaseException:
            self.close()
            raise

    @property
    def pids(self) -> list[int]:
        return [child.pid for child in self._children]

    @property
    def segment_names(self) -> list[str]:
        return [self.buffers.shm.name, self._weights_shm.name]

    def _start(self, i: int) -> None:
        kwargs = self.runner_kwargs(i)
        kwargs["buffers"] = SharedBufferSpec(self.buffers.shm.name, self.layout, *self.row_ranges[i])
        kwargs["torch_threads"] = 1
        build = functools.partial(_RunnerInProcess, self.runner_class, kwargs, self._weights_shm.name,
                                  self.param_count)
        self._children[i] = ServedProcess(self._ctx, f"env runner {i}", build,
                                          segment_names=tuple(self.segment_names), before=keep_freed_memory)

    def _receive(self, i: int, method: str, deadline: float):
        """Waits for runner i's answer to `method`; raises RunnerError / TimeoutError."""
        try:
            return self._children[i].receive(method, deadline, self.timeout_s)
        except ChildFailed as error:
            raise RunnerError(i, f"{method!r} raised in the runner process", error.remote_traceback) from None
        except ChildDied as error:
            raise RunnerError(i, str(error)) from None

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
            self._children[i].send(method, args)
        except ChildDied as error:
            failure = RunnerError(i, str(error))
            if not self._may_restart(i):
                raise self._give_up(i, failure) from None
            self._restart(i, failure)
            self._children[i].send(method, args)

    def _restart(self, i: int, error: BaseException) -> None:
        """Replaces runner i by a fresh process (new arenas, the latest weights)."""
        self._note_restart(i, error)
        old = self._children[i]
        if old.process.is_alive():
            old.process.kill()
        old.process.join(2.0)
        old.conn.close()
        self._start(i)
        self._receive(i, "start", time.monotonic() + max(self.timeout_s, START_TIMEOUT_S))
        if self._last_weights is not None:
            self._children[i].send("set_weights", (self.weights_version,))
            self._receive(i, "set_weights", time.monotonic() + self.timeout_s)

    def close(self):
        if not self.closed:
            self.closed = True
            self._weights = None
            self._finalizer()
