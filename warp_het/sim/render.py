"""Pictures of one arena from `ArenaBatch.state()`, and atomic GIF writing.

`render_arena` draws with PIL's ImageDraw (no matplotlib: ImageDraw draws a frame in milliseconds):

- the floor inside dark walls, static obstacles as grey discs;
- tasks as diamonds in a light tint of the colour of their *current* label;
- robots as discs in the full colour of their type, outlined dark, with a heading tick that
  starts outside the centre (so the centre pixel always shows the type colour);
- engaged robots (held at a collaborative task) with a thick gold ring around the body;
- optionally every sensor ray, from the robot centre to its hit distance, tinted by what it hit;
- a title band (e.g. step and reward) at the top and a colour legend at the bottom.

Type colours come from `type_colors(n)`: tab10 without its grey (9 colours, grey is for
obstacles), then golden-angle hues, so any number of types gets distinct colours.
"""

from __future__ import annotations

import colorsys
import functools
import math
import os
from collections.abc import Sequence

import numpy as np
from PIL import Image, ImageDraw, ImageFont

from warp_het.files import atomic_path
from warp_het.sim.config import TAG_OBSTACLE, TAG_ROBOT, TAG_ROBOT_ENGAGED, TAG_TASK, TAG_WALL

# Fixed colours (RGB).
FLOOR = (246, 245, 240)
BACKGROUND = (255, 255, 255)
WALL = (55, 55, 60)
OBSTACLE = (150, 150, 150)
OBSTACLE_EDGE = (105, 105, 105)
ROBOT_EDGE = (30, 30, 30)
HEADING = (20, 20, 20)
ENGAGED_RING = (255, 190, 0)
TEXT = (20, 20, 20)
RAY_NO_HIT = (215, 215, 215)

# tab10 without grey (reserved for obstacles).
_BASE_COLORS = (
    (31, 119, 180),
    (255, 127, 14),
    (44, 160, 44),
    (214, 39, 40),
    (148, 103, 189),
    (140, 86, 75),
    (227, 119, 194),
    (188, 189, 34),
    (23, 190, 207),
)
TASK_TINT = 0.45
"""Tasks are drawn as `TASK_TINT` of the type colour blended towards white."""
RAY_TINT = 0.55
"""Rays are drawn as their hit colour blended this much towards the floor colour."""

@functools.lru_cache(maxsize=64)
def _type_colors(n: int) -> tuple[tuple[int, int, int], ...]:
    colors = list(_BASE_COLORS[:n])
    i = 0
    while len(colors) < n:
        hue = (0.07 + i * 0.618033988749895) % 1.0
        value = (0.85, 0.65, 0.95)[i % 3]
        sat = (0.75, 0.9, 0.55)[(i // 3) % 3]
        rgb = tuple(int(round(255 * c)) for c in colorsys.hsv_to_rgb(hue, sat, value))
        i += 1
        if rgb in colors or rgb in (OBSTACLE, FLOOR, WALL, ENGAGED_RING):
            continue
        colors.append(rgb)
    return tuple(colors)


def type_colors(n: int) -> list[tuple[int, int, int]]:
    """n distinct RGB colours, one per robot type (index = type = task label)."""
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ValueError(f"n must be a positive int, got {n!r}")
    return list(_type_colors(int(n)))


def _blend(color, toward, amount: float) -> tuple[int, int, int]:
    return tuple(int(round(c + (t - c) * amount)) for c, t in zip(color, toward))


def task_colors(n: int) -> list[tuple[int, int, int]]:
    """Colour of a task of each label: the type colour, lightened."""
    return [_blend(c, (255, 255, 255), TASK_TINT) for c in type_colors(n)]


@functools.lru_cache(maxsize=8)
def _font(px: int):
    try:
        return ImageFont.load_default(size=px)
    except (TypeError, OSError, ImportError):  # Pillow without FreeType: the bitmap font
        return ImageFont.load_default()


def _layout(size: int) -> tuple[int, int]:
    """(band height, margin) in pixels for an image of `size`."""
    band = max(12, size // 28)
    margin = max(3, size // 80)
    return band, margin


def world_to_pixel(points, bounds, size: int = 480) -> np.ndarray:
    """Pixel (column, row) floats of world points [..., 2] in a `size` picture of `render_arena`.

    bounds: [x_min, y_min, x_max, y_max] (``state["arena_bounds"]``). +y points up.
    """
    scale, left, top, _ = _transform(bounds, size)
    p = np.asarray(points, np.float64)
    x0, y1 = float(bounds[0]), float(bounds[3])
    return np.stack([left + (p[..., 0] - x0) * scale, top + (y1 - p[..., 1]) * scale], axis=-1)


def _transform(bounds, size: int):
    band, margin = _layout(size)
    x0, y0, x1, y1 = (float(b) for b in bounds)
    width, height = x1 - x0, y1 - y0
    if not (width > 0 and height > 0):
        raise ValueError(f"arena_bounds must be [x_min, y_min, x_max, y_max] with max > min, got {list(bounds)}")
    avail_w = size - 2 * margin
    avail_h = size - 2 * band - 2 * margin
    scale = min(avail_w / width, avail_h / height)
    left = (size - width * scale) / 2.0
    top = band + margin + (avail_h - height * scale) / 2.0
    return scale, left, top, band


def render_arena(
    state: dict,
    arena: int = 0,
    size: int = 480,
    labels: Sequence[str] | None = None,
    rays: bool = False,
    title: str | None = None,
    *,
    ray_angles: np.ndarray | None = None,
    legend: bool = True,
) -> np.ndarray:
    """A [size, size, 3] uint8 picture of arena `arena` of an `ArenaBatch.state()` dict.

    labels: a name per robot type (e.g. ``config.type_names``); also fixes the number of
    types N for the colours. Without it, N is inferred from the largest type/label present.
    rays: draw every sensor ray from ``state["ray_dist"]``. The state holds no ray directions,
    so pass `ray_angles` ([K] radians relative to the heading, ``ArenaBatch.ray_angles``);
    without it the K rays are assumed evenly spaced over 360 degrees (the default fan).
    title: text for the top band, e.g. ``"step 120  reward 14.0"``.
    legend: draw the type colour legend in the bottom band.
    """
    if isinstance(size, bool) or not isinstance(size, (int, np.integer)) or size < 64:
        raise ValueError(f"size must be an int >= 64, got {size!r}")
    size = int(size)
    missing = [k for k in ("robot_pos", "robot_heading", "robot_type", "arena_bounds") if k not in state]
    if missing:
        raise ValueError(f"state is missing {missing}; pass ArenaBatch.state()")
    arena_n = np.asarray(state["robot_pos"]).shape[0]
    if isinstance(arena, bool) or not isinstance(arena, (int, np.integer)) or not 0 <= arena < arena_n:
        raise ValueError(f"arena must be an int in [0, {arena_n}), got {arena!r}")

    def get(name, default=None):
        value = state.get(name)
        return default if value is None else np.asarray(value)[arena]

    bounds = np.asarray(state["arena_bounds"], np.float64)
    robot_pos = get("robot_pos").astype(np.float64)
    robot_heading = get("robot_heading").astype(np.float64)
    robot_type = get("robot_type").astype(np.int64)
    R = robot_pos.shape[0]
    robot_engaged = get("robot_engaged", np.zeros(R, np.int32))
    robot_radius = get("robot_radius", np.full(R, 0.3)).astype(np.float64)
    task_pos = get("task_pos", np.zeros((0, 2))).astype(np.float64)
    task_label = get("task_label", np.zeros(len(task_pos), np.int64)).astype(np.int64)
    task_radius = get("task_radius", np.full(len(task_pos), 0.4)).astype(np.float64)
    obstacle_pos = get("obstacle_pos", np.zeros((0, 2))).astype(np.float64)
    obstacle_radius = get("obstacle_radius", np.zeros(len(obstacle_pos))).astype(np.float64)

    if labels is not None:
        labels = [str(x) for x in labels]
        n_types = len(labels)
        if n_types < 1:
            raise ValueError("labels must name at least one type")
    else:
        top = max(int(robot_type.max(initial=0)), int(task_label.max(initial=0)))
        n_types = top + 1
        from warp_het.sim.config import type_name

        labels = [type_name(i) for i in range(n_types)]
    if robot_type.size and (robot_type.min() < 0 or robot_type.max() >= n_types):
        raise ValueError(f"robot_type values must be in [0, {n_types}) for {n_types} labels")
    colors = type_colors(n_types)
    tints = task_colors(n_types)

    scale, left, top_px, band = _transform(bounds, size)
    x0, y1 = bounds[0], bounds[3]

    def px(x, y):
        return left + (x - x0) * scale, top_px + (y1 - y) * scale

    image = Image.new("RGB", (size, size), BACKGROUND)
    draw = ImageDraw.Draw(image)
    ax0, ay0 = px(bounds[0], bounds[3])
    ax1, ay1 = px(bounds[2], bounds[1])
    wall = max(2, size // 160)
    draw.rectangle([ax0 - wall, ay0 - wall, ax1 + wall, ay1 + wall], fill=WALL)
    draw.rectangle([ax0, ay0, ax1, ay1], fill=FLOOR)

    def disc(cx, cy, r, fill, outline=None, width=1):
        draw.ellipse([cx - r, cy - r, cx + r, cy + r], fill=fill, outline=outline, width=width)

    for (x, y), rad in zip(obstacle_pos, obstacle_radius):
        cx, cy = px(x, y)
        disc(cx, cy, rad * scale, OBSTACLE, OBSTACLE_EDGE, max(1, size // 320))

    for (x, y), rad, label in zip(task_pos, task_radius, task_label):
        cx, cy = px(x, y)
        r = max(rad * scale, 2.0)
        lab = int(label) if 0 <= label < n_types else 0
        draw.polygon([(cx, cy - r), (cx + r, cy), (cx, cy + r), (cx - r, cy)], fill=tints[lab], outline=colors[lab])

    if rays and "ray_dist" in state:
        ray_dist = get("ray_dist").astype(np.float64)
        ray_tag = get("ray_tag", np.full(ray_dist.shape, -1)).astype(np.int64)
        K = ray_dist.shape[1]
        if ray_angles is None:
            ray_angles = 2.0 * math.pi * np.arange(K) / K
        ray_angles = np.asarray(ray_angles, np.float64)
        if ray_angles.shape != (K,):
            raise ValueError(f"ray_angles must have shape ({K},) to match ray_dist, got {ray_angles.shape}")
        ang = robot_heading[:, None] + ray_angles[None, :]
        ends = robot_pos[:, None, :] + ray_dist[..., None] * np.stack([np.cos(ang), np.sin(ang)], axis=-1)
        ray_colors = {}
        for r in range(R):
            sx, sy = px(*robot_pos[r])
            for k in range(K):
                tag = int(ray_tag[r, k])
                color = ray_colors.get(tag)
                if color is None:
                    color = RAY_NO_HIT if tag < 0 else _blend(_tag_color(tag, colors), FLOOR, RAY_TINT)
                    ray_colors[tag] = color
                draw.line([sx, sy, *px(*ends[r, k])], fill=color, width=1)

    edge = max(1, size // 400)
    ring = max(2, size // 120)
    tick = max(2, size // 240)
    for r in range(R):
        cx, cy = px(*robot_pos[r])
        rad = max(robot_radius[r] * scale, 3.0)
        if robot_engaged[r]:
            outer = rad + ring + 1
            disc(cx, cy, outer, ENGAGED_RING, ROBOT_EDGE, 1)
        t = int(robot_type[r])
        disc(cx, cy, rad, colors[t], ROBOT_EDGE, edge)
        c, s = math.cos(robot_heading[r]), -math.sin(robot_heading[r])
        start = max(0.4 * rad, tick + 1.0)  # keep the centre pixel in the type colour
        end = max(1.45 * rad, start + 2.0)
        draw.line([cx + c * start, cy + s * start, cx + c * end, cy + s * end], fill=HEADING, width=tick)

    font = _font(max(8, band - 4))
    if title:
        draw.text((4, 1), str(title), fill=TEXT, font=font)
    if legend:
        _draw_legend(draw, font, labels, colors, size, band)
    return np.asarray(image)


def _tag_color(tag: int, colors) -> tuple[int, int, int]:
    if tag == TAG_WALL:
        return WALL
    if tag == TAG_OBSTACLE:
        return OBSTACLE_EDGE
    if tag in (TAG_ROBOT, TAG_ROBOT_ENGAGED):
        return ROBOT_EDGE if tag == TAG_ROBOT else ENGAGED_RING
    label = tag - TAG_TASK
    return colors[label] if 0 <= label < len(colors) else ROBOT_EDGE


def _draw_legend(draw, font, labels, colors, size, band) -> None:
    y = size - band + 1
    box = band - 5

    def width(items):
        return sum(box + 3 + int(draw.textlength(text, font=font)) + 8 for text, _ in items)

    items = [(f"robot/task {name}", color) for name, color in zip(labels, colors)] + [("engaged", ENGAGED_RING)]
    if width(items) > size - 4:  # many types: names only
        items = [(name, color) for name, color in zip(labels, colors)] + [("engaged", ENGAGED_RING)]
    x = 4
    for text, color in items:
        if x + box + 4 >= size:
            break
        draw.rectangle([x, y + 1, x + box, y + 1 + box], fill=color, outline=ROBOT_EDGE)
        x += box + 3
        draw.text((x, y), text, fill=TEXT, font=font)
        x += int(draw.textlength(text, font=font)) + 8


def legend_text(labels: Sequence[str]) -> str:
    """A plain-text legend, e.g. for a caption: ``A=#1f77b4, B=#ff7f0e, engaged ring=#ffbe00``."""
    colors = type_colors(len(labels))
    parts = [f"{name}=#{r:02x}{g:02x}{b:02x}" for name, (r, g, b) in zip(labels, colors)]
    parts.append("engaged ring=#{:02x}{:02x}{:02x}".format(*ENGAGED_RING))
    return ", ".join(parts)


def write_gif(frames: Sequence[np.ndarray], path, fps: float = 10) -> str:
    """Writes frames (each HxWx3 uint8, all the same shape) as a looping GIF; returns the path.

    The file is written next to `path` under a temporary name and renamed into place, so
    `path` is either the complete new GIF or untouched. Note that GIF stores frame times in
    1/100 s, and identical consecutive frames are merged by Pillow.
    """
    if isinstance(fps, bool) or not isinstance(fps, (int, float, np.number)) or not math.isfinite(fps) or fps <= 0:
        raise ValueError(f"fps must be a positive number, got {fps!r}")
    frames = list(frames) if frames is not None else []
    if not frames:
        raise ValueError("frames must hold at least one frame")
    first = np.asarray(frames[0])
    images = []
    for i, frame in enumerate(frames):
        frame = np.asarray(frame)
        if frame.dtype != np.uint8 or frame.ndim != 3 or frame.shape[2] != 3:
            raise ValueError(f"frame {i} must be an HxWx3 uint8 array, got shape {frame.shape} dtype {frame.dtype}")
        if frame.shape != first.shape:
            raise ValueError(f"frame {i} has shape {frame.shape}, frame 0 has {first.shape}; all must match")
        images.append(Image.fromarray(frame, "RGB"))
    with atomic_path(path) as tmp, open(tmp, "wb") as handle:
        images[0].save(handle, format="GIF", save_all=True, append_images=images[1:],
                       duration=max(10, int(round(1000.0 / fps))), loop=0)
    path = os.fspath(path)
    return path
