"""How many CPU threads the learner should use now: all it has, unless other work wants them (and
the CPU's model name, which benchmarks and run summaries record).

An update on several OpenMP threads spins at every barrier while it waits for a partner thread;
when another job's processes hold the cores, two jobs starve each other (BENCHMARKS.md, "2
training jobs at once"; docs/faults.md). One thread per update avoids that but is slower alone.
So the update uses its threads only while the CPUs are free, as told by the kernel's CPU
pressure (PSI: the share of time in which some runnable task waited for a CPU) over the
interval since the previous update.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

BUSY_PRESSURE = 20.0
"""CPU pressure (some avg10, %) from which the machine counts as busy: the update then runs on
one thread."""
_PRESSURE_FILES = ("/sys/fs/cgroup/cpu.pressure", "/proc/pressure/cpu")


def cpu_model() -> str:
    """The CPU's model name (/proc/cpuinfo), else the platform's processor or machine name."""
    import platform

    try:
        lines = Path("/proc/cpuinfo").read_text().splitlines()
    except OSError:
        lines = []
    names = [line.split(":", 1)[1].strip() for line in lines if line.startswith("model name")]
    return names[0] if names else platform.processor() or platform.machine()


def usable_cpus() -> int:
    """CPUs this process may run on (its affinity mask; a container's cpuset)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def _read_pressure() -> tuple[float, float] | None:
    """(some avg10 in %, some total in microseconds) of the CPU pressure, the cgroup's where it
    has one; None where the kernel does not report pressure."""
    for path in _PRESSURE_FILES:
        try:
            with open(path) as handle:
                fields = dict(item.split("=", 1) for item in handle.readline().split()[1:])
            return float(fields["avg10"]), float(fields["total"])
        except (OSError, KeyError, ValueError):
            continue
    return None


class PressureGauge:
    """CPU pressure since the previous reading (%), so a busy machine is seen within one
    iteration; the kernel's 10 s average before there is a previous reading."""

    def __init__(self) -> None:
        self._last: tuple[float, float] | None = None

    def read(self) -> float | None:
        reading = _read_pressure()
        if reading is None:
            return None
        avg10, total = reading
        now = time.monotonic()
        last, self._last = self._last, (now, total)
        if last is None or now - last[0] < 0.05:
            return avg10
        return 100.0 * (total - last[1]) / 1e6 / (now - last[0])


_gauge = PressureGauge()


def cpu_pressure() -> float | None:
    """The CPU pressure (%) since the last call (see PressureGauge), or None if not reported."""
    return _gauge.read()


def update_threads(default: int) -> int:
    """Threads for a learner update: 1 on a busy machine, else min(default, usable CPUs).
    Without pressure information: min(default, usable CPUs)."""
    pressure = cpu_pressure()
    if pressure is not None and pressure >= BUSY_PRESSURE:
        return 1
    return max(1, min(int(default), usable_cpus()))
