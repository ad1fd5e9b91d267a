"""The grid sensor (kernels/grid.py, docs/DESIGN.md §3): layout, geometry, overlaps, config.

Hand-computed cases fix the frame (rows along the heading, columns to the left), the exact
square-disc test, the wall band (ML-Agents' BoxOverlapChecker: walls are colliders
`grid_wall_thickness` thick, nothing beyond them) and the closest-thing rule; random states
compare the kernel with the float64 reference `grid_cells_ref` on every cell that the reference
does not call ambiguous. Every observation checked (`observe`, `check_against_reference`) is also
held byte for byte to the plain Warp walk's kernel (`write_grid_kernel(None)`, the fallback where
the native wall ranges of kernels/grid_band.cpp do not compile), and the fallback itself is tested
(a snippet that does not compile, the WARP_HET_GRID_NATIVE switch).
"""

from __future__ import annotations

import math
import os
import shutil
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest
import warp as wp
from hypothesis import HealthCheck, example, given, settings, strategies as st

from sim_reference import grid_cells_ref, grid_obs_ref
from test_kernels import TURN, greedy_actions, scatter
from kernels import grid
from kernels.grid import GRID_HELD_CAP
from kernels.structs import ArenaModel, ArenaState
from warp_het.sim import arena as sim_arena
from warp_het.sim.arena import ArenaBatch
from warp_het.sim.config import ENCODINGS, GRID_TAG_ROBOT as ROBOT, GRID_TAG_TASK as TASK, GRID_TAG_WALL as WALL, ArenaConfig


def obs_cells(batch: ArenaBatch, obs: np.ndarray | None = None) -> np.ndarray:
    """int64 [rows, grid rows, grid cols]: the tag each cell of each observation row holds, -1 for
    none, from the packed rows' cell codes; checks that the dense view is all zeros or one-hot
    per cell and says the same."""
    cfg = batch.config
    obs = batch.obs_np if obs is None else obs
    assert obs.shape == (batch.rows, batch.layout.width) == (batch.rows, batch.obs_width)
    codes = batch.layout.codes(obs).astype(np.int64).reshape(batch.rows, *cfg.grid_shape)
    grid = dense(batch, obs)[:, cfg.sensor_offset:].reshape(batch.rows, *cfg.grid_shape, cfg.grid_tag_count)
    assert set(np.unique(grid).tolist()) <= {0.0, 1.0}
    assert grid.sum(axis=-1).max() <= 1.0
    cells = np.where(grid.any(axis=-1), grid.argmax(axis=-1), -1)
    np.testing.assert_array_equal(cells, codes - 1)
    return cells


def dense(batch: ArenaBatch, obs: np.ndarray | None = None) -> np.ndarray:
    """float32 [rows, obs_dim]: the policy's input of the packed rows (default the batch's own)."""
    return batch.layout.to_dense(batch.obs_np if obs is None else obs)


def open_batch(grid_shape=(20, 20), types=(1, 1, 1), tasks=(1, 1, 1), obstacles=1, cell_size=0.5, **kw) -> ArenaBatch:
    """One 20 m arena; robot 0 is the observer. Everything not placed by a test is parked far
    outside the grid (the kernel and the reference take positions as they are)."""
    cfg = ArenaConfig(robots_per_type=types, tasks_per_label=tasks, obstacle_count=obstacles, sensor="grid",
                      grid_shape=grid_shape, cell_size=cell_size, mode="col", **kw)
    batch = ArenaBatch(cfg, 1, seed=0)
    batch.reset()
    st_ = batch.state()
    for name in ("robot", "task", "obstacle"):
        st_[f"{name}_pos"][0] = [(100.0 + 3 * k, 100.0) for k in range(st_[f"{name}_pos"].shape[1])]
    st_["robot_engaged"][...] = 0
    return batch


def observe(batch: ArenaBatch, pos=(0.0, 0.0), heading=0.0) -> np.ndarray:
    """Places the observer, observes; the observer's cell tags [grid rows, grid cols] (every row's
    bytes checked against the plain walk's kernel)."""
    st_ = batch.state()
    st_["robot_pos"][0, 0] = pos
    st_["robot_heading"][0, 0] = heading
    batch.observe()
    assert_plain_walk_agrees(batch)
    return obs_cells(batch)[0]


def plain_walk_codes(batch: ArenaBatch) -> np.ndarray:
    """uint8 [rows, cells]: the cell codes that `write_grid_kernel(None)` (walls by the plain Warp
    walk over the rows: the fallback where the native wall ranges do not compile) writes for the
    batch's current state, into fresh buffers."""
    cells, dim2 = batch.config.grid_cell_count, (batch.arena_count, batch.robot_count)
    things = wp.empty(batch._grid_things.shape, dtype=wp.vec4, device="cpu")
    codes = wp.zeros((batch.rows, cells), dtype=wp.uint8, device="cpu")
    wp.launch(grid.pack_things, dim=things.shape, inputs=[batch.model, batch.sim_state, things], device="cpu")
    wp.launch(grid.write_grid_kernel(None), dim=dim2, device="cpu",
              inputs=[batch.model, batch.sim_state, things, 0, codes,
                      wp.zeros((batch.rows, cells + 1), dtype=wp.uint8, device="cpu"),
                      wp.zeros((batch.rows, GRID_HELD_CAP), dtype=wp.uint16, device="cpu")])
    return codes.numpy()


def assert_plain_walk_agrees(batch: ArenaBatch) -> None:
    """The batch's observation of its current state (`obs_np`, written by the kernel it launches:
    the native wall ranges where they compile) has the plain walk's bytes, every cell of every row."""
    np.testing.assert_array_equal(batch.layout.codes(batch.obs_np), plain_walk_codes(batch),
                                  err_msg="the plain walk's kernel (the fallback) differs from the batch's")


def tagged(cells: np.ndarray, tag: int) -> set:
    return {(int(i), int(j)) for i, j in zip(*np.nonzero(cells == tag))}


def check_against_reference(batch: ArenaBatch, max_ambiguous: float = 0.01, slack: int = 0) -> int:
    """Kernel == reference on every unambiguous cell of every robot; returns the ambiguous count,
    which must stay within `max_ambiguous` of the cells plus `slack` (so the check is never
    vacuous). A cell is ambiguous where the reference's answer changes within 1e-4 m: a disc or
    the wall band tangent to it, or two things equally close."""
    cfg, st_ = batch.config, batch.state()
    got = obs_cells(batch)
    assert_plain_walk_agrees(batch)
    ambiguous = 0
    for a in range(batch.arena_count):
        for r in range(batch.robot_count):
            row = a * batch.robot_count + r
            want = grid_cells_ref(cfg, st_, a, r)
            sure = grid_cells_ref(cfg, st_, a, r, eps=-1e-4) == grid_cells_ref(cfg, st_, a, r, eps=1e-4)
            np.testing.assert_array_equal(got[row][sure], want[sure], err_msg=f"arena {a} robot {r}")
            ambiguous += int((~sure).sum())
            if sure.all():  # the reference's dense row, float for float
                np.testing.assert_array_equal(dense(batch)[row, cfg.sensor_offset:], grid_obs_ref(cfg, want))
    assert ambiguous <= max_ambiguous * got.size + slack, (ambiguous, got.size)
    return ambiguous


# ---------------------------------------------------------------------------------------------
# layout and config
# ---------------------------------------------------------------------------------------------
def test_three_types_give_table_ii_8010_inputs():
    cfg = ArenaConfig(sensor="grid")
    assert (cfg.grid_shape, cfg.cell_size, cfg.grid_tag_count) == ((40, 40), 0.5, 5)
    assert (cfg.encoding_width, cfg.motion_width, cfg.sensor_offset) == (7, 3, 10)
    assert cfg.obs_dim == 40 * 40 * 5 + 10 == 8010
    assert {cfg.replace(encoding=e).obs_dim for e in ENCODINGS} == {8010}
    assert ArenaConfig().obs_dim == 155 and ArenaConfig().motion_width == 4  # rays unchanged


@pytest.mark.parametrize("types,tags,width", [(1, 5, 8008), (2, 5, 8009), (3, 5, 8010), (5, 7, 11212)])
def test_tag_count_rule(types, tags, width):
    """5 tags for N <= 3 (unused task tags stay zero), 2 + N beyond; the vector part is E + 3."""
    cfg = ArenaConfig(robots_per_type=(2,) * types, tasks_per_label=(3,) * types, sensor="grid")
    assert cfg.grid_tag_count == tags and cfg.obs_dim == width == (types + 4) + 3 + 1600 * tags


def test_vector_part_is_encoding_forward_turn_sin():
    batch = open_batch(encoding="ste")
    observe(batch, heading=0.7)
    row = dense(batch)[0]
    assert np.array_equal(row[:10], batch.obs_np[0, :10])  # the vector part is stored as floats
    np.testing.assert_array_equal(row[:7], [0, 1, -1, -1, 0, 0, 0])  # robot 0 is type A
    assert row[7] == 0.0 and row[8] == 0.0  # observe() after reset: no move, no turn
    assert row[9] == pytest.approx(math.sin(0.7), abs=1e-6)


@pytest.mark.parametrize("kwargs,match", [
    (dict(sensor="lidar"), r"sensor must be one of \('rays', 'grid'\), got 'lidar'"),
    (dict(grid_shape=(0, 40)), r"grid_shape must be a \(rows, cols\) pair of positive ints, got \(0, 40\)"),
    (dict(grid_shape=(40,)), r"grid_shape must be a \(rows, cols\) pair of positive ints, got \(40,\)"),
    (dict(grid_shape=(40.0, 40)), r"grid_shape must be a \(rows, cols\) pair .*got \(40.0, 40\)"),
    (dict(grid_shape=40), r"grid_shape must be a \(rows, cols\) pair .*got 40"),
    (dict(cell_size=0.0), r"cell_size must be a positive number, got 0.0"),
    (dict(cell_size=-0.5), r"cell_size must be a positive number, got -0.5"),
    (dict(cell_size="big"), r"cell_size must be a positive number, got 'big'"),
    (dict(grid_wall_thickness=0.0), r"grid_wall_thickness must be a positive number, got 0.0"),
    (dict(tasks_per_label=(100, 100, 60), arena_size=60.0),
     r"the grid sensor sees at most 255 obstacles, robots and tasks per arena .*got 280"),
])
def test_bad_grid_config_values(kwargs, match):
    with pytest.raises(ValueError, match=match):
        ArenaConfig(**({"sensor": "grid"} | kwargs))


def test_to_dict_leaves_grid_fields_out_of_rays_configs():
    """Rays configs keep the dict (and so the study keys and checkpoint checks) of before the grid."""
    rays = ArenaConfig()
    assert not {"sensor", "grid_shape", "cell_size", "grid_wall_thickness"} & set(rays.to_dict())
    assert ArenaConfig(**rays.to_dict()) == rays
    assert ArenaConfig(tasks_per_label=(100, 100, 60), arena_size=60.0).task_count == 260  # rays: no limit
    grid = ArenaConfig(sensor="grid", grid_shape=[8, 6], cell_size=0.25, grid_wall_thickness=1)
    d = grid.to_dict()
    assert (d["sensor"], d["grid_shape"], d["cell_size"], d["grid_wall_thickness"]) == ("grid", (8, 6), 0.25, 1.0)
    assert ArenaConfig(**d) == grid


# ---------------------------------------------------------------------------------------------
# geometry
# ---------------------------------------------------------------------------------------------
def test_rotation_disc_ahead_at_heading_90_degrees():
    """Heading +90 deg (world +y): a task 3 m ahead, a robot 3 m behind, an obstacle 3 m left."""
    batch = open_batch(obstacle_radius_range=(0.4, 0.4))
    st_ = batch.state()
    st_["task_pos"][0, 0] = (0.0, 3.0)  # label A, radius 0.4: u in [2.6, 3.4], v in [-0.4, 0.4]
    st_["robot_pos"][0, 1] = (0.0, -3.0)  # radius 0.3, behind
    st_["obstacle_pos"][0, 0] = (-3.0, 0.0)  # world -x is the robot's left at heading +90 deg
    st_["obstacle_radius"][0, 0] = 0.4
    cells = observe(batch, heading=math.pi / 2)
    # Row i covers u in [(i - 10) / 2, (i - 9) / 2]: u = 3 is the corner of rows 15 / 16.
    assert tagged(cells, TASK) == {(15, 9), (15, 10), (16, 9), (16, 10)}
    assert tagged(cells, ROBOT) == {(3, 9), (3, 10), (4, 9), (4, 10)}
    assert tagged(cells, WALL) == {(9, 15), (9, 16), (10, 15), (10, 16)}
    assert (cells >= 0).sum() == 12
    # The same scene seen at heading 0: the task is now on the left, the obstacle behind.
    cells = observe(batch, heading=0.0)
    assert tagged(cells, TASK) == {(9, 15), (9, 16), (10, 15), (10, 16)}
    assert tagged(cells, WALL) == {(3, 9), (3, 10), (4, 9), (4, 10)}


@pytest.mark.parametrize("radius,corner", [(0.25, False), (0.29, True)])
def test_partial_overlap_of_a_cell_corner(radius, corner):
    """A disc diagonally beyond a cell's corner (0.283 m away) tags that cell only when its
    radius exceeds the distance: the exact square-disc test, not the bounding box."""
    batch = open_batch(obstacle_radius_range=(0.25, 0.29))
    st_ = batch.state()
    # Robot frame (u, v) = (3.2, 0.7) at heading 90 deg is world (-0.7, 3.2); the centre lies in
    # cell (16, 11), 0.2 m beyond the edges of cells (15, 11) and (16, 10).
    st_["obstacle_pos"][0, 0] = (-0.7, 3.2)
    st_["obstacle_radius"][0, 0] = radius
    cells = observe(batch, heading=math.pi / 2)
    expected = {(16, 11), (15, 11), (16, 10)} | ({(15, 10)} if corner else set())
    assert tagged(cells, WALL) == expected and (cells >= 0).sum() == len(expected)


@pytest.mark.parametrize("heading,thickness,rows", [(0.0, 0.5, range(14, 16)), (-math.pi, 0.5, range(4, 6)),
                                                    (0.0, 2.0, range(14, 19))])
def test_walls_are_a_band_and_nothing_is_seen_beyond(heading, thickness, rows):
    """Observer 2.1 m from the +x wall (x = 10): the rows overlapping the wall collider,
    x in [10, 10 + thickness], are walls; the rows beyond it are empty (at heading 0 row i covers
    x in 7.9 + [(i - 10) / 2, (i - 9) / 2]: rows 14-15 for 0.5 m, 14-18 for 2 m)."""
    batch = open_batch(grid_wall_thickness=thickness)
    cells = observe(batch, pos=(7.9, 0.0), heading=heading)
    assert tagged(cells, WALL) == {(i, j) for i in rows for j in range(20)}
    assert (cells >= 0).sum() == 20 * len(rows)
    np.testing.assert_array_equal(cells, grid_cells_ref(batch.config, batch.state(), 0, 0))


def test_wall_band_at_a_corner_seen_at_45_degrees():
    """Near the (+10, +10) corner, turned 45 deg: the band is an L of rotated-square overlaps
    (the exact test, not the cells' bounding boxes), the cells wholly beyond it are empty."""
    batch = open_batch(grid_shape=(24, 24))
    cells = observe(batch, pos=(8.3, 8.9), heading=math.pi / 4)
    np.testing.assert_array_equal(cells, grid_cells_ref(batch.config, batch.state(), 0, 0))
    walls = tagged(cells, WALL)
    assert 40 <= len(walls) <= 120 and (cells >= 0).sum() == len(walls)
    fwd, left = np.array([1.0, 1.0]) / math.sqrt(2), np.array([-1.0, 1.0]) / math.sqrt(2)
    for i in range(24):
        for j in range(24):
            corners = [np.array([8.3, 8.9]) + (i - 12 + du) * 0.5 * fwd + (j - 12 + dv) * 0.5 * left
                       for du in (0, 1) for dv in (0, 1)]
            beyond = min(max(c) for c in corners) > 10.5 + 1e-6  # wholly past x = 10.5 or y = 10.5
            inside = all(max(abs(c)) < 10.0 - 1e-6 for c in corners)
            if beyond or inside:
                assert cells[i, j] == -1, (i, j)


def test_closest_thing_wins_a_shared_cell():
    """Heading 0 (u = x, v = y), cell (i, j) covers x in [(i-10)/2, (i-9)/2], y likewise. Two
    things over one cell: the one whose point closest to the cell centre is nearer the observer
    wins (ML-Agents' ProcessClosestColliders), whatever their tags."""
    batch = open_batch(types=(2, 1, 1), obstacle_radius_range=(0.35, 0.35), task_radius=0.37)
    st_ = batch.state()
    st_["obstacle_pos"][0, 0] = (1.9, 1.9)  # overlaps the corner (2, 2) of cell (14, 14) ...
    st_["obstacle_radius"][0, 0] = 0.35
    st_["robot_pos"][0, 1] = (2.6, 2.6)  # ... and so does this robot: the obstacle is nearer (3.04 m, 3.38 m)
    st_["robot_engaged"][0, 1] = 1  # engaged robots are robots
    st_["task_pos"][0, 0] = (1.9, -2.1)  # label C and label A over cell (14, 6): C is nearer
    st_["task_pos"][0, 2] = (2.6, -1.4)  # (2.84 m, 2.87 m), though A (the later slot) is painted after it
    st_["task_pos"][0, 1] = (-2.1, 1.9)  # label B over a robot at cell (6, 14): B is nearer
    st_["robot_pos"][0, 2] = (-1.4, 2.6)
    st_["task_label"][0] = (2, 1, 0)
    cells = observe(batch)
    assert cells[14, 14] == WALL and cells[13, 13] == WALL and cells[15, 15] == ROBOT
    assert cells[14, 6] == TASK + 2 and cells[13, 5] == TASK + 2 and cells[15, 7] == TASK + 0
    assert cells[6, 14] == TASK + 1 and cells[7, 15] == ROBOT
    assert {int(t) for t in np.unique(cells)} == {-1, WALL, ROBOT, TASK, TASK + 1, TASK + 2}
    assert (cells == WALL).sum() == 4  # all the obstacle's cells: it is nearer than the robot
    np.testing.assert_array_equal(cells, grid_cells_ref(batch.config, st_, 0, 0))
    # The task and the robot of cell (6, 14) swapped: now the robot is nearer (2.83 m, 2.87 m).
    st_["task_pos"][0, 1], st_["robot_pos"][0, 2] = (-1.4, 2.6), (-2.1, 1.9)
    cells = observe(batch)
    assert cells[6, 14] == ROBOT and cells[7, 15] == TASK + 1
    np.testing.assert_array_equal(cells, grid_cells_ref(batch.config, st_, 0, 0))
    # A task over wall cells, nearer than the band's points there: the task wins them.
    st_["task_pos"][0, 0] = (9.55, 0.0)  # reaching x = 9.92, into row 14 (from 7.9 + 2.0)
    cells = observe(batch, pos=(7.9, 0.0))
    assert cells[14, 9] == cells[14, 10] == TASK + 2 and cells[14, 8] == WALL
    np.testing.assert_array_equal(cells, grid_cells_ref(batch.config, st_, 0, 0))


def test_more_held_band_cells_than_the_scratch_lists_settle_as_the_reference():
    """90 tasks hugging two walls hold more of the band's cells than paint_empty_band lists
    (GRID_HELD_CAP): write_grid then walks the band again, and every cell is the reference's."""
    batch = open_batch(grid_shape=(44, 44), tasks=(30, 30, 30))
    st_ = batch.state()
    ys = np.linspace(-9.6, 9.6, 45)
    st_["task_pos"][0, :90] = [(9.75, y) for y in ys] + [(-9.75, y) for y in ys]
    cells = observe(batch, heading=0.3)
    np.testing.assert_array_equal(cells, grid_cells_ref(batch.config, st_, 0, 0))
    # Band cells a task holds (beyond the arena by a corner, overlapping a task): more than listed.
    s, (rows, cols) = batch.config.cell_size, batch.config.grid_shape
    fwd, left = np.array([math.cos(0.3), math.sin(0.3)]), np.array([-math.sin(0.3), math.cos(0.3)])
    i, j = np.meshgrid(np.arange(rows), np.arange(cols), indexing="ij")
    corners = np.stack([((i - rows / 2 + du) * s)[..., None] * fwd + ((j - cols / 2 + dv) * s)[..., None] * left
                        for du in (0, 1) for dv in (0, 1)])
    partly_out = (np.abs(corners) > 10.0).any(axis=(0, 3))
    u_lo, v_lo = (i - rows / 2) * s, (j - cols / 2) * s
    over_task = np.zeros_like(partly_out)
    for p in st_["task_pos"][0, :90]:
        u, v = p @ fwd, p @ left
        gu = np.maximum(np.maximum(u_lo - u, u - (u_lo + s)), 0.0)
        gv = np.maximum(np.maximum(v_lo - v, v - (v_lo + s)), 0.0)
        over_task |= gu ** 2 + gv ** 2 < batch.config.task_radius ** 2
    assert (partly_out & over_task).sum() > GRID_HELD_CAP
    assert ((cells >= TASK) & partly_out).sum() > GRID_HELD_CAP


def test_a_grid_of_more_cells_than_uint16_counts_is_the_reference():
    """257 x 256 cells (65,792): held band cells are not listed (their index would not fit the
    scratch's uint16), so the band is walked again; the cells are still the reference's, and the
    same in every run (the unlisted scratch is never read)."""
    batch = open_batch(grid_shape=(257, 256), cell_size=0.09, tasks=(2, 2, 2))
    st_ = batch.state()
    st_["task_pos"][0, :3] = [(9.8, 1.0), (-3.0, 9.8), (2.0, 2.0)]
    cells = observe(batch, pos=(1.5, -0.5), heading=2.0)
    check_against_reference(batch)
    assert (cells == WALL).sum() > 1000 and (cells >= TASK).sum() > 50
    for _ in range(3):
        np.testing.assert_array_equal(observe(batch, pos=(1.5, -0.5), heading=2.0), cells)


def test_equally_close_things_give_the_higher_tag():
    """A robot standing on a task, both centred on cell (4, 4)'s centre: that centre is each
    one's closest point, equally near, and the higher tag (the task) wins."""
    batch = open_batch()
    st_ = batch.state()
    st_["robot_pos"][0, 1] = st_["task_pos"][0, 0] = (-2.75, -2.75)
    cells = observe(batch)
    assert cells[4, 4] == TASK
    np.testing.assert_array_equal(cells, grid_cells_ref(batch.config, st_, 0, 0))


def test_one_and_two_type_worlds_leave_unused_task_tags_zero():
    for types in (1, 2):
        cfg = ArenaConfig(robots_per_type=(3,) * types, tasks_per_label=(10,) * types, sensor="grid")
        batch = ArenaBatch(cfg, 2, seed=3)
        batch.reset()
        grid = dense(batch)[:, cfg.sensor_offset:].reshape(batch.rows, -1, 5)
        assert grid[..., 2 + types:].sum() == 0 and grid[..., 2:2 + types].sum() > 0
        check_against_reference(batch)


# ---------------------------------------------------------------------------------------------
# kernel against the reference
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("grid_shape,cell_size", [((40, 40), 0.5), ((9, 14), 0.7)])
def test_grid_matches_reference_random_arenas(grid_shape, cell_size):
    cfg = ArenaConfig(robots_per_type=(2, 2, 2), tasks_per_label=(3, 3, 3), obstacle_count=3, arena_size=8.0,
                      obstacle_radius_range=(0.4, 0.8), task_radius=0.5, mode="col", sensor="grid",
                      grid_shape=grid_shape, cell_size=cell_size)
    batch = ArenaBatch(cfg, 3, seed=2)
    batch.reset()
    rng = np.random.default_rng(7)
    seen = set()
    for trial in range(4):
        scatter(batch, rng, overlap=trial % 2 == 1)
        batch.step(np.full(batch.rows, TURN, np.int32))  # nobody moves; the grid is of the new state
        check_against_reference(batch)
        seen |= set(np.unique(obs_cells(batch)).tolist())
    assert seen == {-1, WALL, ROBOT, TASK, TASK + 1, TASK + 2}


def test_grid_matches_reference_after_real_steps_and_in_final_obs():
    cfg = ArenaConfig(sensor="grid", episode_length=6)
    batch = ArenaBatch(cfg, 2, seed=5)
    batch.reset()
    rng = np.random.default_rng(1)
    for _ in range(5):
        batch.step(greedy_actions(batch, rng))
        check_against_reference(batch)
    st_before = {k: v.copy() for k, v in batch.state().items()}
    _, _, _, truncated, info = batch.step(greedy_actions(batch, rng))
    assert truncated.all()
    obs_cells(batch, info["final_obs"])
    check_against_reference(batch)  # the first observation of the next episode
    assert not np.array_equal(st_before["robot_pos"], batch.state()["robot_pos"])


@settings(max_examples=10, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**31 - 1), rows=st.integers(1, 12), cols=st.integers(1, 12),
       cell_size=st.floats(0.2, 2.0))
def test_grid_property_random_shapes(seed, rows, cols, cell_size):
    cfg = ArenaConfig(robots_per_type=(2, 1), tasks_per_label=(2, 2), obstacle_count=2, arena_size=8.0,
                      mode="col", sensor="grid", grid_shape=(rows, cols), cell_size=cell_size)
    batch = ArenaBatch(cfg, 2, seed=0)
    batch.reset()
    scatter(batch, np.random.default_rng(seed), overlap=seed % 2 == 1)
    batch.observe()
    check_against_reference(batch, max_ambiguous=0.05)


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(x=st.floats(-9.7, 9.7), y=st.floats(-9.7, 9.7), heading=st.floats(-math.pi, math.pi),
       thickness=st.floats(0.05, 3.0), cell_size=st.floats(0.2, 1.5), rows=st.integers(1, 30),
       cols=st.integers(1, 30))
@example(x=0.0, y=0.0, heading=0.0, thickness=1.0, cell_size=0.2, rows=1, cols=6)
@example(x=6.1, y=-3.3, heading=0.7, thickness=0.5, cell_size=0.3, rows=70, cols=9)  # rows past one block of 64
@example(x=-8.2, y=7.4, heading=-2.3, thickness=1.7, cell_size=0.2, rows=130, cols=5)
def test_wall_band_property(x, y, heading, thickness, cell_size, rows, cols):
    """Anywhere, any heading, band and cells: the walls are the reference's, every wall cell
    overlaps the grown box, and no cell wholly beyond it is set (nothing else is in view)."""
    batch = open_batch(grid_shape=(rows, cols), cell_size=cell_size, grid_wall_thickness=thickness)
    observe(batch, pos=(x, y), heading=heading)
    # Round positions, headings and sizes (hypothesis' favourites) put a band edge on a cell
    # boundary: each of a band's 4 edges can then make a whole grid row or column ambiguous, for
    # each robot (found: x = y = heading = 0, thickness 1, cell 0.2, a 1 x 6 grid: 4 of 18 cells).
    check_against_reference(batch, max_ambiguous=0.05, slack=4 * batch.robot_count * (rows + cols))
    cells = obs_cells(batch)[0]
    fwd = np.array([math.cos(heading), math.sin(heading)])
    left = np.array([-math.sin(heading), math.cos(heading)])
    i, j = np.meshgrid(np.arange(rows), np.arange(cols), indexing="ij")
    corners = np.stack([np.array([x, y]) + ((i - rows / 2 + du) * cell_size)[..., None] * fwd
                        + ((j - cols / 2 + dv) * cell_size)[..., None] * left for du in (0, 1) for dv in (0, 1)])
    edge = 10.0 + thickness + 1e-4
    beyond = ((corners[..., 0] > edge).all(0) | (corners[..., 0] < -edge).all(0)
              | (corners[..., 1] > edge).all(0) | (corners[..., 1] < -edge).all(0))
    assert (cells[beyond] == -1).all()
    assert set(np.unique(cells).tolist()) <= {-1, WALL}


NATIVE_WALLS = grid.paint_walls_function(grid.native_band(grid.read_band()))
"""paint_walls with paint_empty_band of kernels/grid_band.cpp (the native wall ranges)."""
PLAIN_WALLS = grid.paint_walls_function(None)
"""paint_walls by the plain Warp walk over the rows alone (the fallback)."""


@wp.kernel
def walls_both_ways(model: ArenaModel, state: ArenaState, things: wp.array2d(dtype=wp.vec4),
                    owner: wp.array2d(dtype=wp.uint8), held: wp.array2d(dtype=wp.uint16),
                    native: wp.array2d(dtype=wp.uint8), plain: wp.array2d(dtype=wp.uint8)):
    """Each robot's wall band alone (no discs) twice: paint_empty_band's native ranges and the plain
    walk over the rows."""
    a, r = wp.tid()
    row = a * state.robot_pos.shape[1] + r
    h = state.robot_heading[a, r]
    o = state.robot_pos[a, r]
    fwd = wp.vec2(wp.cos(h), wp.sin(h))
    left = wp.vec2(-wp.sin(h), wp.cos(h))
    PLAIN_WALLS(plain, owner, held, row, a, o, fwd, left, model.grid_cell_size, model.grid_rows, model.grid_cols,
                model.bounds, model.grid_wall_thickness, things)
    NATIVE_WALLS(native, owner, held, row, a, o, fwd, left, model.grid_cell_size, model.grid_rows, model.grid_cols,
                 model.bounds, model.grid_wall_thickness, things)


def walls_two_ways(x, y, heading, thickness, cell_size, rows, cols) -> tuple[np.ndarray, np.ndarray]:
    """The observer's wall band codes [robots, cells] painted by paint_empty_band and by the walk."""
    batch = open_batch(grid_shape=(rows, cols), cell_size=cell_size, grid_wall_thickness=thickness)
    st_ = batch.state()
    st_["robot_pos"][0, 0], st_["robot_heading"][0, 0] = (x, y), heading
    cells = rows * cols
    out = [wp.zeros((batch.rows, cells), dtype=wp.uint8, device="cpu") for _ in range(2)]
    wp.launch(walls_both_ways, dim=(1, batch.robot_count), device="cpu",
              inputs=[batch.model, batch.sim_state, wp.zeros((1, 1), dtype=wp.vec4, device="cpu"),
                      wp.zeros((batch.rows, cells + 1), dtype=wp.uint8, device="cpu"),
                      wp.zeros((batch.rows, GRID_HELD_CAP), dtype=wp.uint16, device="cpu"), *out])
    return out[0].numpy()[0], out[1].numpy()[0]


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(x=st.floats(-12.0, 12.0), y=st.floats(-12.0, 12.0), heading=st.floats(-math.pi, math.pi),
       thickness=st.floats(0.05, 3.0), cell_size=st.floats(0.05, 1.5), rows=st.integers(1, 150),
       cols=st.integers(1, 40))
@example(x=0.0, y=0.0, heading=0.0, thickness=1.0, cell_size=0.2, rows=1, cols=6)
def test_native_wall_ranges_are_the_plain_walk(x, y, heading, thickness, cell_size, rows, cols):
    """paint_empty_band computes the band's column ranges in native code, 16 rows to a vector
    register: anywhere (inside the arena or beyond it), any heading, band and grid (more than one
    block of 64 rows too), it paints exactly the cells the plain Warp walk over the rows paints."""
    native, plain = walls_two_ways(x, y, heading, thickness, cell_size, rows, cols)
    np.testing.assert_array_equal(native, plain)
    assert set(np.unique(native).tolist()) <= {0, WALL + 1}


@pytest.mark.parametrize("x,y,heading,rows,cols", [(7.9, 0.0, math.pi / 2, 129, 40), (8.3, 8.9, math.pi / 4, 64, 24),
                                                   (-9.9, 3.0, 2.5, 65, 7), (10.4, -10.2, -0.3, 200, 3)])
def test_native_wall_ranges_paint_the_band(x, y, heading, rows, cols):
    """Near walls and corners, across blocks of 64 rows: both ways paint the same band, and it is there."""
    native, plain = walls_two_ways(x, y, heading, 0.5, 0.3, rows, cols)
    np.testing.assert_array_equal(native, plain)
    assert (native == WALL + 1).sum() >= rows // 8


# ---------------------------------------------------------------------------------------------
# the native wall ranges and their fallback
# ---------------------------------------------------------------------------------------------
NATIVE_OFF = os.environ.get(sim_arena.GRID_NATIVE_ENV, "").strip().lower() in ("0", "false", "off", "no")


def test_grid_batches_launch_the_native_wall_ranges():
    """Where Warp compiles kernels (everywhere it runs: it ships its own compiler) the native wall
    ranges compile, so the grid batches launch them: a Warp release that breaks grid_band.cpp
    fails here instead of only warning and running every other test on the plain walk. With the
    switch set to 0 in the environment, the plain walk is launched."""
    batch = open_batch()
    chosen = sim_arena.grid_writer()
    assert batch._write_grid is chosen
    assert chosen is grid.write_grid_kernel(None if NATIVE_OFF else grid.BAND_SOURCE)
    assert (chosen is grid.write_grid_kernel(None)) == NATIVE_OFF


def test_a_native_band_that_does_not_compile_falls_back_to_the_plain_walk(monkeypatch, tmp_path, request):
    """grid_band.cpp as a Warp release that renamed a member of its vectors would leave it: the
    first grid batch warns once, naming the switch, and launches the plain walk; the grid is still
    the reference's, and later batches neither warn nor try again."""
    broken = tmp_path / "grid_band.cpp"
    broken.write_text(grid.read_band().replace("outer.c[0]", "outer.components[0]"))
    assert "outer.components[0]" in broken.read_text()
    tried = grid.write_grid_kernel(str(broken))
    # Warp leaves a failed build's folder in its kernel cache: this test's own is removed after it.
    request.addfinalizer(lambda: [shutil.rmtree(path, ignore_errors=True) for path in Path(wp.config.kernel_cache_dir)
                                  .glob(f"wp_{tried.module.name}_*_p{os.getpid()}_*")])
    monkeypatch.setattr(grid, "BAND_SOURCE", str(broken))
    monkeypatch.setattr(sim_arena, "_grid_writers", [])
    monkeypatch.delenv(sim_arena.GRID_NATIVE_ENV, raising=False)
    with pytest.warns(RuntimeWarning, match=r"the grid sensor's native wall ranges \(kernels/grid_band.cpp\) did "
                                            r"not compile \(.+\); the grid uses the plain Warp walk instead .*"
                                            r"WARP_HET_GRID_NATIVE=0") as caught:
        batch = open_batch(grid_shape=(24, 24))
    assert len(caught) == 1 and "\n" not in str(caught[0].message)
    assert tried is grid.write_grid_kernel(str(broken)) and tried is not grid.write_grid_kernel()
    assert batch._write_grid is grid.write_grid_kernel(None)
    cells = observe(batch, pos=(8.3, 8.9), heading=math.pi / 4)  # a corner: walls held by nothing
    np.testing.assert_array_equal(cells, grid_cells_ref(batch.config, batch.state(), 0, 0))
    assert (cells == WALL).sum() >= 40
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        again = open_batch(grid_shape=(44, 44), tasks=(30, 30, 30))
        st_ = again.state()
        st_["task_pos"][0, :90] = [(9.75 * side, y) for side in (1, -1) for y in np.linspace(-9.6, 9.6, 45)]
        observe(again, heading=0.3)  # tasks holding many band cells: settled as the reference
        check_against_reference(again)
    assert again._write_grid is batch._write_grid


@pytest.mark.parametrize("word,native", [("0", False), ("off", False), ("1", True), ("", True)])
def test_the_switch_chooses_the_walls_once(monkeypatch, word, native):
    """WARP_HET_GRID_NATIVE=0 (or false, off, no) launches the plain walk without trying the native
    code; unset, empty or 1 tries it. It is read at the first grid batch of a process; a value it
    does not know is an error naming it."""
    monkeypatch.setattr(sim_arena, "_grid_writers", [])
    monkeypatch.setenv(sim_arena.GRID_NATIVE_ENV, word)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        batch = open_batch()
    assert batch._write_grid is grid.write_grid_kernel(grid.BAND_SOURCE if native else None)
    monkeypatch.setenv(sim_arena.GRID_NATIVE_ENV, "1" if word == "0" else "0")  # read once: no change
    assert open_batch()._write_grid is batch._write_grid
    monkeypatch.setattr(sim_arena, "_grid_writers", [])
    monkeypatch.setenv(sim_arena.GRID_NATIVE_ENV, "maybe")
    with pytest.raises(ValueError, match=r"WARP_HET_GRID_NATIVE must be 1 or 0 .*got 'maybe'"):
        open_batch()


@settings(max_examples=8, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**31 - 1))
@example(seed=16653)  # 60 of 4,800 cells ambiguous (equally close things), above a 1% bound
def test_painting_order_does_not_matter(seed):
    """Things overlapping freely (many shared cells): shuffling the task and obstacle slots
    leaves every cell as it was, the closest thing wins whatever the order."""
    cfg = ArenaConfig(robots_per_type=(2, 2, 2), tasks_per_label=(4, 4, 4), obstacle_count=4, arena_size=9.0,
                      obstacle_radius_range=(0.3, 0.6), task_radius=0.5, mode="col", sensor="grid",
                      grid_shape=(20, 20), cell_size=0.5)
    batch = ArenaBatch(cfg, 2, seed=0)
    batch.reset()
    rng = np.random.default_rng(seed)
    scatter(batch, rng, overlap=True)
    batch.observe()
    before = obs_cells(batch).copy()
    check_against_reference(batch, max_ambiguous=0.05)  # freely overlapping things tie more often
    st_ = batch.state()
    for a in range(2):
        for names, n in ((("task_pos", "task_label"), cfg.task_count),
                         (("obstacle_pos", "obstacle_radius"), cfg.obstacle_count)):
            order = rng.permutation(n)
            for name in names:
                st_[name][a] = st_[name][a][order].copy()
    batch.observe()
    np.testing.assert_array_equal(obs_cells(batch), before)


DEBUG_SCRIPT = """
import os
import warp as wp
wp.config.mode = "debug"  # bounds-checked kernels: an out-of-bounds index aborts the process
import numpy as np
from kernels import grid
from warp_het.sim.arena import ArenaBatch, grid_writer
from warp_het.sim.config import ArenaConfig
for shape, size, types in (((40, 40), 0.5, 3), ((7, 3), 1.3, 5), ((1, 1), 0.2, 1)):
    cfg = ArenaConfig(robots_per_type=(2,) * types, tasks_per_label=(3,) * types, arena_size=14.0, mode="col",
                      sensor="grid", grid_shape=shape, cell_size=size, episode_length=4)
    batch = ArenaBatch(cfg, 2, seed=1)
    batch.reset()
    rng = np.random.default_rng(0)
    for _ in range(6):  # crosses an auto-reset
        batch.step(rng.integers(0, 3, batch.rows).astype(np.int32))
    assert int(batch.layout.codes(batch.obs_np).max()) <= cfg.grid_tag_count
    assert set(np.unique(batch.layout.to_dense(batch.obs_np)[:, cfg.sensor_offset:]).tolist()) <= {0.0, 1.0}
assert (grid_writer() is grid.write_grid_kernel(None)) == (os.environ["WARP_HET_GRID_NATIVE"] == "0")  # no fallback
print("debug ok")
"""


@pytest.mark.parametrize("native", ["1", "0"])
def test_warp_debug_mode_grid_has_no_out_of_bounds_access(native):
    """Bounds-checked, with the native wall ranges and with the plain walk (the fallback)."""
    root = Path(__file__).resolve().parents[1]
    env = dict(os.environ, PYTHONPATH=str(root) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    env[sim_arena.GRID_NATIVE_ENV] = native
    out = subprocess.run([sys.executable, "-c", DEBUG_SCRIPT], cwd=root, env=env, capture_output=True, text=True,
                         timeout=300)
    assert out.returncode == 0 and "debug ok" in out.stdout, out.stdout[-2000:] + out.stderr[-2000:]


def test_final_observation_of_staggered_episodes():
    """With unsynchronised episodes only the arenas that end get their final grid observation;
    it is the observation their state would have had without the reset."""
    config = ArenaConfig(robots_per_type=(1, 1, 1), tasks_per_label=(2, 2, 2), obstacle_count=2, arena_size=10.0,
                         sensor="grid", grid_shape=(12, 12), cell_size=0.5, episode_length=7)
    batch = ArenaBatch(config, 5, seed=3, episode_offsets=True)
    batch.reset()
    twin = ArenaBatch(config.replace(episode_length=1000), 5, seed=3)
    rng = np.random.default_rng(0)
    partial = 0
    for _ in range(14):
        before = batch.state_dict()
        actions = rng.integers(0, 3, batch.rows).astype(np.int32)
        obs, _, _, truncated, info = batch.step(actions)
        ended = truncated.reshape(5, -1)[:, 0]
        if ended.any():
            partial += not ended.all()
            twin.load_state_dict(before)  # the same state, an episode that does not end here
            expected, *_ = twin.step(actions)
            rows = np.repeat(ended, batch.robot_count)
            np.testing.assert_array_equal(info["final_obs"][rows], expected[rows])
            assert not np.array_equal(obs[rows], expected[rows])  # obs holds the new episode's
    assert partial >= 2
