"""The policy's first layer on packed grid rows: Linear(dim, hidden) without the dense input.

A 3-type grid row is stored as 410 float32 words (`warp_het.obs_layout.ObsLayout`): 10 vector
features, then one uint8 code per cell (0 empty, 1 + t = tag t). The network is Table II's
Linear(8010, 256) on the dense row X = `layout.to_dense(rows)`; `grid_linear` computes
z = X W^T + b and its gradient for W and b (never for the rows) without materialising X for the
whole batch. The weight keeps its dense shape [hidden, 8010] (dense column of cell c, tag t:
vector + c * tags + t), so a packed-input policy's state dict is a dense one's.

Methods (`PolicyConfig.grid_layer`):

- "set_cells": a C++ kernel (`grid_sparse.cpp`, built once per machine by `grid_sparse`) whose
  cost follows the set cells: z = b + the vector part + the sum of the weight columns of the
  row's set cells, dW and db as sums of the gradient's rows over the rows where each column is
  set; float32, no one-hot anywhere. Bit-identical at any thread count (tests/test_grid_input.py).
- "dense": X expanded in the compute dtype in chunks of EXPAND_ROWS rows, one matmul per chunk;
  the backward re-expands each chunk and accumulates dW = G^T X in float32.
- "dense_by_tag": the same matmuls with the grid columns reordered tag-major (the weight is
  permuted once per call): a chunk's one-hot is then `tags` contiguous [rows, cells] masks
  `codes == 1 + t`, written by fast vectorised compares instead of strided ones. The backward
  splits dW by tag instead of by rows: dW_t = G^T M_t over all rows, one matmul per tag, so
  nothing is accumulated across chunks (and dW equals the one big matmul's).
- "auto" (`auto_grid_layer`): "dense_by_tag" when the policy's matmuls are bfloat16 on a CPU
  with AMX tiles, "set_cells" everywhere else (float32 matmuls; bfloat16 on AVX512-BF16 without
  AMX). Where the kernel cannot be built (no compiler, no ninja, a failed build) "set_cells"
  warns once and runs FALLBACK_GRID_LAYER, the fastest torch method in float32.

The dense methods run in the compute dtype (bfloat16 where the CPU has AMX: the one-hot is
exact, the weight and the vector features are rounded as in the dense policy); "set_cells" in
float32 whatever the compute dtype.

Why this rule (measured by `python -m warp_het.bench grid-layer`: forward + backward of the layer
on 3,072 packed rows of real 3-type arenas at one and two torch threads, `--outside-walls` for
the retired wall rule's denser rows; by `python -m warp_het.bench learner --sensor grid` for a
whole PPO update; and by `python -m warp_het.bench train --world paper_scale --grid-layers
set_cells,dense_by_tag` for training): set_cells' cost follows the set cells, the dense
methods' does not, and most of a row's cells are empty. In float32 set_cells is faster than
the dense methods in the layer alone, in a whole update and in training; its numba twin
(`warp_het.bench.grid_layer_numba`) does the same arithmetic and stays a benchmark candidate.
The gathers csr (torch.sparse.mm) and embedding_bag lost to dense_by_tag and were removed;
set_cells does their arithmetic without their per-entry overhead.
AVX512-BF16 without AMX runs bfloat16 on the vector units, at most twice float32's rate, so the
dense matmul still pays for the row's zeros and set_cells stays faster there. AMX tiles run the
bfloat16 matmul several times faster, and dense_by_tag in bfloat16 on an AMX CPU trained
paper_scale faster than any float32 first layer had before set_cells existed; set_cells has not
been measured on an AMX CPU, so "auto" keeps dense_by_tag there.

Pure torch and a C++ extension (never imports warp); the packed words are only copied and
reinterpreted as bytes.
"""

from __future__ import annotations

import torch

from warp_het.cpus import torch_cpu_supports
from warp_het.rl import grid_sparse
from warp_het.obs_layout import ObsLayout

GRID_LAYERS = ("auto", "dense", "dense_by_tag", "set_cells")
EXPAND_ROWS = 512
"""Rows expanded at once by the dense methods' forward: [512, 8010] bfloat16 is 8 MB."""
BACKWARD_ROWS = 4096
"""Rows per block of "dense_by_tag"'s backward (one [rows, cells] mask per tag at a time)."""
FALLBACK_GRID_LAYER = "dense_by_tag"
"""The torch method "set_cells" falls back to where its kernel cannot be built."""


def check_grid_layer(name: str) -> str:
    """`name` if it is one of GRID_LAYERS (ValueError otherwise); builds nothing."""
    if name not in GRID_LAYERS:
        raise ValueError(f"grid_layer must be one of {list(GRID_LAYERS)}, got {name!r}")
    return name


def amx_tiles() -> bool:
    """Whether this CPU has Intel AMX tiles (bfloat16 matrix multiplies at several times the
    vector units' rate)."""
    return torch_cpu_supports("amx_tile")


def auto_grid_layer(dtype: torch.dtype, amx: bool | None = None) -> str:
    """What "auto" stands for with matmuls in `dtype` on a CPU with (`amx`; None: this CPU's
    `amx_tiles()`) or without AMX tiles: "dense_by_tag" for bfloat16 with AMX, "set_cells"
    otherwise (why: the module doc; measured by `python -m warp_het.bench grid-layer` and
    `python -m warp_het.bench train --world paper_scale --grid-layers set_cells,dense_by_tag`)."""
    if amx is None:
        amx = amx_tiles()
    return "dense_by_tag" if dtype == torch.bfloat16 and amx else "set_cells"


def resolve_grid_layer(name: str, dtype: torch.dtype = torch.float32) -> str:
    """The method `name` stands for with matmuls in `dtype` ("auto": `auto_grid_layer(dtype)`),
    "set_cells" replaced by FALLBACK_GRID_LAYER (after one warning) where its C++ kernel does not
    build. The first call that resolves to "set_cells" builds the kernel (once per machine)."""
    method = check_grid_layer(name)
    if method == "auto":
        method = auto_grid_layer(dtype)
    if method == "set_cells" and grid_sparse.extension() is None:
        method = FALLBACK_GRID_LAYER
    return method


def cell_codes(rows: torch.Tensor, layout: ObsLayout) -> torch.Tensor:
    """uint8 [B, cells]: the cell codes of packed rows float32 [B, width], checked (a view of
    the rows' bytes; ValueError for a wrong shape or dtype, or a code above `layout.tags`)."""
    if rows.ndim != 2 or rows.shape[1] != layout.width or rows.dtype != torch.float32:
        raise ValueError(f"packed rows must be float32 [B, {layout.width}], got {rows.dtype} {list(rows.shape)}")
    if rows.shape[0] == 0:
        return torch.empty(0, layout.cells, dtype=torch.uint8)
    if rows.stride(-1) != 1:
        rows = rows.contiguous()
    codes = rows.view(torch.uint8)[:, layout.code_offset:layout.code_offset + layout.cells]
    if codes.numel() and int(codes.max()) > layout.tags:
        raise ValueError(f"cell codes must lie in [0, {layout.tags}] (0 empty, 1 + tag), got {int(codes.max())}")
    return codes


def grid_linear(rows: torch.Tensor, layout: ObsLayout, weight: torch.Tensor, bias: torch.Tensor, method: str,
                dtype: torch.dtype = torch.float32) -> torch.Tensor:
    """z = layout.to_dense(rows) @ weight.T + bias, [B, hidden], differentiable in weight and
    bias (float32 [hidden, dim] and [hidden]). `method` is one of GRID_LAYERS (resolved by
    `resolve_grid_layer(method, dtype)`); the dense ones compute in `dtype` and return it,
    "set_cells" computes in float32 and returns float32."""
    method = resolve_grid_layer(method, dtype)
    if not layout.packed:
        raise ValueError(f"grid_linear needs a packed grid layout, got {layout}")
    if weight.shape != (bias.shape[0], layout.dim):
        raise ValueError(f"weight must be [hidden, {layout.dim}] with bias [hidden], got "
                         f"{list(weight.shape)} and {list(bias.shape)}")
    codes = cell_codes(rows, layout)  # checks the rows and the codes (the kernel indexes by them)
    if method == "dense":
        return _DenseByCell.apply(rows, codes, layout, dtype, weight, bias)
    if method == "dense_by_tag":
        return _DenseByTag.apply(rows, codes, layout, dtype, weight, bias)
    if rows.stride(-1) != 1:
        rows = rows.contiguous()
    return _SetCells.apply(rows, layout, grid_sparse.extension(), weight, bias)


class _SetCells(torch.autograd.Function):
    """"set_cells": the C++ kernel (grid_sparse.cpp) on the packed rows, float32."""

    @staticmethod
    def forward(ctx, rows, layout, kernel, weight, bias):
        ctx.save_for_backward(rows)
        ctx.layout, ctx.kernel = layout, kernel
        blocked = kernel.block_weight(weight.detach().float(), bias.detach().float(), layout.vector)
        return kernel.forward(rows, blocked, weight.shape[0], layout.vector, layout.code_offset, layout.cells,
                              layout.tags)

    @staticmethod
    def backward(ctx, grad_out):
        (rows,) = ctx.saved_tensors
        layout = ctx.layout
        grad_weight, grad_bias = ctx.kernel.weight_grad(rows, grad_out.float().contiguous(), layout.vector,
                                                        layout.code_offset, layout.cells, layout.tags)
        return (None, None, None, grad_weight if ctx.needs_input_grad[3] else None,
                grad_bias if ctx.needs_input_grad[4] else None)


def _expand_by_cell(rows: torch.Tensor, codes: torch.Tensor, layout: ObsLayout, out: torch.Tensor) -> torch.Tensor:
    """out [n, dim] = the dense rows (columns in the weight's order) in out's dtype."""
    out[:, :layout.vector] = rows[:, :layout.vector]
    grid = out[:, layout.vector:].view(-1, layout.cells, layout.tags)
    levels = codes.to(out.dtype)  # 0..255: exact in bfloat16
    for tag in range(layout.tags):
        torch.eq(levels, tag + 1, out=grid[:, :, tag])
    return out


def _expand_by_tag(rows: torch.Tensor, codes: torch.Tensor, layout: ObsLayout, out: torch.Tensor) -> torch.Tensor:
    """out [n, dim] = the dense rows with the grid columns tag-major (vector + t * cells + c)."""
    out[:, :layout.vector] = rows[:, :layout.vector]
    grid = out[:, layout.vector:].view(-1, layout.tags, layout.cells)
    levels = codes.to(out.dtype)
    for tag in range(layout.tags):
        torch.eq(levels, tag + 1, out=grid[:, tag])
    return out


def _by_tag(matrix: torch.Tensor, layout: ObsLayout, dtype: torch.dtype) -> torch.Tensor:
    """[H, dim] with the grid columns cell-major (the weight's order) -> tag-major, in dtype."""
    matrix = matrix.detach().to(dtype)  # cast first: the strided pass then reads half the bytes
    out = torch.empty(matrix.shape, dtype=dtype)
    out[:, :layout.vector] = matrix[:, :layout.vector]
    out[:, layout.vector:].view(-1, layout.tags, layout.cells).copy_(
        matrix[:, layout.vector:].view(-1, layout.cells, layout.tags).transpose(1, 2))
    return out


def _chunked_forward(rows, codes, layout: ObsLayout, w: torch.Tensor, b: torch.Tensor, expand) -> torch.Tensor:
    """X W^T + b in the weight's dtype, X expanded by `expand` EXPAND_ROWS rows at a time (w's
    columns in the order `expand` writes them)."""
    count = rows.shape[0]
    out = torch.empty(count, w.shape[0], dtype=w.dtype)
    chunk = torch.empty(min(count, EXPAND_ROWS), layout.dim, dtype=w.dtype)
    for lo in range(0, count, EXPAND_ROWS):
        hi = min(lo + EXPAND_ROWS, count)
        torch.addmm(b, expand(rows[lo:hi], codes[lo:hi], layout, chunk[:hi - lo]), w.t(), out=out[lo:hi])
    return out


class _DenseByCell(torch.autograd.Function):
    """"dense": row chunks of the one-hot rows in dtype, in both passes."""

    @staticmethod
    def forward(ctx, rows, codes, layout, dtype, weight, bias):
        ctx.save_for_backward(rows, codes)
        ctx.layout, ctx.dtype = layout, dtype
        return _chunked_forward(rows, codes, layout, weight.to(dtype), bias.to(dtype), _expand_by_cell)

    @staticmethod
    def backward(ctx, grad_out):
        rows, codes = ctx.saved_tensors
        layout, dtype = ctx.layout, ctx.dtype
        grad_out = grad_out.to(dtype)
        grad_weight = None
        if ctx.needs_input_grad[4]:
            count = rows.shape[0]
            grad_weight = torch.zeros(grad_out.shape[1], layout.dim)
            chunk = torch.empty(min(count, EXPAND_ROWS), layout.dim, dtype=dtype)
            for lo in range(0, count, EXPAND_ROWS):
                hi = min(lo + EXPAND_ROWS, count)
                x = _expand_by_cell(rows[lo:hi], codes[lo:hi], layout, chunk[:hi - lo])
                grad_weight += grad_out[lo:hi].t().mm(x)
        grad_bias = grad_out.sum(0).float() if ctx.needs_input_grad[5] else None
        return None, None, None, None, grad_weight, grad_bias


class _DenseByTag(torch.autograd.Function):
    """"dense_by_tag": forward in row chunks with tag-major columns; backward one matmul per tag."""

    @staticmethod
    def forward(ctx, rows, codes, layout, dtype, weight, bias):
        ctx.save_for_backward(rows, codes)
        ctx.layout, ctx.dtype = layout, dtype
        return _chunked_forward(rows, codes, layout, _by_tag(weight, layout, dtype), bias.to(dtype), _expand_by_tag)

    @staticmethod
    def backward(ctx, grad_out):
        rows, codes = ctx.saved_tensors
        layout, dtype = ctx.layout, ctx.dtype
        grad_out = grad_out.to(dtype)
        grad_weight = None
        if ctx.needs_input_grad[4]:
            count, vector = rows.shape[0], layout.vector
            grad_weight = (torch.empty if count else torch.zeros)(grad_out.shape[1], layout.dim)
            grid = grad_weight[:, vector:].view(-1, layout.cells, layout.tags)  # the weight's cell-major order
            for lo in range(0, count, BACKWARD_ROWS):
                hi = min(lo + BACKWARD_ROWS, count)
                g = grad_out[lo:hi].t().contiguous()  # one copy: the matmuls below run faster on it
                levels = codes[lo:hi].to(dtype)
                mask = torch.empty(levels.shape, dtype=dtype)
                _put(grad_weight[:, :vector], g.mm(rows[lo:hi, :vector].to(dtype)), lo == 0)
                for tag in range(layout.tags):
                    torch.eq(levels, tag + 1, out=mask)
                    _put(grid[:, :, tag], g.mm(mask), lo == 0)
        grad_bias = grad_out.sum(0).float() if ctx.needs_input_grad[5] else None
        return None, None, None, None, grad_weight, grad_bias


def _put(target: torch.Tensor, part: torch.Tensor, first: bool) -> None:
    """target = part (the first block of rows) or target += part (the next ones), in float32."""
    if first:
        target.copy_(part)
    else:
        target.add_(part)
