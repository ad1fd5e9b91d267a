"""Grid sensor: a one-hot tag grid around each robot, ML-Agents' GridSensor with its BoxOverlapChecker.

The grid has rows x cols square cells of side s [m], centred on the robot and rotating with it:
in the robot frame (u along the heading, v to its left) cell (i, j) covers
u in [(i - rows/2) s, (i + 1 - rows/2) s] and v in [(j - cols/2) s, (j + 1 - cols/2) s], so the
row index grows along the heading and the column index to the robot's left (at heading 0 rows
follow world +x and columns world +y). Cell c = i * cols + j. The kernel writes one uint8 code
per cell, 0 for an empty cell and 1 + t for tag t: the packed row of warp_het/obs_layout.py, whose
dense view (the policy's input) puts tag t of cell c at column vector + c * T + t.

What a cell sees is what overlaps it, as ML-Agents' Physics.OverlapBox per cell (docs/DESIGN.md
§3). Tags: 0 wall or obstacle, 1 robot (engaged or not; never the robot itself), 2 + label for a
task. A disc tags a cell when it overlaps the cell square (the square's closest point to the
centre strictly within the radius). The walls are box colliders `grid_wall_thickness` thick just
outside the bounds: a cell is a wall where it overlaps that band (exact rotated-square test), and
beyond the band nothing is seen. Where several things overlap a cell the one closest to the
robot wins (ML-Agents' ProcessClosestColliders): the smallest distance from the robot to the
thing's point closest to the cell centre, ties to the higher tag.

Speed: on Warp's CPU backend every array element a kernel touches costs nanoseconds, so the
kernel touches only what is set, one byte per cell. The caller zeroes the code bytes first (a
memset) and packs every disc of an arena into one table (`pack_things`: position, radius, tag),
so the loops over things read one array without a branch on the kind of thing. A first pass
marks, without a branch, the things that may touch the grid (about a third of a 20 m arena's
tasks are a cell or more off the grid of a robot away from its centre); only those are painted,
each over the cells of its bounding box. Then the walls, per row as at most two column ranges
(solved, not tested cell by cell) in native code (`paint_empty_band`, the rows' ranges 16 at a
time in vector registers). Where a disc meets a cell that another disc holds (a few cells a row)
it compares its distance with the holder's (named by a scratch owner byte per cell), and a wall
cell that a disc holds compares the band's distance with that disc's, so every cell ends with
its closest thing whatever the painting order (tests/test_grid.py holds the kernel to the
float64 reference and to any order). Painting the walls last means no cell ever needs the
band's owner byte. The hot geometry takes max and clamp without wp.max's and wp.clamp's NaN
checks (`fmax`, `fclamp`: no NaN reaches them; same results). Every step of this was checked to
give the same bytes as the kernel before it (`python -m warp_het.bench.grid_bytes`) and timed by
the per-kernel split of `python -m warp_het.bench sim --sensor grid --profile 1024`.

Native code and its fallback: the body of `paint_empty_band` is C++ in grid_band.cpp (package
data beside this module, read with the builtin `open`, as this package imports only warp), a Warp
native function written against Warp's own C++ types, which a Warp release may change.
`write_grid_kernel()` makes the kernel with it, in a Warp module of its own, so a body that does
not compile fails that kernel alone; `write_grid_kernel(None)` makes the same kernel with the plain
Warp walk over the rows in its place (the same cells, slower; tests/test_grid.py holds the two
equal byte for byte). This package does not choose: warp_het/sim/arena.py's `grid_writer` does,
once per process: the native kernel, compiled there and then, unless the environment sets
WARP_HET_GRID_NATIVE=0 or it does not compile, then the plain one (after one RuntimeWarning naming
that switch).
"""

import warp as wp

from .structs import ArenaModel, ArenaState

# Without LLVM's vectorizers: they pack this kernel's scalar geometry into shuffled vector registers,
# and write_grid is faster without (same bits; `python -m warp_het.bench sim --sensor grid --profile
# 1024`). The one loop that gains from them, over the rows' wall ranges in `paint_empty_band`,
# asks for them by a pragma.
_FLAGS = (wp.config.cpu_compiler_flags or "-march=native") + " -fno-slp-vectorize -fno-vectorize"
_OPTIONS = {"enable_backward": False, "optimization_level": 3, "cpu_compiler_flags": _FLAGS}
wp.set_module_options(_OPTIONS)

GRID_TAG_WALL = wp.constant(0)
GRID_TAG_ROBOT = wp.constant(1)
GRID_TAG_TASK = wp.constant(2)
GRID_HELD_CAP = 64
"""Width of the held-cells scratch (uint16 [A*R, GRID_HELD_CAP]): the wall band's cells a robot or a
task holds, listed by `paint_empty_band` for write_grid to settle; a row with more (or a grid of
more than 65,536 cells) settles them by walking its band again."""


@wp.func
def fclamp(x: float, lo: float, hi: float) -> float:
    """wp.clamp(x, lo, hi) for an x that is never NaN, without wp.clamp's NaN checks."""
    return wp.where(x < lo, lo, wp.where(x > hi, hi, x))


@wp.func
def disc_cell_range(centre: float, radius: float, s: float, count: int) -> wp.vec2i:
    """First and last cell index along one grid axis (count cells of side s, centred at 0) that
    the interval centre +- radius touches; first > last when it misses the grid."""
    half = float(count) * 0.5
    lo = fclamp((centre - radius) / s + half, -1.0, float(count))
    hi = fclamp((centre + radius) / s + half, -1.0, float(count))
    return wp.vec2i(wp.max(int(wp.floor(lo)), 0), wp.min(int(wp.floor(hi)), count - 1))


@wp.func
def fmax(a: float, b: float) -> float:
    """max(a, b) for operands that are never NaN: one instruction (wp.max checks for NaN); the
    larger of two equal values may differ from wp.max's only in the sign of a zero."""
    return wp.where(a > b, a, b)


@wp.func
def disc_overlaps_cell(u: float, v: float, q: float, u_lo: float, v_lo: float, s: float) -> bool:
    """Whether the disc (centre (u, v), radius q) overlaps the square [u_lo, u_lo+s] x [v_lo, v_lo+s]."""
    du = fmax(fmax(u_lo - u, u - (u_lo + s)), 0.0)
    dv = fmax(fmax(v_lo - v, v - (v_lo + s)), 0.0)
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
def axis_overlap_span(p: float, step: float, lo: float, hi: float, count: int) -> wp.vec2i:
    """The j range (inclusive, clamped to [0, count-1]; first > last if empty) with
    lo < p + step * j < hi (strict: touching is not overlapping)."""
    a = float(-2.0)
    b = float(count + 1)
    if step > 0.0:
        a = (lo - p) / step
        b = (hi - p) / step
    elif step < 0.0:
        a = (hi - p) / step
        b = (lo - p) / step
    elif p <= lo or p >= hi:
        a = float(count + 1)
        b = -2.0
    a = wp.clamp(a, -2.0, float(count + 1))
    b = wp.clamp(b, -2.0, float(count + 1))
    return wp.vec2i(wp.max(int(wp.floor(a)) + 1, 0), wp.min(int(wp.ceil(b)) - 1, count - 1))


@wp.func
def row_inside_span(centre0: wp.vec2, step: wp.vec2, ext: float, bounds: wp.vec4, count: int) -> wp.vec2i:
    """Columns j of one grid row whose cells (centres centre0 + step * j, axis-aligned extent
    +- ext) lie wholly inside `bounds`: an inclusive range, first > last if none."""
    jx = axis_inside_span(centre0[0], step[0], bounds[0] + ext, bounds[2] - ext, count)
    jy = axis_inside_span(centre0[1], step[1], bounds[1] + ext, bounds[3] - ext, count)
    return wp.vec2i(wp.max(jx[0], jy[0]), wp.min(jx[1], jy[1]))


@wp.func
def grown(bounds: wp.vec4, w: float) -> wp.vec4:
    """`bounds` (x0, y0, x1, y1) grown by w on every side: the walls' outer edge."""
    return wp.vec4(bounds[0] - w, bounds[1] - w, bounds[2] + w, bounds[3] + w)


@wp.func
def box_half_projection(box: wp.vec4, axis: wp.vec2) -> float:
    """Half the length of the axis-aligned box's projection onto the unit vector `axis`."""
    return 0.5 * ((box[2] - box[0]) * wp.abs(axis[0]) + (box[3] - box[1]) * wp.abs(axis[1]))


@wp.func
def box_centre(box: wp.vec4) -> wp.vec2:
    return wp.vec2(0.5 * (box[0] + box[2]), 0.5 * (box[1] + box[3]))


@wp.func
def band_point_distance_sq(c: wp.vec2, o: wp.vec2, bounds: wp.vec4, w: float) -> float:
    """Squared distance from the robot at o to the wall band's point closest to the cell centre c
    (Collider.ClosestPoint of the walls): c itself in the band, the nearest wall face from
    inside the arena, the band's outer edge from beyond it."""
    outer = grown(bounds, w)
    x = wp.vec2(wp.clamp(c[0], outer[0], outer[2]), wp.clamp(c[1], outer[1], outer[3]))
    if c[0] > bounds[0] and c[0] < bounds[2] and c[1] > bounds[1] and c[1] < bounds[3]:
        d0 = c[0] - bounds[0]
        d1 = bounds[2] - c[0]
        d2 = c[1] - bounds[1]
        d3 = bounds[3] - c[1]
        m = wp.min(wp.min(d0, d1), wp.min(d2, d3))
        if m == d0:
            x = wp.vec2(bounds[0], c[1])
        elif m == d1:
            x = wp.vec2(bounds[2], c[1])
        elif m == d2:
            x = wp.vec2(c[0], bounds[1])
        else:
            x = wp.vec2(c[0], bounds[3])
    return wp.length_sq(x - o)


@wp.func
def disc_point_distance_sq(p: wp.vec2, q: float, c: wp.vec2, o: wp.vec2) -> float:
    """Squared distance from the robot at o to the disc's (centre p, radius q) point closest to c."""
    d = c - p
    n = wp.length(d)
    x = c
    if n > q:
        x = p + d * (q / n)
    return wp.length_sq(x - o)


GRID_CLASH_RESCAN = wp.constant(1 << 9)


@wp.func
def paint_disc(codes: wp.array2d(dtype=wp.uint8), owner: wp.array2d(dtype=wp.uint8), row: int, u: float, v: float,
               q: float, s: float, rows: int, cols: int, tag: int, thing: int) -> int:
    """Paints `tag` (and owner `thing`) into every empty cell that the disc (robot frame (u, v),
    radius q) overlaps; returns the cells it overlaps that something else holds, for the
    kernel to settle (closest wins): bit 3 di + dj of its 3 x 3 box, or GRID_CLASH_RESCAN for a
    bigger box (0: none, for most discs).

    A disc whose cell box is at most 3 x 3 (every task and robot of the presets) takes the
    branch-free path: all 9 cells of a fixed box, each kept or rewritten unchanged by a select,
    so no mispredicted branch per cell (faster than the loop below, same cells)."""
    if wp.abs(u) - q > (float(rows) * 0.5 + 1.0) * s or wp.abs(v) - q > (float(cols) * 0.5 + 1.0) * s:
        return 0  # a cell or more off the grid (about 40% of the tasks of a 20 m arena for a robot off its centre)
    ri = disc_cell_range(u, q, s, rows)
    rj = disc_cell_range(v, q, s, cols)
    if ri[0] > ri[1] or rj[0] > rj[1]:
        return 0
    code = wp.uint8(tag + 1)
    mine = wp.uint8(thing)
    clashes = int(0)
    if ri[1] - ri[0] <= 2 and rj[1] - rj[0] <= 2:
        for di in range(3):
            i = wp.min(ri[0] + di, rows - 1)
            u_lo = (float(i) - float(rows) * 0.5) * s
            for dj in range(3):
                j = wp.min(rj[0] + dj, cols - 1)
                cell = i * cols + j
                old = codes[row, cell]
                hit = ri[0] + di <= ri[1] and rj[0] + dj <= rj[1]
                if hit:
                    hit = disc_overlaps_cell(u, v, q, u_lo, (float(j) - float(cols) * 0.5) * s, s)
                free = hit and old == wp.uint8(0)
                if hit and not free:
                    clashes = clashes | (1 << (3 * di + dj))
                codes[row, cell] = wp.where(free, code, old)
                owner[row, wp.where(free, cell, rows * cols)] = mine  # else its spare last column: no load
        return clashes
    for i in range(ri[0], ri[1] + 1):
        u_lo = (float(i) - float(rows) * 0.5) * s
        for j in range(rj[0], rj[1] + 1):
            cell = i * cols + j
            if disc_overlaps_cell(u, v, q, u_lo, (float(j) - float(cols) * 0.5) * s, s):
                if codes[row, cell] == wp.uint8(0):
                    codes[row, cell] = code
                    owner[row, cell] = mine
                else:
                    clashes = GRID_CLASH_RESCAN
    return clashes


@wp.func
def closer(d: float, tag: int, theirs: float, their_tag: int) -> bool:
    """Whether a thing at (squared) distance d with `tag` wins a cell from one at `theirs` with
    `their_tag`: nearer, or as near with a higher tag (so no order of painting matters)."""
    return d < theirs or (d == theirs and tag > their_tag)


@wp.func
def thing_distance_sq(thing: int, a: int, c: wp.vec2, o: wp.vec2, things: wp.array2d(dtype=wp.vec4)) -> float:
    """disc_point_distance_sq of the disc with owner id `thing` of arena a."""
    t = things[a, thing - 1]
    return disc_point_distance_sq(wp.vec2(t[0], t[1]), t[2], c, o)


@wp.func
def cell_centre(i: int, j: int, o: wp.vec2, fwd: wp.vec2, left: wp.vec2, s: float, rows: int, cols: int) -> wp.vec2:
    """World position of the centre of cell (i, j) of the grid of the robot at o."""
    u_lo = (float(i) - float(rows) * 0.5) * s
    v_lo = (float(j) - float(cols) * 0.5) * s
    return o + fwd * (u_lo + 0.5 * s) + left * (v_lo + 0.5 * s)


@wp.func
def settle_cell(codes: wp.array2d(dtype=wp.uint8), owner: wp.array2d(dtype=wp.uint8), row: int, i: int, j: int,
                a: int, thing: int, tag: int, p: wp.vec2, q: float, o: wp.vec2, fwd: wp.vec2, left: wp.vec2, s: float,
                rows: int, cols: int, things: wp.array2d(dtype=wp.vec4)):
    """Cell (i, j), which disc `thing` (tag, centre p, radius q) overlaps and another disc holds,
    goes to the nearer of the two."""
    cell = i * cols + j
    c = cell_centre(i, j, o, fwd, left, s, rows, cols)
    theirs = thing_distance_sq(int(owner[row, cell]), a, c, o, things)
    if closer(disc_point_distance_sq(p, q, c, o), tag, theirs, int(codes[row, cell]) - 1):
        codes[row, cell] = wp.uint8(tag + 1)
        owner[row, cell] = wp.uint8(thing)


@wp.func
def settle_disc(codes: wp.array2d(dtype=wp.uint8), owner: wp.array2d(dtype=wp.uint8), row: int, a: int, thing: int,
                tag: int, p: wp.vec2, q: float, u: float, v: float, clashes: int, o: wp.vec2, fwd: wp.vec2,
                left: wp.vec2, s: float, rows: int, cols: int, things: wp.array2d(dtype=wp.vec4)):
    """Settles the cells that disc `thing` (robot frame (u, v)) overlaps but found held
    (`clashes` from paint_disc): the set bits of its 3 x 3 box, or every held cell of a bigger box."""
    ri = disc_cell_range(u, q, s, rows)
    rj = disc_cell_range(v, q, s, cols)
    if clashes == GRID_CLASH_RESCAN:
        for i in range(ri[0], ri[1] + 1):
            u_lo = (float(i) - float(rows) * 0.5) * s
            for j in range(rj[0], rj[1] + 1):
                cell = i * cols + j
                if codes[row, cell] == wp.uint8(0) or int(owner[row, cell]) == thing:
                    continue
                if disc_overlaps_cell(u, v, q, u_lo, (float(j) - float(cols) * 0.5) * s, s):
                    settle_cell(codes, owner, row, i, j, a, thing, tag, p, q, o, fwd, left, s, rows, cols,
                                things)
        return
    bits = clashes
    while bits != 0:  # one pass per set bit, lowest first (faster than walking the 3 x 3 box)
        b = wp.bit_count((bits & (-bits)) - 1)
        bits = bits & (bits - 1)
        settle_cell(codes, owner, row, ri[0] + b / 3, rj[0] + b % 3, a, thing, tag, p, q, o, fwd, left, s, rows, cols,
                    things)


@wp.func
def paint_band_cell(codes: wp.array2d(dtype=wp.uint8), owner: wp.array2d(dtype=wp.uint8), row: int, i: int, j: int,
                    a: int, o: wp.vec2, fwd: wp.vec2, left: wp.vec2, s: float, rows: int, cols: int, bounds: wp.vec4,
                    w: float, things: wp.array2d(dtype=wp.vec4)):
    """Cell (i, j), which overlaps the wall band, after every disc is painted: a wall if empty or
    if the band is nearer than the disc holding it (an obstacle holds it as a wall either way)."""
    cell = i * cols + j
    old = codes[row, cell]
    if old == wp.uint8(0):
        codes[row, cell] = wp.uint8(GRID_TAG_WALL + 1)
    elif old != wp.uint8(GRID_TAG_WALL + 1):
        c = cell_centre(i, j, o, fwd, left, s, rows, cols)
        theirs = thing_distance_sq(int(owner[row, cell]), a, c, o, things)
        if closer(band_point_distance_sq(c, o, bounds, w), GRID_TAG_WALL, theirs, int(old) - 1):
            codes[row, cell] = wp.uint8(GRID_TAG_WALL + 1)


BAND_SOURCE = __file__[:max(__file__.rfind("/"), __file__.rfind("\\")) + 1] + "grid_band.cpp"
"""Path of the C++ body of `paint_empty_band` (package data beside this module)."""


def read_band(path: str = BAND_SOURCE) -> str:
    """The text of a `paint_empty_band` body (default grid_band.cpp)."""
    with open(path, encoding="utf-8") as source:
        return source.read()


def native_band(snippet: str):
    """`paint_empty_band` with the C++ body `snippet` (grid_band.cpp's text): a Warp native
    function, compiled only into a kernel that calls it (`write_grid_kernel`). Each call makes a new
    function, so two bodies (a broken one in a test) never replace one another."""

    @wp.func_native(snippet)  # as a decorator: Warp takes a native stub's return type only from this syntax
    def paint_empty_band(codes: wp.array2d(dtype=wp.uint8), held_cells: wp.array2d(dtype=wp.uint16), row: int,
                         o: wp.vec2, fwd: wp.vec2, left: wp.vec2, step: wp.vec2, s: float, rows: int, cols: int,
                         outer: wp.vec4, bounds: wp.vec4, ext: float, u_half: float, oc_fwd: float, v_c0: float,
                         jv0: int, jv1: int) -> int:
        """Paints wall into every empty cell of the wall band in codes[row] (the cells write_grid's walk
        over the rows visits: the same ranges, from the same floats) and lists in held_cells[row] the
        band's cells that a robot or a task holds; returns how many, or -1 if it could not list them
        all (more than GRID_HELD_CAP, or a grid of more than 65,536 cells, whose indices a uint16
        cannot hold). The arguments are write_grid's names for the robot's grid and walls.
        Native code because Warp compiles a loop of its own one iteration at a time: this one computes
        16 rows' ranges at once (write_grid's walls faster; `python -m warp_het.bench sim --sensor grid
        --profile 1024`)."""
        ...

    return paint_empty_band


def paint_walls_function(band=None):
    """`paint_walls` painting the band's ranges with `band` (a `native_band` function), or, with
    None, by the plain walk over the rows alone (tests/test_grid.py holds the two equal)."""

    @wp.func
    def paint_walls(codes: wp.array2d(dtype=wp.uint8), owner: wp.array2d(dtype=wp.uint8),
                    held_cells: wp.array2d(dtype=wp.uint16), row: int, a: int, o: wp.vec2, fwd: wp.vec2,
                    left: wp.vec2, s: float, rows: int, cols: int, bounds: wp.vec4, w: float,
                    things: wp.array2d(dtype=wp.vec4)):
        """The wall band into codes[row] (robot of arena a at o, heading fwd), after every disc."""
        # Walls, last: per row, the cells overlapping the grown box (separating axes: world x and y
        # on the cell's axis-aligned extent, (|cos| + |sin|) s / 2 about its centre; the grid's own
        # axes on the box's projections) less those wholly inside the arena: two column ranges.
        # paint_empty_band (`band`) paints their empty cells and lists the held ones, which are
        # settled here; if it could not list them all (or there is no `band`), the walk over the
        # rows below visits every band cell again (painting the empty ones where it did not).
        outer = grown(bounds, w)
        oc = box_centre(outer) - o
        u_half = box_half_projection(outer, fwd) + 0.5 * s
        v_half = box_half_projection(outer, left) + 0.5 * s
        v_c0 = (0.5 - float(cols) * 0.5) * s
        jv = axis_overlap_span(v_c0, s, wp.dot(oc, left) - v_half, wp.dot(oc, left) + v_half, cols)
        ext = (wp.abs(fwd[0]) + wp.abs(fwd[1])) * s * 0.5
        step = left * s
        if wp.static(band is not None):
            n_held = band(codes, held_cells, row, o, fwd, left, step, s, rows, cols, outer, bounds, ext, u_half,
                          wp.dot(oc, fwd), v_c0, jv[0], jv[1])
            if n_held >= 0:
                for t in range(n_held):
                    cell = int(held_cells[row, t])
                    paint_band_cell(codes, owner, row, cell / cols, cell % cols, a, o, fwd, left, s, rows, cols,
                                    bounds, w, things)
                return
        for i in range(rows):
            u_c = (float(i) + 0.5 - float(rows) * 0.5) * s
            if wp.abs(u_c - wp.dot(oc, fwd)) >= u_half:
                continue
            centre0 = o + fwd * u_c + left * v_c0
            jx = axis_overlap_span(centre0[0], step[0], outer[0] - ext, outer[2] + ext, cols)
            jy = axis_overlap_span(centre0[1], step[1], outer[1] - ext, outer[3] + ext, cols)
            first = wp.max(wp.max(jx[0], jy[0]), jv[0])
            last = wp.min(wp.min(jx[1], jy[1]), jv[1])
            inside = row_inside_span(centre0, step, ext, bounds, cols)
            if inside[0] > inside[1]:
                inside = wp.vec2i(last + 1, last)
            for j in range(first, wp.min(inside[0], last + 1)):
                paint_band_cell(codes, owner, row, i, j, a, o, fwd, left, s, rows, cols, bounds, w, things)
            for j in range(wp.max(inside[1] + 1, first), last + 1):
                paint_band_cell(codes, owner, row, i, j, a, o, fwd, left, s, rows, cols, bounds, w, things)

    return paint_walls


@wp.kernel
def pack_things(model: ArenaModel, state: ArenaState, things: wp.array2d(dtype=wp.vec4)):
    """things[a, k] = (x, y, radius, grid tag) of thing k of arena a (owner id k + 1: obstacles,
    robots, then tasks), the tag -1 for a task not present: what write_grid reads of the things."""
    a, k = wp.tid()
    n_obstacle = state.obstacle_pos.shape[1]
    n_robot = state.robot_pos.shape[1]
    p = wp.vec2(0.0, 0.0)
    q = float(0.0)
    tag = int(-1)
    if k < n_obstacle:
        p = state.obstacle_pos[a, k]
        q = state.obstacle_radius[a, k]
        tag = GRID_TAG_WALL
    elif k < n_obstacle + n_robot:
        p = state.robot_pos[a, k - n_obstacle]
        q = model.robot_radius[a, k - n_obstacle]
        tag = GRID_TAG_ROBOT
    else:
        label = state.task_label[a, k - n_obstacle - n_robot]
        p = state.task_pos[a, k - n_obstacle - n_robot]
        q = model.task_radius[a, k - n_obstacle - n_robot]
        if label >= 0:
            tag = GRID_TAG_TASK + label
    things[a, k] = wp.vec4(p[0], p[1], q, float(tag))


_WRITERS: dict = {}


def write_grid_kernel(band_source: str | None = BAND_SOURCE):
    """The `write_grid` kernel whose walls take their ranges from the native `paint_empty_band`
    with the C++ body in the file `band_source` (default grid_band.cpp), or, with None, the
    plain Warp walk over the rows (the same cells, slower): one per source, made once (each in a
    Warp module of its own, compiled at its first launch or `wp.load_module(kernel.module)`; a
    body that does not compile fails only its own kernel). Which one the simulator launches is
    chosen by warp_het/sim/arena.py (`grid_writer`)."""
    if band_source in _WRITERS:
        return _WRITERS[band_source]
    walls = paint_walls_function(None if band_source is None else native_band(read_band(band_source)))

    @wp.kernel(module="unique", module_options=dict(_OPTIONS))
    def write_grid(model: ArenaModel, state: ArenaState, things: wp.array2d(dtype=wp.vec4), from_step: int,
                   codes: wp.array2d(dtype=wp.uint8), owner: wp.array2d(dtype=wp.uint8),
                   held_cells: wp.array2d(dtype=wp.uint16)):
        """The cell codes of robot (a, r) into codes[a*R + r, :] (uint8 [A*R, rows*cols]: the packed
        rows' code bytes, warp_het/obs_layout.py), in the arenas whose episode step is >= from_step (see
        write_self_obs); those rows must be zero on entry (ArenaBatch zeroes them). `things` is
        pack_things' table of the current state. `owner` (uint8 [A*R, rows*cols + 1], scratch, read
        only where a disc's code is set) names the disc holding each cell; its last column takes the
        stores that paint nothing. `held_cells` (uint16 [A*R, GRID_HELD_CAP], scratch) lists the wall
        band's cells that a disc holds (paint_empty_band; the plain walk leaves it untouched)."""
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
        # Discs, things 1..O (obstacles), O+1..O+R (robots), then tasks (the owner ids), 30 at a
        # time: first which of them may touch the grid (paint_disc's own first test, without a branch),
        # then only those painted, so the third or so off the grid cost no mispredicted branch. Where
        # a disc meets a cell another holds (a few a row), the nearer of the two by the distance from
        # the robot to each one's point closest to the cell centre keeps it.
        n_things = things.shape[1]
        me = state.obstacle_pos.shape[1] + r  # the robot's own index in `things`
        lim_u = (float(rows) * 0.5 + 1.0) * s
        lim_v = (float(cols) * 0.5 + 1.0) * s
        for w0 in range(0, n_things, 30):
            bits = int(0)
            for b in range(wp.min(30, n_things - w0)):
                th = things[a, w0 + b]
                if w0 + b == me:
                    th = wp.vec4(0.0, 0.0, 0.0, -1.0)
                d = wp.vec2(th[0], th[1]) - o
                u = wp.dot(d, fwd)
                v = wp.dot(d, left)
                keep = wp.where(th[3] >= 0.0, 1, 0) & wp.where(wp.abs(u) - th[2] > lim_u, 0, 1)
                keep = keep & wp.where(wp.abs(v) - th[2] > lim_v, 0, 1)
                bits = bits | (keep << b)
            while bits != 0:
                b = wp.bit_count((bits & (-bits)) - 1)
                bits = bits & (bits - 1)
                k = w0 + b
                th = things[a, k]
                p = wp.vec2(th[0], th[1])
                q = th[2]
                tag = int(th[3])
                d = p - o
                u = wp.dot(d, fwd)
                v = wp.dot(d, left)
                clashes = paint_disc(codes, owner, row, u, v, q, s, rows, cols, tag, k + 1)
                if clashes != 0:
                    settle_disc(codes, owner, row, a, k + 1, tag, p, q, u, v, clashes, o, fwd, left, s, rows, cols,
                                things)
        # Walls, last.
        walls(codes, owner, held_cells, row, a, o, fwd, left, s, rows, cols, model.bounds, model.grid_wall_thickness,
              things)

    _WRITERS[band_source] = write_grid
    return write_grid
