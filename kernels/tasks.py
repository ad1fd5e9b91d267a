"""Tasks: contact-onset interactions, the het / seq / col stage logic, rewards and counters.

A robot interacts with a task when it starts touching it (gap <= tolerance after a step while
it was not touching before), so pressing against a task is one interaction. Rewards follow
Section III.C; every metric counter is accumulated here, in the arena's own thread.
"""

import warp as wp

wp.set_module_options({"enable_backward": False, "optimization_level": 3})

from .spawn import find_free_spot

MODE_HET = wp.constant(0)
MODE_SEQ = wp.constant(1)
MODE_COL = wp.constant(2)

# task_label value of a task completed during this step, respawned at the end of it.
TASK_GONE = wp.constant(-1)


@wp.func
def finish_col_task(
    a: int,
    slot: int,
    episode_step: int,
    robot_type: wp.array2d(dtype=wp.int32),
    col_reward: wp.array(dtype=float),
    robot_engaged: wp.array2d(dtype=wp.int32),
    robot_engaged_since: wp.array2d(dtype=wp.int32),
    reward: wp.array(dtype=float),
    m_wait_sum: wp.array2d(dtype=wp.float64),
    m_wait_count: wp.array2d(dtype=wp.int32),
):
    """Pays and releases every robot engaged at task `slot - 1`; counts their waiting steps."""
    robot_n = robot_type.shape[1]
    for j in range(robot_n):
        if robot_engaged[a, j] == slot:
            t = robot_type[a, j]
            reward[a * robot_n + j] = reward[a * robot_n + j] + col_reward[t]
            m_wait_sum[a, t] = m_wait_sum[a, t] + wp.float64(episode_step - robot_engaged_since[a, j])
            m_wait_count[a, t] = m_wait_count[a, t] + 1
            robot_engaged[a, j] = 0


@wp.kernel
def update_tasks(
    mode: int,
    reward_right: float,
    reward_wrong: float,
    col_reward: wp.array(dtype=float),
    col_reward_wrong: float,
    contact_tolerance: float,
    margin: float,
    bounds: wp.vec4,
    episode_step: int,
    initial_task_label: wp.array(dtype=wp.int32),
    robot_type: wp.array2d(dtype=wp.int32),
    robot_pos: wp.array2d(dtype=wp.vec2),
    robot_radius: wp.array2d(dtype=float),
    obstacle_pos: wp.array2d(dtype=wp.vec2),
    obstacle_radius: wp.array2d(dtype=float),
    task_radius: wp.array2d(dtype=float),
    arena_rng: wp.array(dtype=wp.uint32),
    task_pos: wp.array2d(dtype=wp.vec2),
    task_label: wp.array2d(dtype=wp.int32),
    task_stage_start: wp.array2d(dtype=wp.int32),
    robot_engaged: wp.array2d(dtype=wp.int32),
    robot_engaged_since: wp.array2d(dtype=wp.int32),
    robot_contact: wp.array3d(dtype=wp.uint8),
    reward: wp.array(dtype=float),
    m_reward: wp.array(dtype=wp.float64),
    m_right: wp.array2d(dtype=wp.int32),
    m_wrong: wp.array2d(dtype=wp.int32),
    m_full: wp.array(dtype=wp.int32),
    m_delay_sum: wp.array2d(dtype=wp.float64),
    m_delay_count: wp.array2d(dtype=wp.int32),
    m_wait_sum: wp.array2d(dtype=wp.float64),
    m_wait_count: wp.array2d(dtype=wp.int32),
    m_steps: wp.array(dtype=wp.int32),
    spawn_failures: wp.array(dtype=wp.int32),
):
    """One step of task logic for arena a, robots in slot order.

    robot_engaged [A, R] holds 1 + the task index a robot is held at (0: free). reward [A*R] is
    this step's reward per robot. episode_step is the index of this step in the episode.
    """
    a = wp.tid()
    robot_n = robot_pos.shape[1]
    task_n = task_pos.shape[1]
    last_label = col_reward.shape[0] - 1
    for r in range(robot_n):
        reward[a * robot_n + r] = 0.0
    for r in range(robot_n):
        t = robot_type[a, r]
        p = robot_pos[a, r]
        reach = robot_radius[a, r] + contact_tolerance
        free = robot_engaged[a, r] == 0
        for k in range(task_n):
            label = task_label[a, k]
            lim = reach + task_radius[a, k]
            touching = wp.length_sq(p - task_pos[a, k]) <= lim * lim
            if label == TASK_GONE:
                touching = False
            was = robot_contact[a, r, k]
            robot_contact[a, r, k] = wp.uint8(0)
            if touching:
                robot_contact[a, r, k] = wp.uint8(1)
            if touching and was == wp.uint8(0) and free:
                if label != t:
                    if mode == MODE_COL:
                        reward[a * robot_n + r] = reward[a * robot_n + r] + col_reward_wrong
                    else:
                        reward[a * robot_n + r] = reward[a * robot_n + r] + reward_wrong
                    m_wrong[a, label] = m_wrong[a, label] + 1
                else:
                    m_right[a, label] = m_right[a, label] + 1
                    m_delay_sum[a, label] = m_delay_sum[a, label] + wp.float64(episode_step - task_stage_start[a, k])
                    m_delay_count[a, label] = m_delay_count[a, label] + 1
                    task_stage_start[a, k] = episode_step
                    if mode == MODE_COL:
                        robot_engaged[a, r] = k + 1
                        robot_engaged_since[a, r] = episode_step
                        free = False
                        if label == last_label:
                            finish_col_task(a, k + 1, episode_step, robot_type, col_reward, robot_engaged,
                                            robot_engaged_since, reward, m_wait_sum, m_wait_count)
                            m_full[a] = m_full[a] + 1
                            task_label[a, k] = TASK_GONE
                        else:
                            task_label[a, k] = label + 1
                    else:
                        reward[a * robot_n + r] = reward[a * robot_n + r] + reward_right
                        if mode == MODE_HET or label == last_label:
                            m_full[a] = m_full[a] + 1
                            task_label[a, k] = TASK_GONE
                        else:
                            task_label[a, k] = label + 1
    for k in range(task_n):
        if task_label[a, k] == TASK_GONE:
            task_pos[a, k] = find_free_spot(task_radius[a, k], margin, bounds, a, arena_rng, obstacle_pos,
                                            obstacle_radius, obstacle_pos.shape[1], task_pos, task_radius,
                                            task_n, k, robot_pos, robot_radius, robot_n, spawn_failures)
            task_label[a, k] = initial_task_label[k]
            task_stage_start[a, k] = episode_step
            for r in range(robot_n):
                robot_contact[a, r, k] = wp.uint8(0)
    total = float(0.0)
    for r in range(robot_n):
        total = total + reward[a * robot_n + r]
    m_reward[a] = m_reward[a] + wp.float64(total)
    m_steps[a] = m_steps[a] + 1
