"""Grid sensor: a one-hot tag grid around each robot, in the style of ML-Agents' GridSensor.

The grid has rows x cols square cells of side s [m], centred on the robot and rotating with it:
in the robot frame (u along the heading, v to its left) cell (i, j) covers
u in [(i - rows/2) s, (i + 1 - rows/2) s] and v in [(j - cols/2) s, (j + 1 - cols/2) s], so the
row index grows along the heading and the column index to the robot's left (at heading 0 rows
follow world +x and columns world +y). Cell c = i * cols + j. The kernel writes one uint8 code
per cell, 0 for an empty cell and 1 + t for tag t: the packed row of warp_het/sim/layout.py, whose
dense view (the policy's input) puts tag t of cell c at column vector + c * T + t.

Tags (docs/DESIGN.md §3): 0 wall or obstacle, 1 robot (engaged or not; never the robot itself),
2 + label for a task. A disc tags a cell when it overlaps the cell square (the square's closest
point to the centre strictly within the radius); a wall tags a cell that lies partly outside
the arena. ML-Agents keeps one object per cell; here the highest tag wins (task C > task B >
task A > robot > wall/obstacle), and a cell with nothing is code 0 (all zeros in the dense view).

Speed: on Warp's CPU backend every array element a kernel touches costs nanoseconds, so the
kernel touches only what is set, one byte per cell (a dense float32 one-hot row is 20x the
memory: 32 KB against 1.6 KB for 40 x 40 x 5). The caller zeroes the code bytes first (a memset);
then walls are painted per row as the two column ranges outside the arena (solved, not tested
cell by cell; four cells a uint32 store when cols is a multiple of 4: 12 ms less per 1024-arena
step than a byte per cell, the same bytes), and every disc over the cells of its bounding box only, each cell keeping the
largest code painted into it, so the highest tag is left whatever the order.
"""

import warp as wp

from .structs import ArenaModel, ArenaState

wp.set_module_options({"enable_backward": False, "optimization_level": 3})

GRID_TAG_WALL = wp.constant(0)
GRID_TAG_ROBOT = wp.constant(1)
GRID_TAG_TASK = wp.constant(2)


@wp.func
def disc_cell_range(centre: float, radius: float, s: float, count: int) -> wp.vec2i:
    """First and last cell index along one grid axis (count cells of side s, centred at 0) that
    the interval centre +- radius touches; first > last when it misses the grid."""
    half = float(count) * 0.5
    lo = wp.clamp((centre - radius) / s + half, -1.0, float(count))
    hi = wp.clamp((centre + radius) / s + half, -1.0, float(count))
    return wp.vec2i(wp.max(int(wp.floor(lo)), 0), wp.min(int(wp.floor(hi)), count - 1))


@wp.func
def disc_overlaps_cell(u: float, v: float, q: float, u_lo: float, v_lo: float, s: float) -> bool:
    """Whether the disc (centre (u, v), radius q) overlaps the square [u_lo, u_lo+s] x [v_lo, v_lo+s]."""
    du = wp.max(wp.max(u_lo - u, u - (u_lo + s)), 0.0)
    dv = wp.max(wp.max(v_lo - v, v - (v_lo + s)), 0.0)
    return du * du + dv * dv < q * q


@wp.func
def axis_inside_span(p: float, step: float, lo: float, hi: float, count: int) -> wp.vec2i:
    """The j range (inclusive, clamped to [0, count-1]; first > last if empty) with
    lo <= p + step * j <= hi."""
    a = float(0.0)
    b = float(count - 1)
    if step > 0.0:
        a = (lo - p) / step
        b = (hi - p) / step
    elif step < 0.0:
        a = (hi - p) / step
        b = (lo - p) / step
    elif p < lo or p > hi:
        a = float(count)
        b = -1.0
    a = wp.clamp(a, -1.0, float(count))
    b = wp.clamp(b, -1.0, float(count))
    return wp.vec2i(wp.max(int(wp.ceil(a)), 0), wp.min(int(wp.floor(b)), count - 1))


@wp.func
def row_inside_span(centre0: wp.vec2, step: wp.vec2, ext: float, bounds: wp.vec4, count: int) -> wp.vec2i:
    """Columns j of one grid row whose cells (centres centre0 + step * j, axis-aligned extent
    +- ext) lie wholly inside `bounds`: an inclusive range, first > last if none."""
    jx = axis_inside_span(centre0[0], step[0], bounds[0] + ext, bounds[2] - ext, count)
    jy = axis_inside_span(centre0[1], step[1], bounds[1] + ext, bounds[3] - ext, count)
    return wp.vec2i(wp.max(jx[0], jy[0]), wp.min(jx[1], jy[1]))


@wp.func
def set_cell_code(codes: wp.array2d(dtype=wp.uint8), row: int, cell: int, tag: int):
    """The cell now holds `tag` (code 1 + tag) unless it holds a higher one: the highest tag wins."""
    code = wp.uint8(tag + 1)
    if codes[row, cell] < code:
        codes[row, cell] = code


@wp.func
def paint_disc(codes: wp.array2d(dtype=wp.uint8), row: int, u: float, v: float, q: float, s: float, rows: int,
               cols: int, tag: int):
    """Paints `tag` into every cell that the disc (robot frame (u, v), radius q) overlaps.

    A disc whose cell box is at most 3 x 3 (every task and robot of the presets) takes the
    branch-free path: all 9 cells of a fixed box, each kept or rewritten unchanged by a select,
    so no mispredicted branch per cell (2x faster here than the loop below, same cells)."""
    ri = disc_cell_range(u, q, s, rows)
    rj = disc_cell_range(v, q, s, cols)
    if ri[0] > ri[1] or rj[0] > rj[1]:
        return  # off the grid (about 40% of the tasks of a 20 m arena for a robot off its centre)
    if ri[1] - ri[0] <= 2 and rj[1] - rj[0] <= 2:
        code = wp.uint8(tag + 1)
        for di in range(3):
            i = wp.min(ri[0] + di, rows - 1)
            u_lo = (float(i) - float(rows) * 0.5) * s
            for dj in range(3):
                j = wp.min(rj[0] + dj, cols - 1)
                cell = i * cols + j
                old = codes[row, cell]
                hit = ri[0] + di <= ri[1] and rj[0] + dj <= rj[1] and code > old
                if hit:
                    hit = disc_overlaps_cell(u, v, q, u_lo, (float(j) - float(cols) * 0.5) * s, s)
                codes[row, cell] = wp.where(hit, code, old)
        return
    for i in range(ri[0], ri[1] + 1):
        u_lo = (float(i) - float(rows) * 0.5) * s
        for j in range(rj[0], rj[1] + 1):
            if disc_overlaps_cell(u, v, q, u_lo, (float(j) - float(cols) * 0.5) * s, s):
                set_cell_code(codes, row, i * cols + j, tag)


@wp.func
def wall_bytes(k: int) -> wp.uint32:
    """The wall code (1) in the k lowest bytes of a little-endian word, 0 in the others (k in 0..4)."""
    k = wp.clamp(k, 0, 4)
    if k == 4:
        return wp.uint32(0x01010101)
    return wp.uint32(0x01010101) & ((wp.uint32(1) << wp.uint32(8 * k)) - wp.uint32(1))


@wp.func
def paint_wall_words(words: wp.array2d(dtype=wp.uint32), row: int, base: int, count: int, first: int, last: int):
    """Walls of one grid row of 4 * count cells (words base .. base + count - 1 of the row's
    codes, 4 cells a word): every cell before `first` and after `last`, a word at a time, on
    zeroed codes (4x fewer stores than one per cell)."""
    full = first / 4
    for w in range(full):
        words[row, base + w] = wp.uint32(0x01010101)
    for w in range((last + 1) / 4, count):
        words[row, base + w] = wp.uint32(0x01010101) ^ wall_bytes(last + 1 - 4 * w)
    if full < count:
        words[row, base + full] = words[row, base + full] | wall_bytes(first - 4 * full)


@wp.kernel
def write_grid(model: ArenaModel, state: ArenaState, from_step: int, codes: wp.array2d(dtype=wp.uint8),
               words: wp.array2d(dtype=wp.uint32)):
    """The cell codes of robot (a, r) into codes[a*R + r, :] (uint8 [A*R, rows*cols]: the packed
    rows' code bytes, sim/layout.py; `words` is the same memory as uint32 [A*R, rows*cols // 4],
    used for the walls when cols is a multiple of 4), in the arenas whose episode step is >= from_step (see
    write_self_obs); those rows must be zero on entry (ArenaBatch zeroes them)."""
    a, r = wp.tid()
    if state.episode_step[a] < from_step:
        return
    rows = model.grid_rows
    cols = model.grid_cols
    s = model.grid_cell_size
    row = a * state.robot_pos.shape[1] + r
    o = state.robot_pos[a, r]
    cos_h = wp.cos(state.robot_heading[a, r])
    sin_h = wp.sin(state.robot_heading[a, r])
    fwd = wp.vec2(cos_h, sin_h)
    left = wp.vec2(-sin_h, cos_h)
    # Walls: a cell rotated by the heading lies partly outside the box when its axis-aligned
    # extent, (|cos| + |sin|) s / 2 about its centre on both axes, does.
    ext = (wp.abs(cos_h) + wp.abs(sin_h)) * s * 0.5
    step = left * s
    for i in range(rows):
        centre0 = o + fwd * ((float(i) + 0.5 - float(rows) * 0.5) * s) + left * ((0.5 - float(cols) * 0.5) * s)
        span = row_inside_span(centre0, step, ext, model.bounds, cols)
        first = wp.min(span[0], cols)
        last = wp.max(span[1], first - 1)
        if cols % 4 == 0:
            paint_wall_words(words, row, i * cols / 4, cols / 4, first, last)
        else:
            wall = wp.uint8(GRID_TAG_WALL + 1)  # the first paint: a plain store
            for j in range(first):
                codes[row, i * cols + j] = wall
            for j in range(last + 1, cols):
                codes[row, i * cols + j] = wall
    for k in range(state.obstacle_pos.shape[1]):
        d = state.obstacle_pos[a, k] - o
        paint_disc(codes, row, wp.dot(d, fwd), wp.dot(d, left), state.obstacle_radius[a, k],
                   s, rows, cols, GRID_TAG_WALL)
    for k in range(state.robot_pos.shape[1]):
        if k != r:
            d = state.robot_pos[a, k] - o
            paint_disc(codes, row, wp.dot(d, fwd), wp.dot(d, left), model.robot_radius[a, k],
                       s, rows, cols, GRID_TAG_ROBOT)
    for k in range(state.task_pos.shape[1]):
        label = state.task_label[a, k]
        if label >= 0:
            d = state.task_pos[a, k] - o
            paint_disc(codes, row, wp.dot(d, fwd), wp.dot(d, left), model.task_radius[a, k],
                       s, rows, cols, GRID_TAG_TASK + label)
