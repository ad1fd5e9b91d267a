"""The CPUs of this machine: the model name (benchmarks and run summaries record it), how many
this process may use, and the OpenMP wait policy of the learner's processes.

A run's learner uses a fixed number of torch threads, chosen when it is built
(`warp_het.training.config.AlgorithmConfig.learner_threads`), never by the machine's load: a thread count
that followed the load made the result depend on it (bfloat16 matmuls round differently on 1 and 2
threads). The price of fixed threads is paid where two jobs share the cores: libgomp's default
threads spin at every barrier for ~300,000 iterations before they sleep, so one job's threads spin
on the cores the other job's threads need, and two 2-thread jobs fell to 10% of one job's
throughput together (BENCHMARKS.md, "2 training jobs at once"). `OMP_WAIT_POLICY=PASSIVE` makes
a waiting thread sleep at once; it must be in the environment before torch loads libgomp, so the
commands set it where they start (`process_environment`, called by `pipelines/__init__.py` and
`warp_het/bench/__main__.py` before anything imports torch); runner processes inherit it.
"""

from __future__ import annotations

import os
from pathlib import Path

OPENMP_ENVIRONMENT = {"OMP_WAIT_POLICY": "PASSIVE"}
"""Set (unless already set) by `process_environment` for every command's processes."""


def process_environment() -> None:
    """Puts `OPENMP_ENVIRONMENT` into os.environ where the user has not set those names. Call it
    before the first `import torch` of the process (libgomp reads it once, when it loads); it
    changes the whole process and its children, so only commands call it, never library code."""
    for name, value in OPENMP_ENVIRONMENT.items():
        os.environ.setdefault(name, value)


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
