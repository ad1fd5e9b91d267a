// The body of kernels/grid.py's `paint_empty_band`, a Warp native function (wp.func_native): Warp
// pastes this text into the C++ function it generates, whose parameters are the Python stub's
// arguments under the same names (codes, held_cells, row, o, fwd, left, step, s, rows, cols, outer,
// bounds, ext, u_half, oc_fwd, v_c0, jv0, jv1), typed with Warp's own C++ types (wp::array_t,
// wp::vec_t with its `.c` components) and Warp's wp:: math. It is not a file of its own to compile.
// Where it does not compile (a Warp release that changes those types, a compiler that rejects it),
// the grid sensor warns once and paints the walls with the plain Warp walk instead (the same cells;
// warp_het/sim/arena.py `grid_writer`).
#pragma clang fp contract(off)
// Per grid row, the wall band's column ranges, op for op as write_grid's walk over the rows
// computes them (axis_overlap_span, row_inside_span; no contraction into FMAs, so the same floats
// and the same cells), for 64 rows at a time in a loop the vectorizer runs over 16 rows per
// register; then each range's empty cells are painted wall, and the cells a robot or a task
// holds are listed in held_cells (up to its width; a grid of more than 65,536 cells lists none).
const int top = cols + 1;
const float lo_x = outer.c[0] - ext, hi_x = outer.c[2] + ext, lo_y = outer.c[1] - ext, hi_y = outer.c[3] + ext;
const float in_lo_x = bounds.c[0] + ext, in_hi_x = bounds.c[2] - ext;
const float in_lo_y = bounds.c[1] + ext, in_hi_y = bounds.c[3] - ext;
uint8_t* base = (uint8_t*)codes.data + size_t(row) * codes.strides[0];
const size_t cs = codes.strides[1];
uint16_t* listed = (uint16_t*)((uint8_t*)held_cells.data + size_t(row) * held_cells.strides[0]);
const int cap = rows * cols <= 65536 ? held_cells.shape[1] : 0;
int held = 0;
int run1_first[64], run1_end[64], run2_first[64], run2_end[64];
for (int i0 = 0; i0 < rows; i0 += 64) {
    const int n = rows - i0 < 64 ? rows - i0 : 64;
#pragma clang loop vectorize(enable)
    for (int k = 0; k < n; ++k) {
        const float u_c = (((float)(i0 + k) + 0.5f) - (float)(rows) * 0.5f) * s;
        const bool skip = wp::abs(u_c - oc_fwd) >= u_half;
        const float px = (o.c[0] + fwd.c[0] * u_c) + left.c[0] * v_c0;
        const float py = (o.c[1] + fwd.c[1] * u_c) + left.c[1] * v_c0;
        const float sx = step.c[0], sy = step.c[1];
        // axis_overlap_span(px, sx, lo_x, hi_x, cols) and the same on y
        const bool out_x = px <= lo_x || px >= hi_x, out_y = py <= lo_y || py >= hi_y;
        float ax = sx > 0.0f ? (lo_x - px) / sx : sx < 0.0f ? (hi_x - px) / sx : out_x ? (float)(top) : -2.0f;
        float bx = sx > 0.0f ? (hi_x - px) / sx : sx < 0.0f ? (lo_x - px) / sx : out_x ? -2.0f : (float)(top);
        float ay = sy > 0.0f ? (lo_y - py) / sy : sy < 0.0f ? (hi_y - py) / sy : out_y ? (float)(top) : -2.0f;
        float by = sy > 0.0f ? (hi_y - py) / sy : sy < 0.0f ? (lo_y - py) / sy : out_y ? -2.0f : (float)(top);
        ax = wp::clamp(ax, -2.0f, (float)(top));
        bx = wp::clamp(bx, -2.0f, (float)(top));
        ay = wp::clamp(ay, -2.0f, (float)(top));
        by = wp::clamp(by, -2.0f, (float)(top));
        const int f = wp::max(wp::max(wp::max((int)(wp::floor(ax)) + 1, 0), wp::max((int)(wp::floor(ay)) + 1, 0)), jv0);
        const int l = wp::min(wp::min(wp::min((int)(wp::ceil(bx)) - 1, cols - 1),
                                      wp::min((int)(wp::ceil(by)) - 1, cols - 1)), jv1);
        // row_inside_span: axis_inside_span(px, sx, in_lo_x, in_hi_x, cols) and the same on y
        const bool off_x = px < in_lo_x || px > in_hi_x, off_y = py < in_lo_y || py > in_hi_y;
        float cx = sx > 0.0f ? (in_lo_x - px) / sx : sx < 0.0f ? (in_hi_x - px) / sx : off_x ? (float)(cols) : 0.0f;
        float dx = sx > 0.0f ? (in_hi_x - px) / sx : sx < 0.0f ? (in_lo_x - px) / sx
                 : off_x ? -1.0f : (float)(cols - 1);
        float cy = sy > 0.0f ? (in_lo_y - py) / sy : sy < 0.0f ? (in_hi_y - py) / sy : off_y ? (float)(cols) : 0.0f;
        float dy = sy > 0.0f ? (in_hi_y - py) / sy : sy < 0.0f ? (in_lo_y - py) / sy
                 : off_y ? -1.0f : (float)(cols - 1);
        cx = wp::clamp(cx, -1.0f, (float)(cols));
        dx = wp::clamp(dx, -1.0f, (float)(cols));
        cy = wp::clamp(cy, -1.0f, (float)(cols));
        dy = wp::clamp(dy, -1.0f, (float)(cols));
        int in0 = wp::max(wp::max((int)(wp::ceil(cx)), 0), wp::max((int)(wp::ceil(cy)), 0));
        int in1 = wp::min(wp::min((int)(wp::floor(dx)), cols - 1), wp::min((int)(wp::floor(dy)), cols - 1));
        const bool none = in0 > in1;
        in0 = none ? l + 1 : in0;
        in1 = none ? l : in1;
        run1_first[k] = skip ? 0 : f;
        run1_end[k] = skip ? 0 : wp::min(in0, l + 1);
        run2_first[k] = skip ? 0 : wp::max(in1 + 1, f);
        run2_end[k] = skip ? 0 : l + 1;
    }
    for (int k = 0; k < n; ++k) {
        const int cell0 = (i0 + k) * cols;
        for (int run = 0; run < 2; ++run) {
            const int first = run ? run2_first[k] : run1_first[k], end = run ? run2_end[k] : run1_end[k];
            for (int j = first; j < end; ++j) {
                uint8_t* c = base + size_t(cell0 + j) * cs;
                if (*c == 0) {
                    *c = 1;
                } else if (*c != 1) {
                    if (held < cap) listed[held] = (uint16_t)(cell0 + j);
                    ++held;
                }
            }
        }
    }
}
return held <= cap ? held : -1;
