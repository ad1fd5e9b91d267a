"""How an observation row is stored: dense float32, or the grid sensor's packed form.

The policy's input is always the dense vector of `ObsLayout.dim` floats (3-type grid: Table II's
8,010 = 10 vector features + 40 x 40 cells x 5 one-hot tags). A grid row is one-hot per cell and
mostly empty, so where observations are produced and kept (the kernel's output, rollout buffers,
shared memory, batches) a grid row is stored packed, `width` float32 words:

    words [0, vector)              the vector part (type encoding, motion) as float32
    bytes [4*vector, 4*vector + C) one uint8 code per grid cell c: 0 = empty, 1 + t = tag t

(the bytes of the words after the vector part, in memory order; padding bytes are 0). Dense
column of cell c, tag t: vector + c * tags + t. A 3-type grid row is 410 words (1,640 bytes)
instead of 8,010 floats (32,040 bytes). The packed words are bit patterns, not numbers: they are
only ever copied (numpy and torch copies keep bits), and `codes` reads them back.

Pure numpy: the learner reads packed rows through the same layout without importing warp.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class ObsLayout:
    """Storage of one observation row. `cells == 0`: dense (width == dim)."""

    dim: int
    """The policy's input width: the dense observation vector."""
    vector: int
    """Leading float32 features (all of them for a dense row)."""
    cells: int = 0
    """Grid cells stored as one uint8 code each (0: a dense row)."""
    tags: int = 0
    """One-hot tags per grid cell in the dense vector."""

    def __post_init__(self) -> None:
        for name in ("dim", "vector", "cells", "tags"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                raise ValueError(f"ObsLayout.{name} must be an int >= 0, got {value!r}")
        if self.dim != self.vector + self.cells * self.tags:
            raise ValueError(f"ObsLayout: dim {self.dim} != vector {self.vector} + cells {self.cells} x tags "
                             f"{self.tags}")
        if self.cells and not 0 < self.tags < 256:
            raise ValueError(f"ObsLayout.tags must be in [1, 255] for a packed grid, got {self.tags}")

    @classmethod
    def dense(cls, dim: int) -> ObsLayout:
        """A plain float32 row of `dim` features."""
        return cls(dim=dim, vector=dim)

    @property
    def packed(self) -> bool:
        """Whether rows hold grid cell codes (the policy expands them) rather than dense floats."""
        return self.cells > 0

    @property
    def width(self) -> int:
        """float32 words per stored row."""
        return self.vector + -(-self.cells // 4)

    @property
    def code_offset(self) -> int:
        """Byte offset of cell 0's code in a row."""
        return 4 * self.vector

    def codes(self, rows: np.ndarray) -> np.ndarray:
        """uint8 [..., cells] cell codes of packed rows float32 [..., width] (a view when the rows'
        last axis is contiguous, as every stored row is)."""
        rows = self._check(rows)
        return rows.view(np.uint8)[..., self.code_offset:self.code_offset + self.cells]

    def to_dense(self, rows: np.ndarray) -> np.ndarray:
        """float32 [..., dim]: the policy's input vector of stored rows [..., width] (a copy)."""
        rows = self._check(rows)
        if not self.packed:
            return rows.copy()
        out = np.zeros(rows.shape[:-1] + (self.dim,), np.float32)
        out[..., :self.vector] = rows[..., :self.vector]
        codes = self.codes(rows)
        grid = out[..., self.vector:].reshape(rows.shape[:-1] + (self.cells, self.tags))
        lead = np.nonzero(codes)
        grid[lead + (codes[lead].astype(np.intp) - 1,)] = 1.0
        return out

    def pack(self, dense: np.ndarray) -> np.ndarray:
        """Stored rows float32 [..., width] of dense vectors [..., dim], each cell one-hot or empty
        (raises ValueError naming the first row and cell that is not)."""
        dense = np.asarray(dense, np.float32)
        if dense.shape[-1:] != (self.dim,):
            raise ValueError(f"dense rows must end in {self.dim} columns, got shape {dense.shape}")
        if not self.packed:
            return dense.copy()
        out = np.zeros(dense.shape[:-1] + (self.width,), np.float32)
        out[..., :self.vector] = dense[..., :self.vector]
        grid = dense[..., self.vector:].reshape(dense.shape[:-1] + (self.cells, self.tags))
        counts = (grid != 0).sum(-1)
        bad = np.argwhere((counts > 1) | ((counts == 1) & (grid.max(-1) != 1.0)))
        if len(bad):
            raise ValueError(f"cell {tuple(int(i) for i in bad[0])} is not one-hot (values "
                             f"{grid[tuple(bad[0])].tolist()})")
        self.codes(out)[...] = np.where(counts == 1, grid.argmax(-1) + 1, 0).astype(np.uint8)
        return out

    def _check(self, rows: np.ndarray) -> np.ndarray:
        if rows.dtype != np.float32 or rows.shape[-1:] != (self.width,):
            raise ValueError(f"stored rows must be float32 [..., {self.width}], got {rows.dtype} {rows.shape}")
        if self.packed and rows.strides[-1] != 4:
            rows = np.ascontiguousarray(rows)
        return rows
