"""Grid sensor: a one-hot tag grid around each robot, in the style of ML-Agents' GridSensor.

The grid has rows x cols square cells of side s [m], centred on the robot and rotating with it:
in the robot frame (u along the heading, v to its left) cell (i, j) covers
u in [(i - rows/2) s, (i + 1 - rows/2) s] and v in [(j - cols/2) s, (j + 1 - cols/2) s], so the
row index grows along the heading and the column index to the robot's left (at heading 0 rows
follow world +x and columns world +y). Cell c = i * cols + j; its tag t is observation column
grid_obs_offset + c * T + t (T = grid_tag_count).

Tags (docs/DESIGN.md §3): 0 wall or obstacle, 1 robot (engaged or not; never the robot itself),
2 + label for a task. A disc tags a cell when it overlaps the cell square (the square's closest
point to the centre strictly within the radius); a wall tags a cell that lies partly outside
the arena. ML-Agents keeps one object per cell; here the highest tag wins (task C > task B >
task A > robot > wall/obstacle), and a cell with nothing is all zeros.

Speed: on Warp's CPU backend every array element a kernel touches costs nanoseconds, so the
kernel touches only what is set. The caller zeroes the rows' grid part first (a memset: about
eight times faster than a store loop in a kernel); then walls are painted per row as the two
column ranges outside the arena (solved, not tested cell by cell), and every disc over the cells
of its bounding box only. Things are painted in rising tag order (walls, obstacles, robots,
tasks) and each paint clears the lower tags of its cell; a task checks for a higher task tag
first. So the highest tag is left whatever the order of the tasks.

The geometry (`disc_cell_range`, `disc_overlaps_cell`, `row_inside_span`) does not depend on
how a tag is stored: the dense writer is `set_cell_tag`; another output form (e.g. the indices
of active (cell, tag) entries per robot) is another writer over the same functions.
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
def set_cell_tag(obs: wp.array2d(dtype=float), row: int, base: int, tag: int, tag_count: int):
    """Dense writer: the cell at obs[row, base:base+T] now holds `tag` unless it holds a higher
    task tag; lower tags are cleared. Walls, obstacles and robots are painted first, in that
    order, so only task tags need the check."""
    if tag >= GRID_TAG_TASK:
        for t in range(tag + 1, tag_count):
            if obs[row, base + t] != 0.0:
                return
    for t in range(tag):
        obs[row, base + t] = 0.0
    obs[row, base + tag] = 1.0


@wp.func
def paint_disc(obs: wp.array2d(dtype=float), row: int, offset: int, tag_count: int,
               u: float, v: float, q: float, s: float, rows: int, cols: int, tag: int):
    """Paints `tag` into every cell that the disc (robot frame (u, v), radius q) overlaps."""
    ri = disc_cell_range(u, q, s, rows)
    rj = disc_cell_range(v, q, s, cols)
    for i in range(ri[0], ri[1] + 1):
        u_lo = (float(i) - float(rows) * 0.5) * s
        for j in range(rj[0], rj[1] + 1):
            if disc_overlaps_cell(u, v, q, u_lo, (float(j) - float(cols) * 0.5) * s, s):
                set_cell_tag(obs, row, offset + (i * cols + j) * tag_count, tag, tag_count)


@wp.kernel
def write_grid(model: ArenaModel, state: ArenaState, from_step: int, obs: wp.array2d(dtype=float)):
    """The one-hot grid of robot (a, r) into obs[a*R + r, grid_obs_offset:] (obs: float32
    [A*R, obs_dim]), in the arenas whose episode step is >= from_step (see write_self_obs);
    that part of the row must be zero on entry (ArenaBatch zeroes it)."""
    a, r = wp.tid()
    if state.episode_step[a] < from_step:
        return
    rows = model.grid_rows
    cols = model.grid_cols
    s = model.grid_cell_size
    tag_count = model.grid_tag_count
    offset = model.grid_obs_offset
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
        for j in range(first):
            obs[row, offset + (i * cols + j) * tag_count + GRID_TAG_WALL] = 1.0
        for j in range(last + 1, cols):
            obs[row, offset + (i * cols + j) * tag_count + GRID_TAG_WALL] = 1.0
    for k in range(state.obstacle_pos.shape[1]):
        d = state.obstacle_pos[a, k] - o
        paint_disc(obs, row, offset, tag_count, wp.dot(d, fwd), wp.dot(d, left), state.obstacle_radius[a, k],
                   s, rows, cols, GRID_TAG_WALL)
    for k in range(state.robot_pos.shape[1]):
        if k != r:
            d = state.robot_pos[a, k] - o
            paint_disc(obs, row, offset, tag_count, wp.dot(d, fwd), wp.dot(d, left), model.robot_radius[a, k],
                       s, rows, cols, GRID_TAG_ROBOT)
    for k in range(state.task_pos.shape[1]):
        label = state.task_label[a, k]
        if label >= 0:
            d = state.task_pos[a, k] - o
            paint_disc(obs, row, offset, tag_count, wp.dot(d, fwd), wp.dot(d, left), model.task_radius[a, k],
                       s, rows, cols, GRID_TAG_TASK + label)
