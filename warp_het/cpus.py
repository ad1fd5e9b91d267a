"""The CPUs of this machine: the model name (benchmarks and run summaries record it), how many
this process may use, and the OpenMP spin of the learner's processes.

A run's learner uses a fixed number of torch threads, chosen when it is built
(`warp_het.training.config.AlgorithmConfig.learner_threads`), never by the machine's load: a
thread count that followed the load made the result depend on it (bfloat16 matmuls round
differently on 1 and 2 threads). The price of fixed threads is paid where two jobs share the
cores. libgomp's threads spin at every barrier before they sleep, 300,000 times by default, so
one job's update threads spin on the cores the other job's threads need, and two 2-thread jobs
together train far slower than one alone. Sleeping at once (`OMP_WAIT_POLICY=PASSIVE`) cures
that but slows one job alone (every parallel region then wakes its threads through the kernel);
`GOMP_SPINCOUNT=1000` keeps both: a thread spins long enough to catch the next torch op of the
same update, not long enough to starve another job (measured by `GOMP_SPINCOUNT=<n> python -m
warp_het.bench concurrent`: one job alone and two at once, per spin count). The variable must be
in the environment before torch loads libgomp, so the commands set it where they start
(`process_environment`, called by `warp_het.cli.setup_process` before a command's `main` imports
torch); runner processes inherit it. A user's own setting wins.
"""

from __future__ import annotations

import os
from pathlib import Path

OPENMP_ENVIRONMENT = {"GOMP_SPINCOUNT": "1000"}
"""Set (unless already set) by `process_environment` for every command's processes."""


def process_environment() -> None:
    """Puts `OPENMP_ENVIRONMENT` into os.environ where the user has not set those names. Call it
    before the first `import torch` of the process (libgomp reads it once, when it loads); it
    changes the whole process and its children, so only commands call it, never library code."""
    for name, value in OPENMP_ENVIRONMENT.items():
        os.environ.setdefault(name, value)


def _cpuinfo_first_core() -> dict[str, str]:
    """/proc/cpuinfo's fields of the first core (all cores alike); {} where there is none."""
    try:
        lines = Path("/proc/cpuinfo").read_text().splitlines()
    except OSError:
        lines = []
    fields: dict[str, str] = {}
    for line in lines:
        key, _, value = line.partition(":")
        fields.setdefault(key.strip(), value.strip())
    return fields


def cpu_flags() -> frozenset[str]:
    """The CPU's instruction-set flags (/proc/cpuinfo "flags", or "Features" on ARM); empty where unknown."""
    fields = _cpuinfo_first_core()
    return frozenset((fields.get("flags") or fields.get("Features") or "").split())


def cpu_signature() -> str:
    """The CPU's model and instruction-set lines of /proc/cpuinfo ("model name", "flags"; "Features",
    "CPU part" on ARM), else the platform's machine and processor names: what a binary built with
    -march=native depends on."""
    import platform

    fields = _cpuinfo_first_core()
    keep = [f"{key}: {fields[key]}" for key in ("model name", "flags", "Features", "CPU part") if key in fields]
    return "\n".join(keep) or f"{platform.machine()} {platform.processor()}"


def torch_cpu_supports(*features: str) -> bool:
    """Whether torch sees any of these CPU features here (`torch.cpu._is_<feature>_supported`, e.g.
    "amx_tile", "avx512_bf16": it also checks that the OS enables them); False where torch cannot
    tell. The one probe of the matmul hardware (torch is imported here, when called)."""
    import torch

    cpu = getattr(torch, "cpu", None)
    for feature in features:
        check = getattr(cpu, f"_is_{feature}_supported", None)
        try:
            if check is not None and check():
                return True
        except RuntimeError:
            pass
    return False


def cpu_model() -> str:
    """The CPU's model name (/proc/cpuinfo) with its family and model numbers where the kernel
    gives them, else the platform's processor or machine name.

    The numbers tell CPUs apart that share a marketing name: one name (e.g. "AMD EPYC") covers
    parts with AVX2 only (float32 matmuls) and parts with AVX512-BF16 (bfloat16 matmuls), whose
    figures and runs must not be filed under one name."""
    import platform

    fields = _cpuinfo_first_core()
    name = fields.get("model name") or platform.processor() or platform.machine()
    if fields.get("cpu family") and fields.get("model"):
        name += f" (family {fields['cpu family']}, model {fields['model']})"
    return name


def usable_cpus() -> int:
    """CPUs this process may run on (its affinity mask; a container's cpuset)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)
