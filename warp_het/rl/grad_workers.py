"""Data-parallel PPO gradients: each minibatch split over the learner and helper processes.

`Learner(..., workers=2)` computes the first part of every minibatch's gradient itself and
sends the rest to helper processes (one torch thread each), then sums the parts in a fixed
order and takes the Adam step alone. On a 2-core CPU two single-threaded processes are about
30% faster than one process with two OpenMP threads, and they meet once per minibatch instead
of at every tensor op, so a busy shared machine (a preempted thread stalls every OpenMP barrier)
slows them far less. Helpers are stateless: the batch, the shuffle order, the normalised
advantages and the current parameters reach them through shared memory before each command.

Pure torch (never imports warp).
"""

from __future__ import annotations

import os
import sys
import time
import traceback
import weakref
from multiprocessing import get_context

import numpy as np
import torch

from warp_het.rl.memory import keep_freed_memory
from warp_het.rl.policy import PolicyConfig, SharedPolicy
from warp_het.shm import Segment, attach_segment, create_segment, sweep_stale_segments
from warp_het.signals import ignore_stop_signals

# Seconds a helper may take to start (import torch) or to answer one minibatch.
START_TIMEOUT_S = 300.0
REPLY_TIMEOUT_S = 600.0
_ALIGN = 64


def _batch_fields(size: int, obs_dim: int):
    """(name, torch dtype, shape, byte offset) of the shared batch segment, and its size."""
    spec = [("obs", torch.float32, (size, obs_dim)), ("actions", torch.int64, (size,)),
            ("logprobs", torch.float32, (size,)), ("values", torch.float32, (size,)),
            ("returns", torch.float32, (size,)), ("order", torch.int64, (size,)),
            ("advantages", torch.float32, (size,))]
    out, offset = [], 0
    for name, dtype, shape in spec:
        out.append((name, dtype, shape, offset))
        nbytes = int(np.prod(shape)) * torch.empty((), dtype=dtype).element_size()
        offset += -(-nbytes // _ALIGN) * _ALIGN
    return out, max(offset, 1)


def _views(shm: Segment, size: int, obs_dim: int) -> dict[str, torch.Tensor]:
    fields, _ = _batch_fields(size, obs_dim)
    out = {}
    for name, dtype, shape, offset in fields:
        np_dtype = {torch.float32: np.float32, torch.int64: np.int64}[dtype]
        array = np.frombuffer(shm.buf, dtype=np_dtype, count=int(np.prod(shape)), offset=offset).reshape(shape)
        out[name] = torch.from_numpy(array)
    return out


def _worker_main(conn, obs_dim: int, policy_config: PolicyConfig, settings, params_name: str, param_count: int,
                 slot: int) -> None:
    """A helper: serves ("attach", name, size) and ("grad", start, lo, hi, minibatch_size, where)."""
    ignore_stop_signals()  # the learner handles the stop; a helper exits when its pipe closes
    keep_freed_memory()
    torch.set_num_threads(1)
    from warp_het.rl.ppo import backward_rows

    params_shm = attach_segment(params_name)
    flat = torch.from_numpy(np.frombuffer(params_shm.buf, np.float32, count=(slot + 1) * param_count)
                            .reshape(slot + 1, param_count))
    policy = SharedPolicy(obs_dim, policy_config)
    params = list(policy.parameters())
    batch_shm, batch, external_shm = None, None, {}
    conn.send(("ok", None))
    try:
        while True:
            try:
                message = conn.recv()
            except (EOFError, OSError):
                break
            if message[0] == "close":
                break
            try:
                if message[0] == "attach":
                    _, name, size, external = message
                    batch = None
                    if batch_shm is None or batch_shm.name != name:
                        batch_shm = attach_segment(name)  # the old mapping goes with its views
                    batch = _views(batch_shm, size, obs_dim)
                    if external is not None:  # fields the caller already keeps in shared memory
                        ext_name, ext_fields = external
                        if ext_name not in external_shm:
                            external_shm[ext_name] = attach_segment(ext_name)
                        buf = external_shm[ext_name].buf
                        for key, (offset, shape, dtype) in ext_fields.items():
                            array = np.frombuffer(buf, dtype=np.dtype(dtype), count=int(np.prod(shape)), offset=offset)
                            batch[key] = torch.from_numpy(array.reshape(shape))
                    conn.send(("ok", None))
                    continue
                _, start, lo, hi, minibatch_size, where = message
                with torch.no_grad():
                    offset = 0
                    for param in params:
                        param.copy_(flat[0, offset:offset + param.numel()].view_as(param))
                        offset += param.numel()
                for param in params:
                    param.grad = None
                rows = batch["order"][start + lo:start + hi]
                parts = backward_rows(policy, batch, rows, batch["advantages"][lo:hi], settings, minibatch_size,
                                      where)
                offset = 0
                for param in params:
                    grad = flat[slot, offset:offset + param.numel()]
                    if param.grad is None:
                        grad.zero_()
                    else:
                        grad.copy_(param.grad.reshape(-1))
                    offset += param.numel()
                conn.send(("ok", parts))
            except (BrokenPipeError, ConnectionResetError):  # the learner is gone: exit quietly
                break
            except FloatingPointError as error:
                conn.send(("nan", str(error)))
            except BaseException:
                conn.send(("error", traceback.format_exc()))
    except (BrokenPipeError, ConnectionResetError):
        pass
    finally:
        conn.close()
    # Mappings go with the process; skip interpreter teardown (seconds with torch loaded).
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(0)


def _cleanup(processes, conns, segments):
    for conn in conns:
        try:
            conn.send(("close",))
        except Exception:
            pass
    deadline = time.monotonic() + 5.0
    for proc in processes:
        proc.join(max(0.0, deadline - time.monotonic()))
        if proc.is_alive():
            proc.kill()
            proc.join(1.0)
    for conn in conns:
        conn.close()
    for shm in segments:
        try:
            shm.close()
        except BufferError:
            pass
        try:
            shm.unlink()
        except FileNotFoundError:
            pass
    processes.clear()
    conns.clear()
    segments.clear()


class GradientWorkers:
    """`count` helper processes computing parts of each minibatch's gradient (see module doc)."""

    def __init__(self, count: int, policy: SharedPolicy, settings) -> None:
        self.count = count
        self.settings = settings
        self.obs_dim = policy.obs_dim
        self.param_count = sum(p.numel() for p in policy.parameters())
        self._ctx = get_context("spawn")
        self._processes, self._conns, self._segments = [], [], []
        self._finalizer = weakref.finalize(self, _cleanup, self._processes, self._conns, self._segments)
        sweep_stale_segments()  # what a SIGKILL of an earlier process group left in /dev/shm
        # Row 0: the current parameters; row k: helper k's gradient.
        self._params_shm = create_segment((count + 1) * self.param_count * 4)
        self._segments.append(self._params_shm)
        self._flat = torch.from_numpy(np.frombuffer(self._params_shm.buf, np.float32,
                                                    count=(count + 1) * self.param_count)
                                      .reshape(count + 1, self.param_count))
        self._batch_shm, self._batch, self._size, self._attached = None, None, 0, None
        self._ready = False
        try:
            for slot in range(1, count + 1):
                parent, child = self._ctx.Pipe()
                proc = self._ctx.Process(target=_worker_main, name=f"warp-het-grad-{slot}", daemon=True,
                                         args=(child, self.obs_dim, policy.config, settings, self._params_shm.name,
                                               self.param_count, slot))
                proc.start()
                child.close()
                self._processes.append(proc)
                self._conns.append(parent)
        except BaseException:
            self.close()
            raise

    @property
    def pids(self) -> list[int]:
        return [proc.pid for proc in self._processes]

    @property
    def closed(self) -> bool:
        return not self._processes

    def _receive(self, k: int, what: str, timeout: float):
        conn, proc = self._conns[k], self._processes[k]
        deadline = time.monotonic() + timeout
        while True:
            try:
                if conn.poll(min(1.0, max(0.0, deadline - time.monotonic()))):
                    status, payload = conn.recv()
                    break
            except (EOFError, OSError):
                proc.join(1.0)
                self.close()
                raise RuntimeError(f"gradient worker {k + 1} (pid {proc.pid}) died during {what} "
                                   f"with exit code {proc.exitcode}") from None
            if not proc.is_alive() and not conn.poll(0):
                self.close()
                raise RuntimeError(f"gradient worker {k + 1} (pid {proc.pid}) died during {what} "
                                   f"with exit code {proc.exitcode}")
            if time.monotonic() >= deadline:
                self.close()
                raise TimeoutError(f"gradient worker {k + 1} (pid {proc.pid}) did not answer {what} "
                                   f"within {timeout:g} s")
        if status == "nan":
            raise FloatingPointError(payload)
        if status == "error":
            self.close()
            raise RuntimeError(f"gradient worker {k + 1} failed during {what}:\n{payload}")
        return payload

    def _send(self, k: int, message: tuple, what: str) -> None:
        try:
            self._conns[k].send(message)
        except (OSError, BrokenPipeError):
            proc = self._processes[k]
            proc.join(1.0)
            self.close()
            raise RuntimeError(f"gradient worker {k + 1} (pid {proc.pid}) died before {what} "
                               f"with exit code {proc.exitcode}") from None

    def _wait_ready(self) -> None:
        if not self._ready:
            for k in range(self.count):
                self._receive(k, "start-up", START_TIMEOUT_S)
            self._ready = True

    def load_batch(self, batch: dict[str, torch.Tensor], shared: tuple | None = None) -> None:
        """Makes the batch (all but advantages) readable by the helpers: copied into their
        segment, except the fields `shared` = (segment name, {key: (byte offset, shape, dtype)})
        says already live in shared memory (then read in place)."""
        if not self._processes:
            raise RuntimeError("the gradient workers are closed")
        self._wait_ready()
        size = batch["obs"].shape[0]
        if size != self._size:
            self._batch = None
            if self._batch_shm is not None:
                self._segments.remove(self._batch_shm)
                _cleanup([], [], [self._batch_shm])
            _, nbytes = _batch_fields(size, self.obs_dim)
            self._batch_shm = create_segment(nbytes)
            self._segments.append(self._batch_shm)
            self._batch = _views(self._batch_shm, size, self.obs_dim)
            self._size = size
            self._attached = None
        if (size, shared) != self._attached:
            for k in range(self.count):
                self._send(k, ("attach", self._batch_shm.name, size, shared), "attach")
            for k in range(self.count):
                self._receive(k, "attach", REPLY_TIMEOUT_S)
            self._attached = (size, shared)
        in_place = set(shared[1]) if shared is not None else set()
        for key in ("obs", "actions", "logprobs", "values", "returns"):
            if key not in in_place:
                self._batch[key].copy_(batch[key])

    def set_order(self, order: torch.Tensor) -> None:
        self._batch["order"].copy_(order)

    def backward(self, policy: SharedPolicy, batch: dict[str, torch.Tensor], start: int, idx: torch.Tensor,
                 advantages: torch.Tensor, where: str) -> dict[str, float]:
        """Gradient of the minibatch order[start:start + len(idx)] into policy's .grad; its stats."""
        from warp_het.rl.ppo import backward_rows

        size = idx.numel()
        parts_count = self.count + 1
        bounds = [size * k // parts_count for k in range(parts_count + 1)]
        self._batch["advantages"][:size].copy_(advantages)
        params = list(policy.parameters())
        with torch.no_grad():
            torch.cat([p.detach().reshape(-1) for p in params], out=self._flat[0])
        for k in range(self.count):
            self._send(k, ("grad", start, bounds[k + 1], bounds[k + 2], size, where), "a gradient")
        error = None
        try:
            parts = backward_rows(policy, batch, idx[:bounds[1]], advantages[:bounds[1]], self.settings, size, where)
        except FloatingPointError as caught:  # collect the helpers' answers first, then raise
            error, parts = caught, {}
        except BaseException:  # e.g. Ctrl-C: drain the helpers' answers so the protocol stays in step
            try:
                for k in range(self.count):
                    try:
                        self._receive(k, "a gradient", REPLY_TIMEOUT_S)
                    except FloatingPointError:
                        pass
            except BaseException:
                self.close()
            raise
        replies = []
        for k in range(self.count):
            try:
                replies.append(self._receive(k, "a gradient", REPLY_TIMEOUT_S))
            except FloatingPointError as caught:
                error = error or caught
            except KeyboardInterrupt:
                self.close()  # answers still pending: these workers cannot be used again
                raise
        if error is not None:
            raise error
        with torch.no_grad():
            for k, reply in enumerate(replies):
                offset = 0
                for param in params:
                    part = self._flat[k + 1, offset:offset + param.numel()].view_as(param)
                    if param.grad is None:
                        param.grad = part.clone()
                    else:
                        param.grad.add_(part)
                    offset += param.numel()
                for key, value in reply.items():
                    parts[key] = parts.get(key, 0.0) + value
        return parts

    def close(self) -> None:
        self._batch = None
        self._flat = None
        self._finalizer()
