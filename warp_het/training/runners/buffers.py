"""Rollout buffers: the arrays of one rollout, [T, rows, ...], in local or shared memory."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from warp_het.shm import Segment, attach_segment, create_segment

__all__ = ["FIELD_NAMES", "BufferLayout", "RolloutBuffers", "SharedBufferSpec"]

# (name, dtype, per-row trailing shape, has a time axis)
_FIELDS = (
    ("obs", np.float32, "obs", True),
    ("actions", np.int32, None, True),
    ("logprobs", np.float32, None, True),
    ("values", np.float32, None, True),
    ("rewards", np.float32, None, True),
    ("truncated", np.bool_, None, True),
    ("bootstrap_values", np.float32, None, True),
    ("last_value", np.float32, None, False),
)
FIELD_NAMES = tuple(f[0] for f in _FIELDS)
_ALIGN = 64
# ------------------------------------------------------------------------------- buffers
@dataclass(frozen=True)
class BufferLayout:
    """Shapes of one rollout: T = rollout_length steps of `rows` agents, each observation row
    `obs_width` float32 words (the stored form, `ArenaConfig.obs_layout`: packed for the grid)."""

    rollout_length: int
    rows: int
    obs_width: int

    def shape(self, name: str) -> tuple[int, ...]:
        for field, _, trailing, timed in _FIELDS:
            if field == name:
                shape = (self.rows, self.obs_width) if trailing == "obs" else (self.rows,)
                return (self.rollout_length, *shape) if timed else shape
        raise KeyError(name)

    def offsets(self) -> dict[str, int]:
        """Byte offset of each field in one flat (shared) block, 64-byte aligned."""
        out, offset = {}, 0
        for name, dtype, _, _ in _FIELDS:
            out[name] = offset
            size = int(np.prod(self.shape(name))) * np.dtype(dtype).itemsize
            offset += -(-size // _ALIGN) * _ALIGN
        return out

    @property
    def nbytes(self) -> int:
        name, dtype, _, _ = _FIELDS[-1]
        return self.offsets()[name] + int(np.prod(self.shape(name))) * np.dtype(dtype).itemsize


class RolloutBuffers:
    """The arrays of one rollout (numpy views of one flat block, local or shared memory).

    obs float32 [T, rows, obs_width] (stored rows); actions int32 [T, rows]; logprobs, values, rewards float32
    [T, rows]; truncated bool [T, rows] (episode truncated after step t); bootstrap_values
    float32 [T, rows] (value of the final observation where truncated, else 0); last_value
    float32 [rows] (value of the observation after the last step).
    """

    def __init__(self, layout: BufferLayout, block, shm: Segment | None = None, owner: bool = False):
        self.layout = layout
        self.shm = shm
        self.owner = owner
        offsets = layout.offsets()
        for name, dtype, _, _ in _FIELDS:
            shape = layout.shape(name)
            count = int(np.prod(shape))
            setattr(self, name, np.frombuffer(block, dtype=dtype, count=count, offset=offsets[name]).reshape(shape))

    @classmethod
    def allocate(cls, layout: BufferLayout) -> "RolloutBuffers":
        """Buffers in this process's memory."""
        return cls(layout, np.zeros(max(layout.nbytes, 1), np.uint8))

    @classmethod
    def create_shared(cls, layout: BufferLayout) -> "RolloutBuffers":
        """Buffers in a new shared-memory segment owned (and unlinked on `unlink`) by the caller."""
        shm = create_segment(layout.nbytes)
        return cls(layout, shm.buf, shm, owner=True)

    @classmethod
    def attach(cls, name: str, layout: BufferLayout) -> "RolloutBuffers":
        """Buffers in an existing shared-memory segment."""
        shm = attach_segment(name)
        return cls(layout, shm.buf, shm)

    def row_view(self, start: int, stop: int) -> "RolloutBuffers":
        """A view of rows [start, stop) of every field (contiguous per step)."""
        view = object.__new__(RolloutBuffers)
        view.layout = BufferLayout(self.layout.rollout_length, stop - start, self.layout.obs_width)
        view.shm, view.owner = None, False
        for name, _, _, timed in _FIELDS:
            array = getattr(self, name)
            setattr(view, name, array[:, start:stop] if timed else array[start:stop])
        return view

    def arrays(self) -> dict[str, np.ndarray]:
        return {name: getattr(self, name) for name in FIELD_NAMES}

    def close(self) -> None:
        """Drops the views and detaches from the shared segment (if any)."""
        for name in FIELD_NAMES:
            self.__dict__.pop(name, None)
        if self.shm is not None:
            try:
                self.shm.close()
            except BufferError:  # a view escaped; the mapping goes away with the process
                pass

    def unlink(self) -> None:
        """Closes and, if this object created the segment, removes it from /dev/shm."""
        self.close()
        if self.shm is not None and self.owner:
            self.owner = False
            try:
                self.shm.unlink()
            except FileNotFoundError:
                pass


@dataclass(frozen=True)
class SharedBufferSpec:
    """Where a process runner finds its buffers: rows [row_start, row_stop) of a shared segment."""

    name: str
    layout: BufferLayout
    row_start: int
    row_stop: int
