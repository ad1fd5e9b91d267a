"""Stop requests: SIGINT (Ctrl-C), SIGTERM (docker stop, a scheduler, systemd) and SIGHUP (a
closed terminal) all stop a run the same way, as `Interrupted` raised in the main thread.

`Interrupted` is a `KeyboardInterrupt`, so every `except KeyboardInterrupt` path (save a
checkpoint, mark the MLflow runs KILLED, print the resume command) serves all three signals.
A CLI exits with `exit_code(error)`: 128 + the signal number (130 SIGINT, 143 SIGTERM, 129
SIGHUP), as a shell reports a process killed by that signal.

While a stop is being handled (code inside `shielded()`: the checkpoint save, marking the runs
KILLED), further signals do not interrupt the clean-up (a second Ctrl-C during the save would
leave nothing to resume); they are reported on stderr. Outside it every signal raises again,
so a stop can never be lost (an exception raised inside a `__del__` or a weakref finalizer
is only printed by Python, and the next signal must still stop the run). Once
the work is finished (`StopSignals.finished()`), a late signal is ignored: there is nothing
left to save, and the run exits with its own status. Helper processes (the env runners)
call `ignore_stop_signals()`: the parent coordinates the stop, a helper exits when its
parent closes it or dies.
"""

from __future__ import annotations

import contextlib
import signal
import sys
import threading

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)


class Interrupted(KeyboardInterrupt):
    """The run was asked to stop by signal `signum`."""

    def __init__(self, signum: int):
        self.signum = int(signum)
        super().__init__(signal.Signals(self.signum).name)

    @property
    def exit_code(self) -> int:
        return 128 + self.signum


def exit_code(error: BaseException) -> int:
    """The exit status for a stop: 128 + signal (130 for a plain KeyboardInterrupt)."""
    return error.exit_code if isinstance(error, Interrupted) else 128 + signal.SIGINT


def signal_name(error: BaseException) -> str:
    return signal.Signals(error.signum).name if isinstance(error, Interrupted) else "SIGINT"


class StopSignals:
    """Context manager for a CLI's main: SIGINT, SIGTERM and SIGHUP raise `Interrupted`.

    After `finished()` the signals are ignored; on leaving, the previous handlers come back (a
    CLI's `__main__` then calls `ignore_stop_signals()`, so a signal during interpreter teardown
    cannot turn a finished run into a traceback).
    """

    def __init__(self, out=None):
        self.out = out
        self.received: list[int] = []
        self._previous: dict[int, object] = {}
        self._done = False

    def _handler(self, signum, frame):
        self.received.append(signum)
        name = signal.Signals(signum).name
        if self._done:
            return
        if _shield_depth:
            print(f"\n{name} received: already stopping (saving the checkpoint); "
                  f"SIGKILL stops at once", file=self.out or sys.stderr, flush=True)
            return
        raise Interrupted(signum)

    def __enter__(self) -> "StopSignals":
        if threading.current_thread() is threading.main_thread():
            for signum in STOP_SIGNALS:
                self._previous[signum] = signal.signal(signum, self._handler)
        return self

    def finished(self) -> None:
        """The work is done: later signals are ignored."""
        self._done = True

    def __exit__(self, *exc) -> None:
        self._done = True
        for signum, previous in self._previous.items():
            signal.signal(signum, previous)
        self._previous.clear()


_shield_depth = 0


@contextlib.contextmanager
def shielded():
    """Stop signals received inside this block are reported, not raised (clean-up after a stop)."""
    global _shield_depth
    _shield_depth += 1
    try:
        yield
    finally:
        _shield_depth -= 1


def ignore_stop_signals() -> None:
    """Stop signals are ignored from now on: in helper processes (the parent handles the stop)
    and in a CLI process whose work is done (interpreter teardown)."""
    for signum in STOP_SIGNALS:
        signal.signal(signum, signal.SIG_IGN)
