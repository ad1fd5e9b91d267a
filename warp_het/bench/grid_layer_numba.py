"""A numba candidate for the "set_cells" first layer, benchmarked beside the C++ kernel.

The same arithmetic as `warp_het/rl/grid_sparse.cpp` in numba (`@njit(parallel=True)`, LLVM
vectorises the loops over hidden units): forward z = X W^T + b one row per task, from the
transposed grid weight [cells * tags, hidden]; dW and db with each thread owning a range of
cells, adding G's rows over all rows in order (bit-identical at any thread count). Only
`python -m warp_het.bench grid-layer` uses it (numba is not a dependency: where it is missing
the benchmark leaves the candidate out).
"""

from __future__ import annotations

import numpy as np

try:
    import numba
except ImportError:  # optional: the benchmark skips the candidate
    numba = None

CELL_CHUNK = 16
"""Cells per task of the weight gradient (80 columns of dW x hidden)."""


def available() -> bool:
    return numba is not None


if numba is not None:
    @numba.njit(parallel=True, fastmath=False, cache=True)
    def _forward(vec, codes, w_vec, bias, w_grid, tags):  # pragma: no cover - compiled
        count, cells = codes.shape
        hidden = bias.shape[0]
        out = np.empty((count, hidden), np.float32)
        for r in numba.prange(count):
            acc = bias.copy()
            for v in range(vec.shape[1]):
                xv = vec[r, v]
                for k in range(hidden):
                    acc[k] += xv * w_vec[v, k]
            for c in range(cells):
                u = codes[r, c]
                if u:
                    col = c * tags + u - 1
                    for k in range(hidden):
                        acc[k] += w_grid[col, k]
            out[r] = acc
        return out

    @numba.njit(parallel=True, fastmath=False, cache=True)
    def _weight_grad(vec, codes, grad, tags, chunk):  # pragma: no cover - compiled
        count, cells = codes.shape
        hidden = grad.shape[1]
        vector = vec.shape[1]
        grid = np.zeros((cells * tags, hidden), np.float32)
        tasks = (cells + chunk - 1) // chunk
        head = np.zeros((vector + 1, hidden), np.float32)  # vector columns, then the bias
        for task in numba.prange(tasks + 1):
            if task == tasks:
                for r in range(count):
                    for v in range(vector):
                        xv = vec[r, v]
                        for k in range(hidden):
                            head[v, k] += xv * grad[r, k]
                    for k in range(hidden):
                        head[vector, k] += grad[r, k]
                continue
            c1 = min(cells, (task + 1) * chunk)
            for r in range(count):
                for c in range(task * chunk, c1):
                    u = codes[r, c]
                    if u:
                        col = c * tags + u - 1
                        for k in range(hidden):
                            grid[col, k] += grad[r, k]
        return head, grid


def forward_and_weight_grad(rows, layout, weight, bias, grad, threads: int):
    """(z [B, hidden], dW [hidden, dim], db [hidden]) as numpy float32, from packed rows (torch
    float32 [B, width]), the dense weight, bias and upstream gradient (torch float32)."""
    numba.set_num_threads(threads)
    rows = rows.numpy()
    vec = np.ascontiguousarray(rows[:, :layout.vector])
    codes = np.ascontiguousarray(layout.codes(rows))
    w = weight.detach().numpy()
    w_vec = np.ascontiguousarray(w[:, :layout.vector].T)
    w_grid = np.ascontiguousarray(w[:, layout.vector:].T)
    z = _forward(vec, codes, w_vec, bias.detach().numpy(), w_grid, layout.tags)
    head, grid = _weight_grad(vec, codes, np.ascontiguousarray(grad.numpy()), layout.tags, CELL_CHUNK)
    grad_weight = np.concatenate([head[:layout.vector].T, grid.T], axis=1)
    return z, grad_weight, head[layout.vector]
