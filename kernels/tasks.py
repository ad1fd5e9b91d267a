"""Tasks: contact-onset interactions, the het / seq / col stage logic, rewards and counters.

A robot interacts with a task when it starts touching it (gap <= tolerance after a step while
it was not touching before), so pressing against a task is one interaction. Rewards follow
Section III.C; every metric counter is accumulated here, in the arena's own thread.
"""

import warp as wp

from .spawn import find_free_spot
from .structs import ArenaMetrics, ArenaModel, ArenaState

wp.set_module_options({"enable_backward": False, "optimization_level": 3})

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
    model: ArenaModel,
    state: ArenaState,
    metrics: ArenaMetrics,
    reward: wp.array(dtype=float),
):
    """Pays and releases every robot engaged at task `slot - 1`; counts their waiting steps."""
    robot_n = model.robot_type.shape[1]
    for j in range(robot_n):
        if state.robot_engaged[a, j] == slot:
            t = model.robot_type[a, j]
            reward[a * robot_n + j] = reward[a * robot_n + j] + model.col_reward[t]
            metrics.wait_sum[a, t] = metrics.wait_sum[a, t] + wp.float64(episode_step - state.robot_engaged_since[a, j])
            metrics.wait_count[a, t] = metrics.wait_count[a, t] + 1
            state.robot_engaged[a, j] = 0


@wp.kernel
def update_tasks(
    model: ArenaModel,
    state: ArenaState,
    metrics: ArenaMetrics,
    reward: wp.array(dtype=float),
    reward_sum: wp.array(dtype=float),
):
    """One physics step of task logic for arena a, robots in slot order.

    state.episode_step[a] is the index of this step in arena a's episode (stage starts and
    delays count in it); the kernel advances it by one. Reads the robots' positions after
    collisions; updates the tasks, engagements (state.robot_engaged [A, R] holds 1 + the index of
    the task a robot is held at, 0 when free), contacts and every counter of `metrics`; respawns
    completed tasks. reward [A*R] (row a*R + r) receives this step's reward per robot.
    reward_sum [A*R]: with model.decision_period k > 1 the decision's reward, the sum of its k
    physics steps' rewards: set to this step's reward at a decision's first physics step
    (episode_step a multiple of k: episodes start and end on decisions), else added to; with
    k = 1 untouched (the caller passes reward itself: the step is the decision).
    """
    a = wp.tid()
    episode_step = state.episode_step[a]
    mode = model.mode
    robot_type = model.robot_type
    robot_radius = model.robot_radius
    task_radius = model.task_radius
    robot_pos = state.robot_pos
    task_pos = state.task_pos
    task_label = state.task_label
    task_stage_start = state.task_stage_start
    robot_engaged = state.robot_engaged
    robot_contact = state.robot_contact
    robot_n = robot_pos.shape[1]
    task_n = task_pos.shape[1]
    last_label = model.col_reward.shape[0] - 1
    for r in range(robot_n):
        reward[a * robot_n + r] = 0.0
    for r in range(robot_n):
        t = robot_type[a, r]
        p = robot_pos[a, r]
        reach = robot_radius[a, r] + model.contact_tolerance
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
                        reward[a * robot_n + r] = reward[a * robot_n + r] + model.col_reward_wrong
                    else:
                        reward[a * robot_n + r] = reward[a * robot_n + r] + model.reward_wrong
                    metrics.wrong[a, label] = metrics.wrong[a, label] + 1
                else:
                    metrics.right[a, label] = metrics.right[a, label] + 1
                    metrics.delay_sum[a, label] = metrics.delay_sum[a, label] + wp.float64(
                        episode_step - task_stage_start[a, k])
                    metrics.delay_count[a, label] = metrics.delay_count[a, label] + 1
                    task_stage_start[a, k] = episode_step
                    if mode == MODE_COL:
                        robot_engaged[a, r] = k + 1
                        state.robot_engaged_since[a, r] = episode_step
                        free = False
                        if label == last_label:
                            finish_col_task(a, k + 1, episode_step, model, state, metrics, reward)
                            metrics.full_completions[a] = metrics.full_completions[a] + 1
                            task_label[a, k] = TASK_GONE
                        else:
                            task_label[a, k] = label + 1
                    else:
                        reward[a * robot_n + r] = reward[a * robot_n + r] + model.reward_right
                        if mode == MODE_HET or label == last_label:
                            metrics.full_completions[a] = metrics.full_completions[a] + 1
                            task_label[a, k] = TASK_GONE
                        else:
                            task_label[a, k] = label + 1
    obstacle_n = state.obstacle_pos.shape[1]
    for k in range(task_n):
        if task_label[a, k] == TASK_GONE:
            task_pos[a, k] = find_free_spot(task_radius[a, k], a, model, state, metrics, obstacle_n, task_n, k,
                                            robot_n)
            task_label[a, k] = model.initial_task_label[k]
            task_stage_start[a, k] = episode_step
            for r in range(robot_n):
                robot_contact[a, r, k] = wp.uint8(0)
    total = float(0.0)
    for r in range(robot_n):
        total = total + reward[a * robot_n + r]
    metrics.cum_reward[a] = metrics.cum_reward[a] + wp.float64(total)
    metrics.steps[a] = metrics.steps[a] + 1
    state.episode_step[a] = episode_step + 1
    if model.decision_period > 1:
        if episode_step % model.decision_period == 0:
            for r in range(robot_n):
                reward_sum[a * robot_n + r] = reward[a * robot_n + r]
        else:
            for r in range(robot_n):
                reward_sum[a * robot_n + r] = reward_sum[a * robot_n + r] + reward[a * robot_n + r]
