"""Motion: differential drive with three discrete actions, and the robot's own-motion features.

Actions: 0 forward (speed * dt along the heading), 1 turn left, 2 turn right (turn_rate * dt).
Engaged robots (held at a collaborative task) ignore their actions. The forward move computed
here is only a request: the collision kernel decides where the robot ends up.
"""

import warp as wp

from .structs import ArenaModel, ArenaState

wp.set_module_options({"enable_backward": False, "optimization_level": 3})

ACTION_FORWARD = wp.constant(0)
ACTION_LEFT = wp.constant(1)
ACTION_RIGHT = wp.constant(2)


@wp.func
def wrap_angle(x: float) -> float:
    """x wrapped into [-pi, pi)."""
    return x - 2.0 * wp.pi * wp.floor((x + wp.pi) / (2.0 * wp.pi))


@wp.kernel
def apply_actions(model: ArenaModel, actions: wp.array(dtype=wp.int32), state: ArenaState):
    """Turns robot (a, r) and records the forward move its action requests.

    actions [A*R] in {0, 1, 2}, row a*R + r. Writes state.robot_heading [rad] (in place),
    state.robot_move [m] (the requested forward move, or zero) and state.robot_turn in {-1, 0, 1}.
    """
    a, r = wp.tid()
    robot_n = model.robot_type.shape[1]
    action = actions[a * robot_n + r]
    t = model.robot_type[a, r]
    heading = state.robot_heading[a, r]
    move = wp.vec2(0.0, 0.0)
    turn = float(0.0)
    if state.robot_engaged[a, r] == 0:
        if action == ACTION_FORWARD:
            step = model.type_speed[t] * model.dt
            move = wp.vec2(step * wp.cos(heading), step * wp.sin(heading))
        elif action == ACTION_LEFT:
            turn = 1.0
        elif action == ACTION_RIGHT:
            turn = -1.0
    state.robot_heading[a, r] = wrap_angle(heading + turn * model.type_turn_rate[t] * model.dt)
    state.robot_move[a, r] = move
    state.robot_turn[a, r] = turn


@wp.kernel
def write_self_obs(model: ArenaModel, state: ArenaState, from_step: int, obs: wp.array2d(dtype=float)):
    """obs[a*R + r, :E+M] = [type encoding (E), achieved forward fraction, turn, sin, cos of heading].

    Only arenas whose episode step is >= from_step (0: every arena; episode_length: the arenas
    whose episode just ended, for their final observation). obs: float32 [A*R, obs_dim]; M =
    model.motion_width features (4, or 3 without the cos for the grid sensor); the sensor part
    after column E+M is written by the ray or grid kernel.
    """
    a, r = wp.tid()
    if state.episode_step[a] < from_step:
        return
    table = model.encoding_table
    row = a * model.robot_type.shape[1] + r
    t = model.robot_type[a, r]
    width = table.shape[1]
    for j in range(width):
        obs[row, j] = table[t, j]
    heading = state.robot_heading[a, r]
    obs[row, width + 0] = state.robot_forward[a, r]
    obs[row, width + 1] = state.robot_turn[a, r]
    obs[row, width + 2] = wp.sin(heading)
    if model.motion_width > 3:
        obs[row, width + 3] = wp.cos(heading)
