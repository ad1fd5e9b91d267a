// The first layer on packed grid rows, over the set cells only (warp_het/rl/grid_sparse.py).
//
// A packed row is `vector` float32 features, then one uint8 code per cell from byte
// `code_offset` (0 empty, 1 + t = tag t); its dense column of (cell c, tag t) is
// vector + c * tags + t. The weight is blocked by `block_weight` into [hidden blocks][vector + 1
// + cells * tags][HB] (the vector columns, the bias, the grid columns; HB hidden units of one
// column contiguous), so a cell's weight rows are a few cache lines and a block of accumulators
// stays in registers.
//
// - forward: z = X W^T + b, parallel over blocks of rows; inside a block cell-major by chunks
//   of cells, so a chunk's weight rows stay in L1 while every row of the block adds them.
// - weight_grad: dW = G^T X and db = sum G, parallel over hidden blocks: every (hidden block,
//   column) sum is taken by one thread over the rows in ascending order, so the bits do not
//   depend on the thread count.
//
// Compiled per machine (-O3 -march=native: the HB-wide loops are GCC vector types, AVX-512 or AVX2).
// The GS_* macros override the block sizes (for tuning builds only).

#include <torch/extension.h>
#include <ATen/Parallel.h>

#include <algorithm>
#include <cstdint>
#include <vector>

namespace {

// Vector width: 16-float registers with AVX-512, else 8-float (AVX2) ones. The hidden block is 64
// units either way (4 or 8 registers of accumulators); a block of 128 units gained nothing at 2
// threads and lost at 1 (`python -m warp_het.bench grid-layer`). The block sizes below fix the order of every sum, so
// the bits do not depend on the vector width (nor on the thread count).
#ifndef GS_VEC
#if defined(__AVX512F__)
#define GS_VEC 16
#else
#define GS_VEC 8
#endif
#endif
constexpr int64_t VEC = GS_VEC;
constexpr int64_t HB = 64;  // hidden units per block
#ifndef GS_CELL_CHUNK
#define GS_CELL_CHUNK 16
#endif
constexpr int64_t CELL_CHUNK = GS_CELL_CHUNK;  // cells per chunk of the forward: 16 x 5 tags x 256 B = 20 KB
#ifndef GS_ROW_BLOCK
#define GS_ROW_BLOCK 64
#endif
constexpr int64_t ROW_BLOCK = GS_ROW_BLOCK;   // rows per task of the forward
#ifndef GS_DW_CELLS
#define GS_DW_CELLS 16
#endif
constexpr int64_t DW_CELLS = GS_DW_CELLS;    // cells per task of the weight gradient: 80 columns
#ifndef GS_DW_ROWS
#define GS_DW_ROWS 128
#endif
constexpr int64_t DW_ROWS = GS_DW_ROWS;   // rows per pass of the weight gradient: 32 KB of a hidden block of G

struct Rows {
  const float* data;
  int64_t count, stride, vector, code_offset, cells, tags;
  const float* features(int64_t r) const { return data + r * stride; }
  const uint8_t* codes(int64_t r) const {
    return reinterpret_cast<const uint8_t*>(data + r * stride) + code_offset;
  }
};

Rows check_rows(const torch::Tensor& rows, int64_t vector, int64_t code_offset, int64_t cells, int64_t tags) {
  TORCH_CHECK(rows.dim() == 2 && rows.scalar_type() == torch::kFloat32 && (rows.size(0) == 0 || rows.stride(1) == 1),
              "rows must be float32 [B, width] with unit column stride");
  TORCH_CHECK(code_offset + cells <= rows.size(1) * 4 && vector * 4 <= code_offset, "rows too narrow");
  return Rows{rows.data_ptr<float>(), rows.size(0), rows.stride(0), vector, code_offset, cells, tags};
}

// GCC/Clang vector types: AVX-512 or AVX2 registers under -march=native on x86, whatever SIMD
// exists elsewhere.
typedef float vf __attribute__((vector_size(4 * GS_VEC)));
typedef float vfu __attribute__((vector_size(4 * GS_VEC), aligned(4)));  // an unaligned load or store
constexpr int64_t LANES = HB / VEC;
static_assert(HB % VEC == 0, "the hidden block must be whole registers");

struct Block {  // HB floats in registers
  vf v[LANES];
  void zero() {
#pragma GCC unroll 8
    for (int64_t l = 0; l < LANES; ++l) v[l] = vf{};
  }
  void load(const float* p) {
#pragma GCC unroll 8
    for (int64_t l = 0; l < LANES; ++l) v[l] = *reinterpret_cast<const vfu*>(p + VEC * l);
  }
  void store(float* p) const {
#pragma GCC unroll 8
    for (int64_t l = 0; l < LANES; ++l) *reinterpret_cast<vfu*>(p + VEC * l) = v[l];
  }
  void add(const float* p) {
#pragma GCC unroll 8
    for (int64_t l = 0; l < LANES; ++l) v[l] += *reinterpret_cast<const vfu*>(p + VEC * l);
  }
  void add(const Block& o) {
#pragma GCC unroll 8
    for (int64_t l = 0; l < LANES; ++l) v[l] += o.v[l];
  }
};

}  // namespace

// [ceil(hidden / HB), vector + 1 + cells * tags, HB]: weight [hidden, vector + cells * tags] and
// bias [hidden] blocked (hidden units past `hidden` are zero).
torch::Tensor block_weight(const torch::Tensor& weight_in, const torch::Tensor& bias_in, int64_t vector) {
  TORCH_CHECK(weight_in.dim() == 2 && weight_in.scalar_type() == torch::kFloat32, "weight must be float32 [H, dim]");
  TORCH_CHECK(bias_in.dim() == 1 && bias_in.size(0) == weight_in.size(0) && bias_in.scalar_type() == torch::kFloat32,
              "bias must be float32 [H]");
  auto weight = weight_in.contiguous();
  auto bias = bias_in.contiguous();
  const int64_t hidden = weight.size(0), dim = weight.size(1), columns = dim + 1;
  const int64_t blocks = (hidden + HB - 1) / HB;
  auto out = torch::zeros({blocks, columns, HB}, weight.options());
  const float* w = weight.data_ptr<float>();
  const float* b = bias.data_ptr<float>();
  float* o = out.data_ptr<float>();
  const int64_t tiles = (columns + 255) / 256;
  at::parallel_for(0, blocks * tiles, 1, [&](int64_t lo, int64_t hi) {
    for (int64_t task = lo; task < hi; ++task) {
      const int64_t block = task / tiles, c0 = task % tiles * 256, c1 = std::min(columns, c0 + 256);
      const int64_t h0 = block * HB, count = std::min(HB, hidden - h0);
      float* dst = o + block * columns * HB;
      for (int64_t k = 0; k < count; ++k) {
        const float* src = w + (h0 + k) * dim;
        for (int64_t c = c0; c < c1; ++c) {
          // blocked column order: vector features, bias, grid columns
          const float value = c < vector ? src[c] : (c == vector ? b[h0 + k] : src[c - 1]);
          dst[c * HB + k] = value;
        }
      }
    }
  });
  return out;
}

// z [B, hidden] = the dense rows @ weight^T + bias, from the packed rows and `block_weight`'s blocks.
torch::Tensor forward(const torch::Tensor& rows_in, const torch::Tensor& blocked, int64_t hidden, int64_t vector,
                      int64_t code_offset, int64_t cells, int64_t tags) {
  const Rows rows = check_rows(rows_in, vector, code_offset, cells, tags);
  TORCH_CHECK(blocked.is_contiguous() && blocked.size(1) == vector + 1 + cells * tags && blocked.size(2) == HB,
              "blocked weight has the wrong shape");
  auto z = torch::empty({rows.count, hidden}, rows_in.options());
  const float* wb = blocked.data_ptr<float>();
  float* out = z.data_ptr<float>();
  const int64_t blocks = blocked.size(0), columns = blocked.size(1);
  const int64_t chunks = (cells + CELL_CHUNK - 1) / CELL_CHUNK;
  const int64_t row_blocks = (rows.count + ROW_BLOCK - 1) / ROW_BLOCK;
  at::parallel_for(0, row_blocks, 1, [&](int64_t lo, int64_t hi) {
    std::vector<int32_t> index(ROW_BLOCK * cells);         // per row: the set cells' blocked columns
    std::vector<int32_t> starts(ROW_BLOCK * (chunks + 1));  // per row: where each chunk of cells starts
    alignas(64) float tile[ROW_BLOCK * HB];                // z of the block's rows, one hidden block
    for (int64_t q = lo; q < hi; ++q) {
      const int64_t r0 = q * ROW_BLOCK, n = std::min(ROW_BLOCK, rows.count - r0);
      for (int64_t i = 0; i < n; ++i) {
        const uint8_t* code = rows.codes(r0 + i);
        int32_t* idx = index.data() + i * cells;
        int32_t* start = starts.data() + i * (chunks + 1);
        int32_t set = 0;
        for (int64_t chunk = 0; chunk < chunks; ++chunk) {
          start[chunk] = set;
          const int64_t c1 = std::min(cells, (chunk + 1) * CELL_CHUNK);
          for (int64_t c = chunk * CELL_CHUNK; c < c1; ++c) {  // branch-free compaction
            const int32_t u = code[c];
            idx[set] = static_cast<int32_t>(vector + c * tags) + u;  // + 1 (bias column) - 1 (code)
            set += u != 0;
          }
        }
        start[chunks] = set;
      }
      for (int64_t block = 0; block < blocks; ++block) {
        const float* w = wb + block * columns * HB;
        for (int64_t i = 0; i < n; ++i) {
          float* acc = tile + i * HB;
          const float* x = rows.features(r0 + i);
          for (int64_t k = 0; k < HB; ++k) acc[k] = w[vector * HB + k];
          for (int64_t v = 0; v < vector; ++v) {
            const float xv = x[v];
            for (int64_t k = 0; k < HB; ++k) acc[k] += xv * w[v * HB + k];
          }
        }
        for (int64_t chunk = 0; chunk < chunks; ++chunk) {
          for (int64_t i = 0; i < n; ++i) {
            const int32_t* idx = index.data() + i * cells;
            const int32_t* start = starts.data() + i * (chunks + 1);
            Block acc;
            acc.load(tile + i * HB);
            for (int32_t j = start[chunk]; j < start[chunk + 1]; ++j) acc.add(w + int64_t(idx[j]) * HB);
            acc.store(tile + i * HB);
          }
        }
        const int64_t h0 = block * HB, count = std::min(HB, hidden - h0);
        for (int64_t i = 0; i < n; ++i)
          std::copy(tile + i * HB, tile + i * HB + count, out + (r0 + i) * hidden + h0);
      }
    }
  });
  return z;
}

// (dW [hidden, vector + cells * tags], db [hidden]) of z = X W^T + b for the upstream gradient
// grad [B, hidden] (float32).
std::vector<torch::Tensor> weight_grad(const torch::Tensor& rows_in, const torch::Tensor& grad_in, int64_t vector,
                                       int64_t code_offset, int64_t cells, int64_t tags) {
  const Rows rows = check_rows(rows_in, vector, code_offset, cells, tags);
  TORCH_CHECK(grad_in.dim() == 2 && grad_in.size(0) == rows.count && grad_in.scalar_type() == torch::kFloat32,
              "grad must be float32 [B, hidden]");
  auto grad = grad_in.contiguous();
  const int64_t count = rows.count, hidden = grad.size(1), grid = cells * tags, dim = vector + grid;
  const int64_t blocks = (hidden + HB - 1) / HB;
  auto grad_weight = torch::empty({hidden, dim}, grad.options());
  auto grad_bias = torch::empty({hidden}, grad.options());
  float* gw = grad_weight.data_ptr<float>();
  float* gb = grad_bias.data_ptr<float>();
  // grad blocked [blocks][B][HB] (zero past `hidden`): a hidden block of one row is contiguous
  auto blocked = torch::zeros({blocks, count, HB}, grad.options());
  float* g = blocked.data_ptr<float>();
  const float* gsrc = grad.data_ptr<float>();
  at::parallel_for(0, count, 256, [&](int64_t lo, int64_t hi) {
    for (int64_t r = lo; r < hi; ++r)
      for (int64_t block = 0; block < blocks; ++block) {
        const int64_t h0 = block * HB, n = std::min(HB, hidden - h0);
        std::copy(gsrc + r * hidden + h0, gsrc + r * hidden + h0 + n, g + (block * count + r) * HB);
      }
  });
  // Tasks: one per chunk of DW_CELLS cells (all hidden blocks), and one per hidden block for the
  // vector columns and the bias. A cell task lists the rows of each of its grid columns (CSC,
  // rows ascending), then sums G's rows over them per hidden block, DW_ROWS rows at a time so
  // the part of G being read stays in L1 (128 rows beat 64, 256 and 1,024 in `bench grid-layer`).
  const int64_t cell_tasks = (cells + DW_CELLS - 1) / DW_CELLS;
  at::parallel_for(0, cell_tasks + blocks, 1, [&](int64_t lo, int64_t hi) {
    std::vector<int32_t> begin, next, members, set_rows;
    std::vector<uint16_t> set_columns;
    std::vector<float> partial;
    for (int64_t task = lo; task < hi; ++task) {
      if (task >= cell_tasks) {
        const int64_t block = task - cell_tasks, h0 = block * HB, n = std::min(HB, hidden - h0);
        const float* gblock = g + block * count * HB;
        std::vector<float> sums((vector + 1) * HB, 0.0f);  // vector columns, then the bias
        for (int64_t r = 0; r < count; ++r) {
          const float* x = rows.features(r);
          const float* gr = gblock + r * HB;
          for (int64_t v = 0; v < vector; ++v) {
            const float xv = x[v];
            for (int64_t k = 0; k < HB; ++k) sums[v * HB + k] += xv * gr[k];
          }
          for (int64_t k = 0; k < HB; ++k) sums[vector * HB + k] += gr[k];
        }
        for (int64_t k = 0; k < n; ++k) {
          for (int64_t v = 0; v < vector; ++v) gw[(h0 + k) * dim + v] = sums[v * HB + k];
          gb[h0 + k] = sums[vector * HB + k];
        }
        continue;
      }
      const int64_t c0 = task * DW_CELLS, c1 = std::min(cells, c0 + DW_CELLS), columns = (c1 - c0) * tags;
      // the set cells of the task's cells, row by row (branch-free; rows read at a fixed stride)
      set_rows.resize(count * (c1 - c0) + 1);
      set_columns.resize(count * (c1 - c0) + 1);
      int64_t set = 0;
      for (int64_t r = 0; r < count; ++r) {
        const uint8_t* code = rows.codes(r) + c0;
        for (int64_t c = 0; c < c1 - c0; ++c) {
          const int32_t u = code[c];
          set_rows[set] = static_cast<int32_t>(r);
          set_columns[set] = static_cast<uint16_t>(c * tags + u - 1);
          set += u != 0;
        }
      }
      begin.assign(columns + 1, 0);  // then sorted by column (counting sort: rows stay ascending)
      for (int64_t j = 0; j < set; ++j) ++begin[set_columns[j] + 1];
      for (int64_t col = 0; col < columns; ++col) begin[col + 1] += begin[col];
      next.assign(begin.begin(), begin.end() - 1);
      members.resize(std::max<int64_t>(set, 1));
      for (int64_t j = 0; j < set; ++j) members[next[set_columns[j]]++] = set_rows[j];
      partial.resize(columns * HB);
      for (int64_t block = 0; block < blocks; ++block) {
        const float* gblock = g + block * count * HB;
        const int64_t h0 = block * HB, n = std::min(HB, hidden - h0);
        std::copy(begin.begin(), begin.end() - 1, next.begin());  // per column: the next member
        for (int64_t r0 = 0; r0 < std::max<int64_t>(count, 1); r0 += DW_ROWS) {
          const int32_t r1 = static_cast<int32_t>(std::min(count, r0 + DW_ROWS));
          for (int64_t col = 0; col < columns; ++col) {
            Block even, odd;
            if (r0 == 0) even.zero(); else even.load(partial.data() + col * HB);
            odd.zero();
            int32_t j = next[col];
            const int32_t end = begin[col + 1];
            for (; j + 1 < end && members[j + 1] < r1; j += 2) {  // two chains: the adds' latency overlaps
              even.add(gblock + int64_t(members[j]) * HB);
              odd.add(gblock + int64_t(members[j + 1]) * HB);
            }
            if (j < end && members[j] < r1) even.add(gblock + int64_t(members[j++]) * HB);
            next[col] = j;
            even.add(odd);
            even.store(partial.data() + col * HB);
          }
        }
        for (int64_t col = 0; col < columns; ++col)
          for (int64_t k = 0; k < n; ++k) gw[(h0 + k) * dim + vector + c0 * tags + col] = partial[col * HB + k];
      }
    }
  });
  return {grad_weight, grad_bias};
}

PYBIND11_MODULE(TORCH_EXTENSION_NAME, m) {
  m.def("block_weight", &block_weight, "weight and bias blocked for forward");
  m.def("forward", &forward, "z = X W^T + b from packed grid rows");
  m.def("weight_grad", &weight_grad, "(dW, db) from packed grid rows and dL/dz");
}
