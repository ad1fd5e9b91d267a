"""Type encodings (Eq. 2-4): e = [0, t, 0, 0, 0] with t the N-wide type component.

`ste`: t = +1 at the robot's type, -1 elsewhere; `ohe`: one-hot; `none`: zeros. STE is
2 * one-hot - 1, so it differs from one-hot by a scale and a shift; two ablations tell which of
them matters: `ohe_centered` = one-hot - 1/N (the shift: entries of both signs, mean 0, spread 1
like one-hot's) and `ohe_scaled` = 2 * one-hot (the scale: STE's spread, no negative entries).
All have the same width 1 + N + 3, so runs with different encodings compare fairly.
"""

from __future__ import annotations

import numpy as np

from warp_het.sim.config import ENCODINGS


def type_component(kind: str, type_index: int, type_count: int) -> np.ndarray:
    """The N-wide component t of one robot type."""
    if kind not in ENCODINGS:
        raise ValueError(f"encoding must be one of {ENCODINGS}, got {kind!r}")
    if not 0 <= type_index < type_count:
        raise ValueError(f"type_index must be in [0, {type_count}), got {type_index}")
    if kind == "none":
        return np.zeros(type_count, np.float32)
    one_hot = np.zeros(type_count, np.float32)
    one_hot[type_index] = 1.0
    if kind == "ohe":
        return one_hot
    if kind == "ohe_centered":
        return (one_hot - np.float32(1.0 / type_count)).astype(np.float32)
    if kind == "ohe_scaled":
        return 2.0 * one_hot
    return 2.0 * one_hot - 1.0  # ste


def encode(kind: str, type_index: int, type_count: int) -> np.ndarray:
    """The full 1 + N + 3 vector of Eq. 2."""
    return np.concatenate([[0.0], type_component(kind, type_index, type_count), [0.0, 0.0, 0.0]]).astype(np.float32)


def encoding_table(kind: str, type_count: int) -> np.ndarray:
    """float32 [N, 1 + N + 3]: row i is the encoding of type i."""
    return np.stack([encode(kind, i, type_count) for i in range(type_count)])
