"""Motion: differential drive with three discrete actions, and the robot's own-motion features.

Actions: 0 forward (speed * dt along the heading), 1 turn left, 2 turn right (turn_rate * dt).
Engaged robots (held at a collaborative task) ignore their actions. The forward move computed
here is only a request: the collision kernel decides where the robot ends up.
"""

import warp as wp

wp.set_module_options({"enable_backward": False, "optimization_level": 3})

ACTION_FORWARD = wp.constant(0)
ACTION_LEFT = wp.constant(1)
ACTION_RIGHT = wp.constant(2)


@wp.func
def wrap_angle(x: float) -> float:
    """x wrapped into [-pi, pi)."""
    return x - 2.0 * wp.pi * wp.floor((x + wp.pi) / (2.0 * wp.pi))


@wp.kernel
def apply_actions(
    actions: wp.array(dtype=wp.int32),
    robot_type: wp.array2d(dtype=wp.int32),
    robot_engaged: wp.array2d(dtype=wp.int32),
    type_speed: wp.array(dtype=float),
    type_turn_rate: wp.array(dtype=float),
    dt: float,
    robot_heading: wp.array2d(dtype=float),
    robot_move: wp.array2d(dtype=wp.vec2),
    robot_turn: wp.array2d(dtype=float),
):
    """actions [A*R] (row a*R + r); heading [rad] updated in place; move [m] requested; turn in {-1, 0, 1}."""
    a, r = wp.tid()
    robot_n = robot_type.shape[1]
    action = actions[a * robot_n + r]
    t = robot_type[a, r]
    heading = robot_heading[a, r]
    move = wp.vec2(0.0, 0.0)
    turn = float(0.0)
    if robot_engaged[a, r] == 0:
        if action == ACTION_FORWARD:
            step = type_speed[t] * dt
            move = wp.vec2(step * wp.cos(heading), step * wp.sin(heading))
        elif action == ACTION_LEFT:
            turn = 1.0
        elif action == ACTION_RIGHT:
            turn = -1.0
    robot_heading[a, r] = wrap_angle(heading + turn * type_turn_rate[t] * dt)
    robot_move[a, r] = move
    robot_turn[a, r] = turn


@wp.kernel
def write_self_obs(
    robot_type: wp.array2d(dtype=wp.int32),
    robot_heading: wp.array2d(dtype=float),
    robot_forward: wp.array2d(dtype=float),
    robot_turn: wp.array2d(dtype=float),
    encoding_table: wp.array2d(dtype=float),
    obs: wp.array2d(dtype=float),
):
    """obs[a*R + r, :E+4] = [type encoding (E), forward velocity / max, turn, sin, cos of heading]."""
    a, r = wp.tid()
    row = a * robot_type.shape[1] + r
    t = robot_type[a, r]
    width = encoding_table.shape[1]
    for j in range(width):
        obs[row, j] = encoding_table[t, j]
    heading = robot_heading[a, r]
    obs[row, width + 0] = robot_forward[a, r]
    obs[row, width + 1] = robot_turn[a, r]
    obs[row, width + 2] = wp.sin(heading)
    obs[row, width + 3] = wp.cos(heading)
