"""render_arena pictures and write_gif files."""

from __future__ import annotations

import os

import numpy as np
import pytest
from PIL import Image

from warp_het.sim import presets
from warp_het.sim.arena import ArenaBatch
from warp_het.sim.render import (
    ENGAGED_RING,
    OBSTACLE,
    legend_text,
    render_arena,
    task_colors,
    type_colors,
    world_to_pixel,
)
from warp_het.sim.render import write_gif


def small(types: int = 3, mode: str = "het", **kw):
    return presets.by_types(types, mode=mode).replace(
        robots_per_type=(2,) * types, tasks_per_label=(4,) * types, obstacle_count=4, arena_size=12.0,
        episode_length=400, **kw)


def copy_state(state: dict) -> dict:
    return {k: np.array(v, copy=True) for k, v in state.items()}


@pytest.fixture(scope="module")
def het_state():
    cfg = small(3)
    batch = ArenaBatch(cfg, 2, seed=5)
    batch.reset()
    return cfg, copy_state(batch.state())


def pixel(image, xy):
    col, row = np.rint(xy).astype(int)
    return tuple(int(v) for v in image[row, col])


def test_shape_dtype_and_sizes(het_state):
    cfg, state = het_state
    for size in (480, 200, 64):
        image = render_arena(state, 0, size, labels=cfg.type_names)
        assert image.shape == (size, size, 3) and image.dtype == np.uint8
    image = render_arena(state, 1, labels=cfg.type_names, rays=True, title="step 3  reward 1.0")
    assert image.shape == (480, 480, 3)


def test_robot_centres_have_their_type_colour(het_state):
    cfg, state = het_state
    colors = type_colors(cfg.type_count)
    for arena in (0, 1):
        image = render_arena(state, arena, 480, labels=cfg.type_names, rays=True)
        centres = world_to_pixel(state["robot_pos"][arena], state["arena_bounds"], 480)
        for r, xy in enumerate(centres):
            assert pixel(image, xy) == colors[state["robot_type"][arena, r]], (arena, r)
    # All three type colours really appear.
    present = {tuple(c) for c in image.reshape(-1, 3)}
    assert set(colors) <= present


def test_tasks_take_the_colour_of_their_current_label(het_state):
    cfg, state = het_state
    tints = task_colors(cfg.type_count)
    centres = world_to_pixel(state["task_pos"][0], state["arena_bounds"], 480)
    image = render_arena(state, 0, labels=cfg.type_names)
    for i, xy in enumerate(centres):
        assert pixel(image, xy) == tints[state["task_label"][0, i]]
    relabelled = copy_state(state)
    relabelled["task_label"][0] = (relabelled["task_label"][0] + 1) % cfg.type_count
    image = render_arena(relabelled, 0, labels=cfg.type_names)
    for i, xy in enumerate(centres):
        assert pixel(image, xy) == tints[relabelled["task_label"][0, i]]


def test_obstacles_are_grey(het_state):
    cfg, state = het_state
    image = render_arena(state, 0, labels=cfg.type_names)
    centres = world_to_pixel(state["obstacle_pos"][0], state["arena_bounds"], 480)
    for xy in centres:
        assert pixel(image, xy) == OBSTACLE


def ring_pixels(image, centre, radius_px):
    rows, cols = np.mgrid[0:image.shape[0], 0:image.shape[1]]
    near = (cols - centre[0]) ** 2 + (rows - centre[1]) ** 2 <= radius_px**2
    return int(np.all(image[near] == ENGAGED_RING, axis=-1).sum())


def test_engaged_robot_has_a_ring(het_state):
    cfg, state = het_state
    engaged = copy_state(state)
    engaged["robot_engaged"][0, 1] = 1
    plain = render_arena(state, 0, labels=cfg.type_names)
    marked = render_arena(engaged, 0, labels=cfg.type_names)
    centre = world_to_pixel(state["robot_pos"][0, 1], state["arena_bounds"], 480)
    assert ring_pixels(plain, centre, 20) == 0
    assert ring_pixels(marked, centre, 20) > 30
    # The body keeps its type colour.
    assert pixel(marked, centre) == type_colors(cfg.type_count)[state["robot_type"][0, 1]]
    assert not np.array_equal(plain, marked)


def test_engaged_robots_of_a_real_col_rollout_are_ringed():
    cfg = small(2, mode="col")
    batch = ArenaBatch(cfg, 4, seed=2)
    batch.reset()
    rng = np.random.default_rng(0)
    for _ in range(400):
        batch.step(rng.choice(3, size=batch.rows, p=[0.7, 0.15, 0.15]))
        if batch.state()["robot_engaged"].any():
            break
    state = copy_state(batch.state())
    arena, robot = map(int, np.argwhere(state["robot_engaged"] != 0)[0])
    image = render_arena(state, arena, labels=cfg.type_names)
    centre = world_to_pixel(state["robot_pos"][arena, robot], state["arena_bounds"], 480)
    assert ring_pixels(image, centre, 20) > 30
    assert pixel(image, centre) == type_colors(2)[state["robot_type"][arena, robot]]


def test_many_types_get_distinct_colours():
    colors = type_colors(40)
    assert len(set(colors)) == 40 and OBSTACLE not in colors and ENGAGED_RING not in colors
    assert type_colors(3) == colors[:3]
    cfg = presets.by_types(11).replace(robots_per_type=(1,) * 11, tasks_per_label=(1,) * 11, obstacle_count=2)
    batch = ArenaBatch(cfg, 1, seed=0)
    batch.reset()
    state = batch.state()
    image = render_arena(state, 0, labels=cfg.type_names)
    centres = world_to_pixel(state["robot_pos"][0], state["arena_bounds"], 480)
    for r, xy in enumerate(centres):
        assert pixel(image, xy) == colors[state["robot_type"][0, r]]
    # Without labels the type count is inferred from the state.
    assert np.array_equal(render_arena(state, 0), image)


def test_rays_title_and_legend_draw_something(het_state):
    cfg, state = het_state
    base = render_arena(state, 0, labels=cfg.type_names, legend=False)
    with_rays = render_arena(state, 0, labels=cfg.type_names, legend=False, rays=True)
    assert (np.any(base != with_rays, axis=-1)).sum() > 200
    band = 480 // 28
    titled = render_arena(state, 0, labels=cfg.type_names, legend=False, title="step 7  reward 2.0")
    assert np.any(titled[:band] != base[:band]) and np.array_equal(titled[band:], base[band:])
    legend = render_arena(state, 0, labels=cfg.type_names)
    bottom = {tuple(c) for c in legend[-band:].reshape(-1, 3)}
    assert set(type_colors(3)) | {ENGAGED_RING} <= bottom
    assert not np.any(np.all(base[-band:] == type_colors(3)[0], axis=-1))
    text = legend_text(cfg.type_names)
    assert text.startswith("A=#1f77b4") and "engaged" in text


def test_partial_fan_ray_angles(het_state):
    cfg, state = het_state
    K = state["ray_dist"].shape[2]
    angles = np.linspace(-0.5, 0.5, K)
    a = render_arena(state, 0, rays=True, ray_angles=angles)
    b = render_arena(state, 0, rays=True)
    assert not np.array_equal(a, b)
    with pytest.raises(ValueError, match="ray_angles"):
        render_arena(state, 0, rays=True, ray_angles=np.zeros(K + 1))


def test_bad_input_is_rejected(het_state):
    _, state = het_state
    with pytest.raises(ValueError, match="arena"):
        render_arena(state, 2)
    with pytest.raises(ValueError, match="size"):
        render_arena(state, 0, size=10)
    with pytest.raises(ValueError, match="missing"):
        render_arena({"robot_pos": state["robot_pos"]}, 0)
    with pytest.raises(ValueError, match="robot_type"):
        render_arena(state, 0, labels=["A"])
    with pytest.raises(ValueError):
        type_colors(0)


# write_gif ----------------------------------------------------------------------------------
def frames_of(het_state, n=4):
    cfg, state = het_state
    out = []
    for i in range(n):
        moved = copy_state(state)
        moved["robot_heading"] += 0.5 * i
        out.append(render_arena(moved, 0, size=160, labels=cfg.type_names, title=f"step {i}"))
    return out


def test_write_gif_round_trip(tmp_path, het_state):
    frames = frames_of(het_state, 5)
    path = tmp_path / "sub" / "rollout.gif"
    assert write_gif(frames, path, fps=20) == str(path)
    with Image.open(path) as gif:
        assert gif.n_frames == 5 and gif.size == (160, 160)
        assert gif.info.get("duration") == 50 and gif.info.get("loop") == 0
        gif.seek(0)
        first = np.asarray(gif.convert("RGB"))
    assert np.abs(first.astype(int) - frames[0].astype(int)).max() <= 8
    assert os.listdir(path.parent) == ["rollout.gif"]


def test_write_gif_is_atomic(tmp_path, het_state, monkeypatch):
    path = tmp_path / "keep.gif"
    path.write_bytes(b"old")
    frames = frames_of(het_state, 3)
    bad = frames[:2] + [frames[2][:, :100]]
    with pytest.raises(ValueError, match="frame 2"):
        write_gif(bad, path)
    with pytest.raises(ValueError, match="uint8"):
        write_gif([frames[0].astype(np.float32)], path)
    with pytest.raises(ValueError, match="at least one"):
        write_gif([], path)
    with pytest.raises(ValueError, match="fps"):
        write_gif(frames, path, fps=0)

    real_save = Image.Image.save

    def failing_save(self, fp, *args, **kwargs):
        fp.write(b"GIF89a partial")
        raise OSError("disk full")

    monkeypatch.setattr(Image.Image, "save", failing_save)
    with pytest.raises(OSError, match="disk full"):
        write_gif(frames, path)
    monkeypatch.setattr(Image.Image, "save", real_save)
    assert path.read_bytes() == b"old"
    assert os.listdir(tmp_path) == ["keep.gif"]
    new = tmp_path / "new.gif"
    monkeypatch.setattr(Image.Image, "save", failing_save)
    with pytest.raises(OSError):
        write_gif(frames, new)
    assert not new.exists() and os.listdir(tmp_path) == ["keep.gif"]
