"""Named shared-memory segments in /dev/shm, cleaned up by warp-het itself.

Every segment is called `warp_het_<creator pid>_<random>`, so leaks can be found among other
processes' segments, and a segment whose creator is gone can be told from a live one.

Segments are *not* registered with multiprocessing's resource tracker. With the tracker, a
learner killed by SIGKILL left its runners and the tracker to clean up, and the tracker printed
"leaked shared_memory objects" warnings (and, on Python 3.11, its set-based bookkeeping cannot
count the same name attached by several runner processes). Clean-up is ours instead:
1. the owner unlinks its segments on close (also from a `weakref.finalize`);
2. a helper process whose parent died unlinks the segments it was given (`unlink_name`);
3. `sweep_stale_segments()` (called whenever a process group starts) removes segments whose
   creator process no longer exists — what is left after a SIGKILL of a whole process group.
"""

from __future__ import annotations

import mmap
import os
import re
import secrets
from pathlib import Path

SEGMENT_PREFIX = "warp_het_"
SHM_DIR = Path("/dev/shm")
_NAME = re.compile(rf"^{SEGMENT_PREFIX}(\d+)_[0-9a-f]+$")


class Segment:
    """A block of shared memory named `name` in /dev/shm; `buf` is its writable memoryview.

    The interface of `multiprocessing.shared_memory.SharedMemory` that warp-het uses (`name`,
    `size`, `buf`, `close()`, `unlink()`), without the resource tracker.
    """

    def __init__(self, name: str, size: int = 0, create: bool = False):
        self.name = name
        path = SHM_DIR / name
        flags = os.O_RDWR | (os.O_CREAT | os.O_EXCL if create else 0)
        fd = os.open(path, flags, 0o600)
        try:
            if create:
                os.ftruncate(fd, max(int(size), 1))
            self.size = os.fstat(fd).st_size
            self._mmap = mmap.mmap(fd, self.size)
        except BaseException:
            os.close(fd)
            if create:
                _unlink_path(path)
            raise
        os.close(fd)
        self.buf = memoryview(self._mmap)

    def close(self) -> None:
        """Unmaps this process's view; raises BufferError while numpy views of it exist."""
        if self.buf is not None:
            self.buf.release()
            self.buf = None
        if self._mmap is not None:
            self._mmap.close()
            self._mmap = None

    def unlink(self) -> None:
        """Removes the segment's name from /dev/shm (mappings stay valid until closed)."""
        unlink_name(self.name)


def _unlink_path(path: Path) -> None:
    try:
        os.unlink(path)
    except FileNotFoundError:
        pass


def unlink_name(name: str) -> None:
    """Removes segment `name` if it still exists (any process may call it, once or many times)."""
    if not name.startswith(SEGMENT_PREFIX) or "/" in name:
        raise ValueError(f"not a warp-het segment name: {name!r}")
    _unlink_path(SHM_DIR / name)


def create_segment(size: int) -> Segment:
    """A new shared-memory segment of at least `size` bytes, owned (to be unlinked) by the caller."""
    return Segment(f"{SEGMENT_PREFIX}{os.getpid()}_{secrets.token_hex(6)}", size, create=True)


def attach_segment(name: str) -> Segment:
    """An existing segment, mapped into this process."""
    return Segment(name)


def pid_alive(pid: int) -> bool:
    """Whether process `pid` exists on this host."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def sweep_stale_segments() -> list[str]:
    """Unlinks warp-het segments whose creator process is gone; returns their names."""
    removed = []
    try:
        entries = list(SHM_DIR.iterdir())
    except OSError:
        return removed
    for entry in entries:
        match = _NAME.match(entry.name)
        if match and not pid_alive(int(match.group(1))):
            _unlink_path(entry)
            removed.append(entry.name)
    return removed
