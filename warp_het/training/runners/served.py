"""The served-process protocol: a spawned child that serves one object's methods over a pipe.

Every helper process of warp-het (today: the process backend's env runners) is one
`ServedProcess`. The protocol, both sides:

- start: the parent spawns `serve(conn, build, ...)`; the child builds its object
  (`build()`) and answers ("ok", pid) or ("error", traceback);
- a call: the parent sends (method, args); the child answers ("ok", result) or ("error",
  traceback); ("close", ()) ends the loop;
- deadlines: `receive` waits until a deadline and raises `TimeoutError` naming the process
  and the method; a child that dies is `ChildDied`, with its exit code and the signal that
  killed it; a child that raised is `ChildFailed`, with its traceback;
- stop signals are the parent's to handle: the child ignores SIGINT/SIGTERM/SIGHUP, so the
  parent can still use it while it saves a checkpoint;
- clean-up: the parent stops its children with `stop_all` (close message, then terminate,
  then kill; safe from a `weakref.finalize`); a child whose parent died exits quietly and
  removes the parent's shared-memory segments it was given (nobody else will), and skips
  interpreter teardown (torch + warp take seconds to tear down, and nothing is left to flush).
"""

from __future__ import annotations

import os
import signal
import sys
import time
import traceback

from warp_het.shm import unlink_name
from warp_het.signals import ignore_stop_signals

__all__ = ["ChildDied", "ChildFailed", "ServedProcess", "serve", "stop_all"]


class ChildDied(RuntimeError):
    """The child process is gone (its pipe closed or it exited)."""


class ChildFailed(RuntimeError):
    """The child raised; `remote_traceback` is its traceback."""

    def __init__(self, message: str, remote_traceback: str):
        super().__init__(message)
        self.remote_traceback = remote_traceback


def exit_description(exitcode) -> str:
    """"exit code -9 (killed by SIGKILL)" and the like."""
    text = f"exit code {exitcode}"
    if exitcode is not None and exitcode < 0:
        try:
            text += f" (killed by {signal.Signals(-exitcode).name})"
        except ValueError:
            pass
    return text


# ------------------------------------------------------------------------------- child side
def serve(conn, build, segment_names: tuple[str, ...] = (), before=None) -> None:
    """Entry point of a served child: `before()` (process set-up), `obj = build()`, then answer
    calls of `obj`'s methods until ("close", ()) or until the parent is gone."""
    ignore_stop_signals()
    if before is not None:
        before()
    parent_pid = os.getppid()

    def reply(message) -> bool:
        try:
            conn.send(message)
            return True
        except (OSError, EOFError):  # BrokenPipeError: the parent is gone
            return False

    obj = None
    orphaned = False
    try:
        try:
            obj = build()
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
                orphaned = not reply(("ok", getattr(obj, method)(*args)))
            except BaseException:
                orphaned = not reply(("error", traceback.format_exc()))
    finally:
        try:
            if obj is not None and hasattr(obj, "close"):
                obj.close()
        except BaseException:
            pass
        conn.close()
        if orphaned and _parent_died(parent_pid):
            for name in segment_names:
                unlink_name(name)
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


# ------------------------------------------------------------------------------- parent side
class ServedProcess:
    """The parent's handle on one served child: `send`, `receive`, `stop`."""

    def __init__(self, ctx, name: str, build, segment_names: tuple[str, ...] = (), before=None):
        parent, child = ctx.Pipe()
        self.name = name
        self.process = ctx.Process(target=serve, name=name, daemon=True,
                                   args=(child, build, tuple(segment_names), before))
        self.process.start()
        child.close()
        self.conn = parent

    @property
    def pid(self) -> int:
        return self.process.pid

    def died(self, during: str) -> ChildDied:
        self.process.join(1.0)
        return ChildDied(f"process {self.pid} died during {during!r} with "
                         f"{exit_description(self.process.exitcode)}")

    def send(self, method: str, args: tuple = ()) -> None:
        """Sends a call; `ChildDied` if the child cannot be reached."""
        try:
            self.conn.send((method, args))
        except (OSError, BrokenPipeError) as error:
            self.process.join(1.0)
            raise ChildDied(f"process {self.pid} cannot be sent {method!r} ({error}); "
                            f"{exit_description(self.process.exitcode)}") from None

    def receive(self, method: str, deadline: float, timeout_s: float):
        """The answer to `method`: its result, or `ChildFailed` / `ChildDied` / `TimeoutError`
        (after `deadline`, a `time.monotonic()` value; `timeout_s` is named in the message)."""
        conn, proc = self.conn, self.process
        while True:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise TimeoutError(f"{self.name} (pid {proc.pid}) did not answer {method!r} within "
                                   f"{timeout_s:g} s (timeout_s)")
            try:
                if conn.poll(min(remaining, 0.25)):
                    status, payload = conn.recv()
                    break
            except (EOFError, OSError):
                raise self.died(method) from None
            if not proc.is_alive() and not conn.poll(0):
                raise self.died(method)
        if status == "error":
            raise ChildFailed(f"{method!r} raised in the {self.name} process", payload)
        return payload

    def stop(self) -> None:
        stop_all([self])


def stop_all(children: list[ServedProcess | None], wait_s: float = 5.0) -> None:
    """Asks every child to close, waits up to `wait_s` in all, then terminates and kills."""
    live = [c for c in children if c is not None]
    for child in live:
        try:
            child.conn.send(("close", ()))
        except Exception:
            pass
    deadline = time.monotonic() + wait_s
    for child in live:
        child.process.join(max(0.0, deadline - time.monotonic()))
    for child in live:
        for end in (child.process.terminate, child.process.kill):
            if child.process.is_alive():
                end()
                child.process.join(1.0)
        child.conn.close()
