"""Named shared-memory segments: every segment warp-het creates is called `warp_het_<random>`,
so leaks can be found (and tested for) among the other processes' segments in /dev/shm."""

from __future__ import annotations

import secrets
from multiprocessing.shared_memory import SharedMemory

SEGMENT_PREFIX = "warp_het_"


def create_segment(size: int) -> SharedMemory:
    """A new shared-memory segment of at least `size` bytes, owned by the caller."""
    return SharedMemory(name=SEGMENT_PREFIX + secrets.token_hex(8), create=True, size=max(int(size), 1))
