"""What every command line shares: stop signals, exit codes, and one line (not a traceback) for
a fault an operator can cause.

Exit codes: 0 done; 1 the run failed (a runner past its restarts, a tracking server gone, a
full disk...: one line on stderr, plus the resume command where there is one); 2 bad input
(argparse's code); 128 + signal when stopped by SIGINT (130), SIGHUP (129) or SIGTERM (143).
`WARP_HET_TRACEBACK=1` prints the full traceback of a fault as well.
"""

from __future__ import annotations

import os
import sys
import traceback

from warp_het.cpus import process_environment
from warp_het.rl.memory import keep_freed_memory
from warp_het.signals import StopSignals, exit_code, ignore_stop_signals, signal_name

__all__ = ["StopSignals", "exit_code", "fault_line", "is_operator_fault", "report_fault", "run_main", "setup_process"]


def _fault_types() -> tuple[type, ...]:
    from warp_het.curriculum.checkpoints import DamagedCheckpoint
    from warp_het.training.runners.group import RunnerError

    types: list[type] = [RunnerError, TimeoutError, DamagedCheckpoint, OSError]
    try:
        from mlflow.exceptions import MlflowException

        types.append(MlflowException)
    except ImportError:  # pragma: no cover
        pass
    return tuple(types)


def is_operator_fault(error: BaseException) -> bool:
    """A failure of the world around the run (processes, disk, network), not of the code."""
    return isinstance(error, _fault_types())


def fault_line(error: BaseException) -> str:
    """One line saying what happened."""
    text = getattr(error, "summary", None) or str(error)
    lines = [line.strip() for line in text.splitlines() if line.strip()]
    first = lines[0] if lines else ""
    return f"{type(error).__name__}: {first[:400]}"


def report_fault(error: BaseException, resume: str | None = None, out=None) -> None:
    """Prints `error: <one line>` and the resume command to stderr."""
    out = out or sys.stderr
    if os.environ.get("WARP_HET_TRACEBACK"):
        traceback.print_exception(error, file=out)
    print(f"error: {fault_line(error)}", file=out)
    if resume:
        print(f"the newest checkpoint set is kept; resume with:\n  {resume}", file=out)
    out.flush()


def setup_process() -> None:
    """A command's process, set up in one call before its heavy imports: the OpenMP environment its
    processes inherit (`warp_het.cpus.process_environment`, which must come before torch loads),
    glibc keeping freed memory (`warp_het.rl.memory`: the learner updates without page faults) and
    Warp started quietly (`warp_het.sim.model.init_warp_on_cpu`). Nothing in the library does any
    of this on import; only entry points call it."""
    process_environment()
    keep_freed_memory()
    from warp_het.sim.model import init_warp_on_cpu

    init_warp_on_cpu()


def run_main(main) -> None:
    """`if __name__ == "__main__": run_main(main)`: sets the process up (`setup_process`), then runs
    `main()` with SIGINT, SIGTERM and SIGHUP stopping it as Ctrl-C does (commands with something to
    save handle the stop inside `main`), exits with its code, and ignores stop signals during
    interpreter teardown. A command module imports its heavy modules inside `main`, after this."""
    setup_process()
    with StopSignals():
        try:
            code = main()
        except KeyboardInterrupt as error:  # a stop that reached the top: nothing (more) to save
            print(f"\ninterrupted ({signal_name(error)}); nothing was written", file=sys.stderr, flush=True)
            code = exit_code(error)
        finally:
            ignore_stop_signals()
    ignore_stop_signals()
    sys.exit(code)


EXIT_CODES_HELP = ("Exit codes: 0 done, 1 failed (a one-line error and how to continue), 2 bad input, "
                   "130/143/129 stopped by SIGINT/SIGTERM/SIGHUP (checkpoint saved, MLflow runs KILLED, "
                   "the command to continue printed).")
