"""Float64 numpy references of the simulator kernels, and a `Shadow` that mirrors an ArenaBatch.

Nothing here imports the kernels: the references are written from the documented semantics
(docs/DESIGN.md §2, the kernel docstrings) so that the tests in test_kernels.py compare two
independent implementations. The only thing borrowed from Warp is its random generator
(PCG, `wp.rand_init` / `wp.randf`), re-implemented here bit for bit so that spawns and
respawns can be predicted exactly.

The references' own checks, on hand-computed cases, are in test_references.py.
"""

from __future__ import annotations

import math

import numpy as np

from warp_het.sim.config import TAG_OBSTACLE, TAG_ROBOT, TAG_ROBOT_ENGAGED, TAG_TASK, TAG_WALL, ArenaConfig

GONE = -1
MODES = {"het": 0, "seq": 1, "col": 2}
F32 = np.float32

# --------------------------------------------------------------------------------------------
# Warp's random generator (warp/native/rand.h), bit for bit.
# --------------------------------------------------------------------------------------------
M32 = 0xFFFFFFFF


def pcg(state: int) -> int:
    b = (state * 747796405 + 2891336453) & M32
    c = (((b >> ((b >> 28) + 4)) ^ b) * 277803737) & M32
    return ((c >> 22) ^ c) & M32


def rand_init(seed: int, offset: int) -> int:
    return pcg((seed + pcg(offset & M32)) & M32)


M64 = (1 << 64) - 1


def splitmix64(x: int) -> int:
    x = (x + 0x9E3779B97F4A7C15) & M64
    x = ((x ^ (x >> 30)) * 0xBF58476D1CE4E5B9) & M64
    x = ((x ^ (x >> 27)) * 0x94D049BB133111EB) & M64
    return x ^ (x >> 31)


def episode_offset(seed: int, arena_id: int, episode_length: int) -> int:
    """Start step of global arena `arena_id`'s first episode with episode offsets (Python ints):
    floor(L * frac(u + id / golden ratio)) in 64-bit fixed point, u = splitmix64(seed ^ salt)."""
    x = (splitmix64(seed ^ 0x5EED0FF5E7) + arena_id * 0x9E3779B97F4A7C15) & M64
    return ((x >> 32) * episode_length) >> 32


class Rng:
    """One arena's stream: `randf` is wp.randf (24 random bits / 2**24, a float32)."""

    def __init__(self, state: int):
        self.state = state

    def randf(self) -> np.float32:
        self.state = pcg(self.state)
        return F32((self.state >> 8) * (1.0 / 16777216.0))


# --------------------------------------------------------------------------------------------
# Type encoding (Eq. 2-4 of the paper), written out independently of warp_het.sim.encoding.
# --------------------------------------------------------------------------------------------
def paper_encoding(kind: str, type_index: int, n: int) -> np.ndarray:
    t = np.zeros(n)
    if kind == "ste":
        t[:] = -1.0
        t[type_index] = 1.0
    elif kind == "ohe":
        t[type_index] = 1.0
    elif kind == "ohe_centered":  # one-hot minus its mean
        t[:] = -1.0 / n
        t[type_index] = 1.0 - 1.0 / n
    elif kind == "ohe_scaled":
        t[type_index] = 2.0
    return np.concatenate([[0.0], t, [0.0, 0.0, 0.0]])


# --------------------------------------------------------------------------------------------
# Rays
# --------------------------------------------------------------------------------------------
def ray_angles(cfg: ArenaConfig) -> np.ndarray:
    """Ray directions relative to the heading [rad]: even spacing over 360, else a centred fan."""
    k = cfg.ray_count
    if cfg.ray_fov_deg >= 360.0:
        return 2.0 * math.pi * np.arange(k) / k
    if k == 1:
        return np.zeros(1)
    fov = math.radians(cfg.ray_fov_deg)
    return -fov / 2.0 + fov / (k - 1) * np.arange(k)


def arena_discs(state: dict, a: int):
    """Every disc of arena a in the kernel's order: obstacles, tasks, robots. (centres, radii, tags, robot index or -1)."""
    obs_p = state["obstacle_pos"][a].astype(np.float64).reshape(-1, 2)
    obs_r = state["obstacle_radius"][a].astype(np.float64).reshape(-1)
    task_p = state["task_pos"][a].astype(np.float64).reshape(-1, 2)
    task_r = state["task_radius"][a].astype(np.float64).reshape(-1)
    task_tag = TAG_TASK + state["task_label"][a].astype(np.int64)
    rob_p = state["robot_pos"][a].astype(np.float64).reshape(-1, 2)
    rob_r = state["robot_radius"][a].astype(np.float64).reshape(-1)
    rob_tag = np.where(state["robot_engaged"][a] != 0, TAG_ROBOT_ENGAGED, TAG_ROBOT)
    centres = np.concatenate([obs_p, task_p, rob_p])
    radii = np.concatenate([obs_r, task_r, rob_r])
    tags = np.concatenate([np.full(len(obs_r), TAG_OBSTACLE), task_tag, rob_tag]).astype(np.int64)
    owner = np.concatenate([np.full(len(obs_r) + len(task_r), -1), np.arange(len(rob_r))])
    return centres, radii, tags, owner


def cast_rays_ref(cfg: ArenaConfig, state: dict, a: int, eps: float = 1e-4):
    """Float64 sphere-casts of every robot of arena a.

    Returns dist [R, K] in metres (ray_length when nothing is hit), tag [R, K] (-1: no hit) and
    ambiguous [R, K]: rays whose answer float32 rounding may legitimately flip (a disc grazed
    within `eps` of tangency, two different things within `eps` of each other, a hit within
    `eps` of the ray length, an origin within `eps` of an inflated disc's rim).
    """
    length, cast = float(cfg.ray_length), float(cfg.ray_cast_radius)
    lo_x, lo_y, hi_x, hi_y = (float(v) for v in state["arena_bounds"])
    centres, radii, tags, owner = arena_discs(state, a)
    inflated = radii + cast
    pos = state["robot_pos"][a].astype(np.float64).reshape(-1, 2)
    heading = state["robot_heading"][a].astype(np.float64)
    angles = ray_angles(cfg)
    R, K = len(pos), len(angles)
    out_d = np.full((R, K), length)
    out_t = np.full((R, K), -1, np.int64)
    out_amb = np.zeros((R, K), bool)
    for r in range(R):
        o = pos[r]
        th = heading[r] + angles
        ux, uy = np.cos(th), np.sin(th)
        # Walls: the box shrunk by the cast radius.
        with np.errstate(divide="ignore", invalid="ignore"):
            tx = np.where(ux > 0, (hi_x - cast - o[0]) / ux, np.where(ux < 0, (lo_x + cast - o[0]) / ux, np.inf))
            ty = np.where(uy > 0, (hi_y - cast - o[1]) / uy, np.where(uy < 0, (lo_y + cast - o[1]) / uy, np.inf))
        t_wall = np.maximum(np.minimum(tx, ty), 0.0)
        keep = owner != r
        d = centres[keep] - o  # [M, 2]
        q = inflated[keep]
        dtag = tags[keep]
        dd = (d**2).sum(axis=1)
        inside = dd <= q**2
        b = np.outer(ux, d[:, 0]) + np.outer(uy, d[:, 1])  # [K, M]
        disc = b**2 - (dd - q**2)
        hit = (b > 0) & (disc >= 0)
        t_disc = np.where(hit, b - np.sqrt(np.maximum(disc, 0.0)), np.inf)
        t_disc = np.where(inside[None, :], 0.0, t_disc)
        all_t = np.concatenate([t_wall[:, None], t_disc], axis=1)  # wall first: it wins exact ties
        all_tag = np.concatenate([[TAG_WALL], dtag])
        best = np.argmin(all_t, axis=1)
        t_best = all_t[np.arange(K), best]
        hit_any = t_best < length
        out_d[r] = np.where(hit_any, t_best, length)
        out_t[r] = np.where(hit_any, all_tag[best], -1)
        # Ambiguity: tangent discs that could be the nearest thing, near-ties, the length edge, rims.
        perp = np.abs(np.outer(ux, d[:, 1]) - np.outer(uy, d[:, 0]))
        reach = np.minimum(t_best, length) + eps
        tangent = (b > 0) & (np.abs(perp - q[None, :]) < eps) & (b - np.sqrt(np.maximum(disc, 0)) <= reach[:, None])
        tangent &= ~inside[None, :]
        amb = tangent.any(axis=1)
        amb |= np.abs(t_best - length) < eps
        amb |= np.any(np.abs(np.sqrt(dd) - q) < eps)
        other = np.where(all_tag[None, :] != out_t[r][:, None], all_t, np.inf)
        amb |= hit_any & (other.min(axis=1) - t_best < eps)
        out_amb[r] = amb
    return out_d, out_t, out_amb


def ray_obs_block(cfg: ArenaConfig, dist: np.ndarray, tag: np.ndarray) -> np.ndarray:
    """The K ray blocks of one robot: one-hot tag (tag_count), no-hit flag, dist / ray_length."""
    n_tag = cfg.tag_count
    out = np.zeros((len(dist), n_tag + 2))
    for k, (d, t) in enumerate(zip(dist, tag)):
        if t >= 0:
            out[k, t] = 1.0
        else:
            out[k, n_tag] = 1.0
        out[k, n_tag + 1] = d / cfg.ray_length
    return out.reshape(-1)


# --------------------------------------------------------------------------------------------
# Motion, collision, tasks, spawn: per arena, plain float64 Python in the kernels' order.
# --------------------------------------------------------------------------------------------
def wrap_angle(x: float) -> float:
    return x - 2.0 * math.pi * math.floor((x + math.pi) / (2.0 * math.pi))


def angle_diff(x, y):
    return (np.asarray(x, np.float64) - np.asarray(y, np.float64) + np.pi) % (2 * np.pi) - np.pi


def motion_ref(cfg: ArenaConfig, types, heading, engaged, actions):
    """(new heading [R], requested move [R, 2], turn [R]) for differential drive; engaged robots hold."""
    R = len(types)
    new_h, move, turn = np.zeros(R), np.zeros((R, 2)), np.zeros(R)
    for r in range(R):
        t, h = int(types[r]), float(heading[r])
        tr = 0.0
        if engaged[r] == 0:
            if actions[r] == 0:
                s = cfg.robot_speed[t] * cfg.dt
                move[r] = (s * math.cos(h), s * math.sin(h))
            elif actions[r] == 1:
                tr = 1.0
            elif actions[r] == 2:
                tr = -1.0
        turn[r] = tr
        new_h[r] = wrap_angle(h + tr * math.radians(cfg.robot_turn_rate[t]) * cfg.dt)
    return new_h, move, turn


TOL = 1e-4  # overlap still counted as touching (collision.OVERLAP_TOLERANCE)
PASSES = 3


def _push_out(px, py, radius, cx, cy, other):
    dx, dy = px - cx, py - cy
    gap = radius + other
    dsq = dx * dx + dy * dy
    if dsq >= gap * gap:
        return px, py
    dist = math.sqrt(dsq)
    if dist > 1e-9:
        return cx + dx * gap / dist, cy + dy * gap / dist
    return cx + gap, cy


def collision_ref(bounds, pos, radius, move, obstacle_pos, obstacle_radius, task_pos, task_radius):
    """Robots move in slot order, pushed out of walls/discs (3 passes); still overlapping -> stay.

    Returns (new positions [R, 2], achieved forward fraction [R]).
    """
    lo_x, lo_y, hi_x, hi_y = (float(v) for v in bounds)
    pos = np.array(pos, np.float64)
    R = len(pos)
    fwd = np.zeros(R)
    for r in range(R):
        mx, my = float(move[r][0]), float(move[r][1])
        msq = mx * mx + my * my
        if msq == 0.0:
            continue
        rad = float(radius[r])
        sx, sy = pos[r]
        px, py = sx + mx, sy + my
        for _ in range(PASSES):
            px = min(max(px, lo_x + rad), hi_x - rad)
            py = min(max(py, lo_y + rad), hi_y - rad)
            for (cx, cy), q in zip(obstacle_pos, obstacle_radius):
                px, py = _push_out(px, py, rad, float(cx), float(cy), float(q))
            for (cx, cy), q in zip(task_pos, task_radius):
                px, py = _push_out(px, py, rad, float(cx), float(cy), float(q))
            for j in range(R):
                if j != r:
                    px, py = _push_out(px, py, rad, pos[j, 0], pos[j, 1], float(radius[j]))
        blocked = not (lo_x + rad - TOL <= px <= hi_x - rad + TOL and lo_y + rad - TOL <= py <= hi_y - rad + TOL)
        discs = [(c, q) for c, q in zip(obstacle_pos, obstacle_radius)] + [(c, q) for c, q in zip(task_pos, task_radius)]
        discs += [(pos[j], radius[j]) for j in range(R) if j != r]
        for (cx, cy), q in discs:
            gap = rad + float(q) - TOL
            if (px - cx) ** 2 + (py - cy) ** 2 < gap * gap:
                blocked = True
        if blocked:
            px, py = sx, sy
        pos[r] = (px, py)
        fwd[r] = min(max(((px - sx) * mx + (py - sy) * my) / msq, 0.0), 1.0)
    return pos, fwd


def spot_is_free(p, radius, margin, discs) -> bool:
    for (cx, cy), q in discs:
        gap = radius + q + margin
        if (p[0] - cx) ** 2 + (p[1] - cy) ** 2 < gap * gap:
            return False
    return True


SPAWN_ATTEMPTS = 2000


def find_free_spot(rng: Rng, radius, margin, bounds, discs):
    """Uniform candidates (x then y drawn, float32 arithmetic as in the kernel) until free."""
    b = [F32(v) for v in bounds]
    rad, m = F32(radius), F32(margin)
    lo_x, lo_y = b[0] + rad + m, b[1] + rad + m
    span_x = b[2] - b[0] - F32(2.0) * (rad + m)
    span_y = b[3] - b[1] - F32(2.0) * (rad + m)
    p = (0.0, 0.0)
    for _ in range(SPAWN_ATTEMPTS):
        x = float(lo_x + span_x * rng.randf())
        y = float(lo_y + span_y * rng.randf())
        p = (x, y)
        if spot_is_free(p, float(rad), float(m), discs):
            return p, False
    return p, True


class ArenaRef:
    """The full float64 state of one arena, including what the batch keeps internal."""

    def __init__(self, cfg: ArenaConfig, seed: int, arena_id: int):
        self.cfg = cfg
        self.rng = Rng(rand_init(seed, arena_id))
        half = cfg.arena_size / 2.0
        self.bounds = (-half, -half, half, half)
        self.types = np.array(cfg.robot_types())
        self.robot_radius = np.array(cfg.robot_radius, np.float64)[self.types]
        self.task_radius = np.full(cfg.task_count, float(cfg.task_radius))
        self.initial_label = np.array(cfg.initial_task_labels())
        N = cfg.type_count
        self.m = dict(cum_reward=0.0, right=np.zeros(N, int), wrong=np.zeros(N, int), full=0,
                      delay_sum=np.zeros(N), delay_count=np.zeros(N, int), wait_sum=np.zeros(N),
                      wait_count=np.zeros(N, int), steps=0, spawn_failures=0)

    def spawn(self, start: int = 0):
        """A new episode starting at episode step `start`."""
        c, R, T, O = self.cfg, self.cfg.robot_count, self.cfg.task_count, self.cfg.obstacle_count
        lo, hi = c.obstacle_radius_range
        self.obstacle_pos, self.obstacle_radius = np.zeros((O, 2)), np.zeros(O)
        for i in range(O):
            rad = float(F32(lo) + (F32(hi) - F32(lo)) * self.rng.randf())
            self.obstacle_radius[i] = rad
            discs = list(zip(self.obstacle_pos[:i], self.obstacle_radius[:i]))
            p, fail = find_free_spot(self.rng, rad, c.spawn_margin, self.bounds, discs)
            self.obstacle_pos[i] = p
            self.m["spawn_failures"] += fail
        self.task_pos = np.zeros((T, 2))
        obstacles = list(zip(self.obstacle_pos, self.obstacle_radius))
        for i in range(T):
            discs = obstacles + list(zip(self.task_pos[:i], self.task_radius[:i]))
            p, fail = find_free_spot(self.rng, self.task_radius[i], c.spawn_margin, self.bounds, discs)
            self.task_pos[i] = p
            self.m["spawn_failures"] += fail
        self.task_label = self.initial_label.copy()
        self.stage_start = np.full(T, start, int)
        self.robot_pos, self.heading = np.zeros((R, 2)), np.zeros(R)
        tasks = list(zip(self.task_pos, self.task_radius))
        for i in range(R):
            discs = obstacles + tasks + list(zip(self.robot_pos[:i], self.robot_radius[:i]))
            p, fail = find_free_spot(self.rng, self.robot_radius[i], c.spawn_margin, self.bounds, discs)
            self.robot_pos[i] = p
            self.m["spawn_failures"] += fail
            self.heading[i] = float((F32(2.0) * self.rng.randf() - F32(1.0)) * F32(math.pi))
        self.engaged = np.zeros(R, int)
        self.engaged_since = np.zeros(R, int)
        self.contact = np.zeros((R, T), bool)
        self.forward = np.zeros(R)
        self.turn = np.zeros(R)
        self.episode_step = start

    def load(self, state: dict, a: int):
        """Adopts the batch's (float32) geometry for arena a; internal bookkeeping stays ours."""
        self.robot_pos = state["robot_pos"][a].astype(np.float64).copy()
        self.heading = state["robot_heading"][a].astype(np.float64).copy()
        self.engaged = state["robot_engaged"][a].astype(int).copy()
        self.task_pos = state["task_pos"][a].astype(np.float64).copy()
        self.task_label = state["task_label"][a].astype(int).copy()
        self.obstacle_pos = state["obstacle_pos"][a].astype(np.float64).reshape(-1, 2).copy()
        self.obstacle_radius = state["obstacle_radius"][a].astype(np.float64).reshape(-1).copy()

    def tasks(self, reward):
        """Task logic of one step (after collisions), robots in slot order; respawns at the end."""
        c, m = self.cfg, self.m
        mode = MODES[c.mode]
        last = c.type_count - 1
        step = self.episode_step
        R, T = len(self.types), len(self.task_label)
        for r in range(R):
            t = int(self.types[r])
            reach = self.robot_radius[r] + c.contact_tolerance
            free = self.engaged[r] == 0
            for k in range(T):
                label = int(self.task_label[k])
                lim = reach + self.task_radius[k]
                touching = ((self.robot_pos[r] - self.task_pos[k]) ** 2).sum() <= lim * lim and label != GONE
                was = self.contact[r, k]
                self.contact[r, k] = touching
                if not (touching and not was and free):
                    continue
                if label != t:
                    reward[r] += c.col_reward_wrong if mode == 2 else c.reward_wrong
                    m["wrong"][label] += 1
                    continue
                m["right"][label] += 1
                m["delay_sum"][label] += step - self.stage_start[k]
                m["delay_count"][label] += 1
                self.stage_start[k] = step
                if mode == 2:
                    self.engaged[r] = k + 1
                    self.engaged_since[r] = step
                    free = False
                    if label == last:
                        for j in range(R):
                            if self.engaged[j] == k + 1:
                                tj = int(self.types[j])
                                reward[j] += c.col_reward[tj]
                                m["wait_sum"][tj] += step - self.engaged_since[j]
                                m["wait_count"][tj] += 1
                                self.engaged[j] = 0
                        m["full"] += 1
                        self.task_label[k] = GONE
                    else:
                        self.task_label[k] = label + 1
                else:
                    reward[r] += c.reward_right
                    if mode == 0 or label == last:
                        m["full"] += 1
                        self.task_label[k] = GONE
                    else:
                        self.task_label[k] = label + 1
        respawned = []
        for k in range(T):
            if self.task_label[k] == GONE:
                discs = list(zip(self.obstacle_pos, self.obstacle_radius))
                discs += [(self.task_pos[i], self.task_radius[i]) for i in range(T) if i != k]
                discs += list(zip(self.robot_pos, self.robot_radius))
                p, fail = find_free_spot(self.rng, self.task_radius[k], c.spawn_margin, self.bounds, discs)
                self.task_pos[k] = p
                m["spawn_failures"] += fail
                self.task_label[k] = self.initial_label[k]
                self.stage_start[k] = step
                self.contact[:, k] = False
                respawned.append(k)
        m["cum_reward"] += float(reward.sum())
        m["steps"] += 1
        return respawned

    def step(self, actions):
        """One full step (motion, collision, tasks); returns (reward [R], respawned task slots, reset?)."""
        c = self.cfg
        self.heading, move, self.turn = motion_ref(c, self.types, self.heading, self.engaged, actions)
        self.robot_pos, self.forward = collision_ref(self.bounds, self.robot_pos, self.robot_radius, move,
                                                     self.obstacle_pos, self.obstacle_radius, self.task_pos,
                                                     self.task_radius)
        reward = np.zeros(len(self.types))
        respawned = self.tasks(reward)
        self.episode_step += 1
        reset = self.episode_step >= c.episode_length
        return reward, respawned, reset


class Shadow:
    """Float64 mirror of an ArenaBatch: one ArenaRef per arena, random streams keyed like the
    batch's, each arena on its own episode clock (started at its offset with `episode_offsets`)."""

    def __init__(self, cfg: ArenaConfig, arena_count: int, seed: int = 0, first_arena: int = 0,
                 episode_offsets: bool = False):
        self.cfg = cfg
        self.arenas = [ArenaRef(cfg, seed, first_arena + a) for a in range(arena_count)]
        self.offsets = [episode_offset(seed, first_arena + a, cfg.episode_length) if episode_offsets else 0
                        for a in range(arena_count)]

    def reset(self):
        for ar, start in zip(self.arenas, self.offsets):
            ar.spawn(start)

    def load(self, state: dict):
        for a, ar in enumerate(self.arenas):
            ar.load(state, a)

    def step(self, actions):
        """Returns (reward [rows], respawned task slots per arena, truncated bool [arenas]); an
        arena whose episode ended is re-spawned at step 0."""
        R = self.cfg.robot_count
        rewards, respawned, ended = [], [], []
        for a, ar in enumerate(self.arenas):
            rew, resp, reset = ar.step(np.asarray(actions)[a * R:(a + 1) * R])
            rewards.append(rew)
            respawned.append(resp)
            ended.append(reset)
            if reset:
                ar.spawn(0)
        return np.concatenate(rewards), respawned, np.array(ended, bool)


# --------------------------------------------------------------------------------------------
# Geometry checks shared by the tests
# --------------------------------------------------------------------------------------------
def penetrations(state: dict, a: int) -> dict:
    """Deepest overlap [m] of any robot of arena a with walls, obstacles, tasks, other robots."""
    lo_x, lo_y, hi_x, hi_y = (float(v) for v in state["arena_bounds"])
    p = state["robot_pos"][a].astype(np.float64)
    r = state["robot_radius"][a].astype(np.float64)
    wall = np.max(np.concatenate([lo_x + r - p[:, 0], p[:, 0] + r - hi_x, lo_y + r - p[:, 1], p[:, 1] + r - hi_y]))

    def disc_overlap(c, q):
        c = np.asarray(c, np.float64).reshape(-1, 2)
        if len(c) == 0:
            return 0.0
        d = np.linalg.norm(p[:, None, :] - c[None, :, :], axis=2)
        return float(np.max(r[:, None] + np.asarray(q, np.float64).reshape(-1)[None, :] - d))

    d = np.linalg.norm(p[:, None, :] - p[None, :, :], axis=2)
    rr = r[:, None] + r[None, :] - d
    np.fill_diagonal(rr, -np.inf)
    return {
        "wall": float(wall),
        "obstacle": disc_overlap(state["obstacle_pos"][a], state["obstacle_radius"][a]),
        "task": disc_overlap(state["task_pos"][a], state["task_radius"][a]),
        "robot": float(rr.max()) if len(r) > 1 else 0.0,
    }


# --------------------------------------------------------------------------------------------
# Grid sensor (docs/DESIGN.md §3): per robot, the tag of every cell of a grid rotating with it.
# --------------------------------------------------------------------------------------------
def grid_cells_ref(cfg: ArenaConfig, state: dict, a: int, r: int, eps: float = 0.0) -> np.ndarray:
    """int64 [rows, cols]: the grid tag of each cell of robot (a, r), -1 where nothing is.

    Cell (i, j) is the square u in [(i - rows/2) s, (i + 1 - rows/2) s], v in [(j - cols/2) s,
    (j + 1 - cols/2) s] of the robot frame (u along the heading, v to its left). What overlaps
    a cell (ML-Agents' BoxOverlapChecker): the wall band, box colliders `grid_wall_thickness`
    thick just outside the arena (a cell is in it when a corner lies outside the arena and the
    square overlaps the grown box: separating axes x, y and the cell's own two, on corners), and
    discs (obstacles, other robots, tasks: the square's closest point strictly within the
    radius). Tags: 0 wall or obstacle, 1 robot, 2 + label task. The cell reports the overlapping
    thing closest to the robot (ProcessClosestColliders): the distance from the robot to the
    thing's point closest to the cell centre, ties to the higher tag.

    eps > 0 grows every disc and the band (the arena shrinks, the grown box grows, by eps) and
    favours higher tags by eps per tag in the distance comparison; eps < 0 does the opposite, so
    cells whose answer two opposite eps disagree on are ambiguous.
    """
    rows, cols = cfg.grid_shape
    s = cfg.cell_size
    o = state["robot_pos"][a, r].astype(np.float64)
    h = float(state["robot_heading"][a, r])
    fwd = np.array([math.cos(h), math.sin(h)])
    left = np.array([-math.sin(h), math.cos(h)])
    u_lo = (np.arange(rows) - rows / 2.0) * s  # [rows]
    v_lo = (np.arange(cols) - cols / 2.0) * s  # [cols]
    centre = (o[None, None, :] + (u_lo[:, None, None] + s / 2) * fwd[None, None, :]
              + (v_lo[None, :, None] + s / 2) * left[None, None, :])  # [rows, cols, 2] world
    best = np.full((rows, cols), np.inf)
    tag = np.full((rows, cols), -1, np.int64)

    def offer(hit: np.ndarray, point: np.ndarray, t: int) -> None:
        """Things of tag t over the cells `hit`, their points closest to the cell centres `point`."""
        key = np.linalg.norm(point - o, axis=-1) - eps * t
        win = hit & ((key < best) | ((key == best) & (t > tag)))
        best[win], tag[win] = key[win], t

    # Walls: the band between the arena (shrunk by eps) and the grown box (grown by eps).
    half = cfg.arena_size / 2.0
    inner, outer = half - eps, half + cfg.grid_wall_thickness + eps
    corners = np.stack([o[None, None, :] + (u_lo[:, None, None] + du) * fwd[None, None, :]
                        + (v_lo[None, :, None] + dv) * left[None, None, :]
                        for du in (0.0, s) for dv in (0.0, s)])  # [4, rows, cols, 2]
    partly_out = (np.abs(corners) > inner).any(axis=(0, 3))
    over = ((corners.min(axis=0) < outer) & (corners.max(axis=0) > -outer)).all(axis=2)  # world x, y
    box = np.array([(x, y) for x in (-outer, outer) for y in (-outer, outer)]) - o  # grown box corners
    bu, bv = box @ fwd, box @ left
    over &= ((u_lo < bu.max()) & (u_lo + s > bu.min()))[:, None]
    over &= ((v_lo < bv.max()) & (v_lo + s > bv.min()))[None, :]
    c = centre
    point = np.clip(c, -half - cfg.grid_wall_thickness, half + cfg.grid_wall_thickness)
    inside = (np.abs(c) < half).all(axis=2)  # the nearest wall face from inside
    gap = half - np.abs(c)  # [rows, cols, 2]
    axis = np.argmin(gap, axis=2)
    face = c.copy()
    for k in (0, 1):
        pick = inside & (axis == k)
        face[pick, k] = np.sign(c[pick, k]) * half
    point = np.where(inside[..., None], face, point)
    offer(partly_out & over, point, 0)
    discs = [(state["obstacle_pos"][a].reshape(-1, 2), state["obstacle_radius"][a].reshape(-1),
              np.zeros(len(state["obstacle_radius"][a].reshape(-1)), np.int64)),
             (state["robot_pos"][a].reshape(-1, 2), state["robot_radius"][a].reshape(-1),
              np.ones(len(state["robot_radius"][a].reshape(-1)), np.int64)),
             (state["task_pos"][a].reshape(-1, 2), state["task_radius"][a].reshape(-1),
              2 + state["task_label"][a].astype(np.int64))]
    for kind, (cs, qs, ts) in enumerate(discs):
        for k in range(len(qs)):
            if (kind == 1 and k == r) or ts[k] < 0:
                continue
            p = cs[k].astype(np.float64)
            d = p - o
            u, v, q = float(d @ fwd), float(d @ left), float(qs[k]) + eps
            gu = np.maximum(np.maximum(u_lo - u, u - (u_lo + s)), 0.0)
            gv = np.maximum(np.maximum(v_lo - v, v - (v_lo + s)), 0.0)
            hit = gu[:, None] ** 2 + gv[None, :] ** 2 < q * q
            to_c = c - p
            n = np.linalg.norm(to_c, axis=-1, keepdims=True)
            point = np.where(n > q, p + to_c * (q / np.maximum(n, 1e-300)), c)
            offer(hit, point, int(ts[k]))
    return tag


def grid_obs_ref(cfg: ArenaConfig, cells: np.ndarray) -> np.ndarray:
    """The dense grid part of one observation row from `grid_cells_ref`: rows x cols x T, one-hot."""
    out = np.zeros((cells.size, cfg.grid_tag_count))
    flat = cells.reshape(-1)
    out[np.flatnonzero(flat >= 0), flat[flat >= 0]] = 1.0
    return out.reshape(-1)
