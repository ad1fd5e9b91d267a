"""Process-wide allocator setting for the training processes (learner and runners).

`keep_freed_memory` changes glibc's malloc for the whole process, so it is called where a process
starts, not by a library constructor (a `Learner` built inside someone's program must not retune
that program's allocator): `warp_het.cli.run_main`, the entry point of every command (pipelines
and benchmarks), for the learner's process; the `before` hook of a served runner process
(`warp_het.training.runners.process`), the entry point of that process; and a study cell's Ray task
(`warp_het.studies.ray_cells.train_cell`), where a Ray worker becomes a learner's process.
"""

from __future__ import annotations

import ctypes

_M_TRIM_THRESHOLD = -1
_M_MMAP_THRESHOLD = -3
_done = False


def keep_freed_memory() -> None:
    """Tells glibc malloc to keep freed blocks instead of returning them to the OS.

    Every minibatch (and every rollout step) allocates and frees the same few MB of
    activations; by default glibc serves blocks over 128 KiB-32 MiB with mmap and unmaps them
    on free, so each one would be page-faulted in again. Idempotent; a no-op where glibc is
    missing. Memory freed by the process stays reserved by it.
    """
    global _done
    if _done:
        return
    _done = True
    try:
        libc = ctypes.CDLL("libc.so.6")
        libc.mallopt(_M_MMAP_THRESHOLD, 1 << 30)  # blocks up to 1 GiB come from the heap
        libc.mallopt(_M_TRIM_THRESHOLD, 1 << 31)  # keep up to 2 GiB free at the top of it
    except (OSError, AttributeError):
        pass
