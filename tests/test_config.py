"""ArenaConfig validation, the Table I presets, the observation layout and the type encodings
(Eq. 2-4 of the paper)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from warp_het.sim import presets
from warp_het.sim.config import ENCODINGS, MODES, TAG_TASK, ArenaConfig, type_name
from warp_het.sim.encoding import encode, encoding_table, type_component


# ---------------------------------------------------------------------------------------------
# Table I presets and derived sizes
# ---------------------------------------------------------------------------------------------
def test_table_i_presets():
    one, two, three = presets.one_type(), presets.two_type(), presets.three_type()
    assert (one.robots_per_type, one.tasks_per_label) == ((12,), (50,))
    assert (two.robots_per_type, two.tasks_per_label) == ((6, 6), (25, 25))
    assert (three.robots_per_type, three.tasks_per_label) == ((4, 4, 4), (20, 20, 20))
    for c in (one, two, three):
        assert c.robot_count == 12 and c.task_count in (50, 60)
    assert ArenaConfig() == three  # the paper's 3-type setup is the default
    assert presets.by_types(2, mode="col", encoding="ohe") == presets.two_type(mode="col", encoding="ohe")
    five = presets.by_types(5)
    assert five.robots_per_type == (4,) * 5 and five.tasks_per_label == (20,) * 5
    assert five.type_names == ("A", "B", "C", "D", "E")
    assert presets.by_types(30).type_count == 30  # nothing assumes N <= 3
    for bad in (0, -1, True, 2.0):
        with pytest.raises(ValueError, match="types must be a positive int"):
            presets.by_types(bad)


@pytest.mark.parametrize("n,rays", [(1, 16), (2, 16), (3, 16), (5, 7)])
def test_observation_layout(n, rays):
    c = presets.by_types(n, ray_count=rays)
    assert c.encoding_width == 1 + n + 3  # Eq. 2
    assert c.motion_width == 4
    assert c.tag_count == 4 + n and TAG_TASK == 4  # wall, obstacle, robot, engaged robot, tasks 1..N
    assert c.ray_width == c.tag_count + 2  # one-hot, no-hit flag, distance
    assert c.obs_dim == (n + 4) + 4 + rays * (n + 6)
    widths = {enc: c.replace(encoding=enc).obs_dim for enc in ENCODINGS}
    assert len(set(widths.values())) == 1  # same width for every encoding
    if (n, rays) == (3, 16):
        assert c.obs_dim == 155


def test_derived_slots_and_names():
    c = ArenaConfig(robots_per_type=(2, 1, 3), tasks_per_label=(1, 2, 0), mode="het")
    assert c.robot_types() == [0, 0, 1, 2, 2, 2]
    assert c.robot_names() == ["robot_A_0", "robot_A_1", "robot_B_0", "robot_C_0", "robot_C_1", "robot_C_2"]
    assert c.initial_task_labels() == [0, 1, 1]
    assert c.replace(mode="seq").initial_task_labels() == [0, 0, 0]
    assert c.replace(mode="col").initial_task_labels() == [0, 0, 0]
    assert [type_name(i) for i in (0, 25, 26, 40)] == ["A", "Z", "T26", "T40"]
    # Scalars broadcast to every type; col rewards default to 2, 4, 6 (Sec. III.C).
    assert c.robot_radius == (0.3, 0.3, 0.3) and c.robot_speed == (1.5, 1.5, 1.5)
    assert c.col_reward == (2.0, 4.0, 6.0)
    assert presets.by_types(5).col_reward == (2.0, 4.0, 6.0, 8.0, 10.0)
    assert (c.reward_right, c.reward_wrong, c.col_reward_wrong) == (2.0, -1.0, -0.1)
    d = c.to_dict()
    assert ArenaConfig(**d) == c
    with pytest.raises(dataclasses.FrozenInstanceError):
        c.mode = "seq"


# ---------------------------------------------------------------------------------------------
# Bad input: a ValueError naming the field and what is allowed
# ---------------------------------------------------------------------------------------------
BAD = [
    (dict(robots_per_type=()), r"robots_per_type must be a non-empty tuple of positive ints"),
    (dict(robots_per_type=(0,), tasks_per_label=(1,)), r"robots_per_type must hold positive ints, got \(0,\)"),
    (dict(robots_per_type=(4, 0, 4)), r"robots_per_type must hold positive ints"),
    (dict(robots_per_type=(4.0, 4, 4)), r"robots_per_type must hold positive ints"),
    (dict(robots_per_type=4), r"robots_per_type must be a non-empty tuple"),
    (dict(tasks_per_label=(20, 20)), r"tasks_per_label must have one entry per robot type \(3\)"),
    (dict(tasks_per_label=(0, 0, 0)), r"tasks_per_label must hold at least one task"),
    (dict(tasks_per_label=(-1, 5, 5)), r"tasks_per_label must hold non-negative ints"),
    (dict(mode="coop"), r"mode must be one of \('het', 'seq', 'col'\), got 'coop'"),
    (dict(encoding="onehot"), r"encoding must be one of \('none', 'ohe', 'ste', 'ohe_centered', 'ohe_scaled'\), got 'onehot'"),
    (dict(robot_radius=-0.3), r"robot_radius must be positive, got -0.3"),
    (dict(robot_radius=(0.3, 0.0, 0.3)), r"robot_radius must be positive"),
    (dict(robot_radius=(0.3, 0.3)), r"robot_radius must be a number or one entry per robot type \(3\)"),
    (dict(robot_radius="0.3"), r"robot_radius must hold numbers"),
    (dict(robot_speed=float("nan")), r"robot_speed must be positive"),
    (dict(robot_turn_rate=-90.0), r"robot_turn_rate must be positive"),
    (dict(task_radius=-0.4), r"task_radius must be a positive number, got -0.4"),
    (dict(task_radius=0.0), r"task_radius must be a positive number"),
    (dict(arena_size=True), r"arena_size must be a positive number, got True"),
    (dict(arena_size=2.0), r"arena_size 2.0 is too small .* must exceed 2 \* \(radius \+ spawn_margin\) = 2.6"),
    (dict(dt=0), r"dt must be a positive number"),
    (dict(ray_length=-1), r"ray_length must be a positive number"),
    (dict(ray_cast_radius=-0.1), r"ray_cast_radius must be a non-negative number"),
    (dict(ray_cast_radius=0.3), r"ray_cast_radius must be smaller than every robot_radius"),
    (dict(contact_tolerance=float("inf")), r"contact_tolerance must be a non-negative number"),
    (dict(spawn_margin="0.1"), r"spawn_margin must be a non-negative number"),
    (dict(spawn_margin=0.05), r"spawn_margin must be larger than contact_tolerance 0.05"),
    (dict(contact_tolerance=0.2), r"spawn_margin must be larger than contact_tolerance 0.2 .* got 0.1"),
    (dict(episode_length=0), r"episode_length must be a positive int, got 0"),
    (dict(episode_length=10.5), r"episode_length must be a positive int"),
    (dict(ray_count=0), r"ray_count must be a positive int"),
    (dict(obstacle_count=-1), r"obstacle_count must be a non-negative int, got -1"),
    (dict(obstacle_count=True), r"obstacle_count must be a non-negative int"),
    (dict(obstacle_radius_range=(1.2, 0.5)), r"obstacle_radius_range must satisfy 0 < low <= high"),
    (dict(obstacle_radius_range=(-0.5, 1.0)), r"obstacle_radius_range must satisfy 0 < low <= high"),
    (dict(obstacle_radius_range=(0.5, float("inf"))), r"obstacle_radius_range must satisfy 0 < low <= high"),
    (dict(obstacle_radius_range=0.5), r"obstacle_radius_range must be a \(low, high\) pair"),
    (dict(obstacle_radius_range=("a", 1.0)), r"obstacle_radius_range must be a \(low, high\) pair of numbers"),
    (dict(ray_fov_deg=0.0), r"ray_fov_deg must be a number in \(0, 360\]"),
    (dict(ray_fov_deg=400.0), r"ray_fov_deg must be a number in \(0, 360\]"),
    (dict(ray_fov_deg="360"), r"ray_fov_deg must be a number in \(0, 360\]"),
    (dict(reward_right=float("nan")), r"reward_right must be a finite number"),
    (dict(reward_wrong="-1"), r"reward_wrong must be a finite number"),
    (dict(col_reward_wrong=None), r"col_reward_wrong must be a finite number"),
    (dict(col_reward=(2.0, 4.0)), r"col_reward must be None or one finite number per robot type \(3\)"),
    (dict(col_reward=("a", "b", "c")), r"col_reward must be None or one finite number per robot type"),
    (dict(col_reward=(2.0, float("inf"), 6.0)), r"col_reward must be None or one finite number per robot type"),
    # More tasks than fit: the fill check names the counts and the limit.
    (dict(tasks_per_label=(200, 200, 200)), r"tasks_per_label \(200, 200, 200\).* do not fit: .* at most 35%"),
    (dict(robots_per_type=(40, 40, 40), arena_size=10.0, obstacle_count=0, tasks_per_label=(1, 1, 1)),
     r"robots_per_type \(40, 40, 40\).* do not fit"),
]


@pytest.mark.parametrize("kwargs,match", BAD, ids=[next(iter(k)) + f"-{i}" for i, (k, _) in enumerate(BAD)])
def test_bad_config_raises_value_error(kwargs, match):
    with pytest.raises(ValueError, match=match):
        ArenaConfig(**kwargs)


def test_replace_revalidates_and_rejects_unknown_fields():
    c = ArenaConfig()
    assert c.replace(mode="col").mode == "col"
    with pytest.raises(ValueError, match=r"unknown ArenaConfig field\(s\) \['speed'\]; allowed: \[.*'robot_speed'"):
        c.replace(speed=2.0)
    with pytest.raises(ValueError, match="mode must be one of"):
        c.replace(mode="solo")


def test_replace_to_another_type_count():
    three = ArenaConfig(robot_speed=2.0)
    two = three.replace(robots_per_type=(6, 6), tasks_per_label=(25, 25))
    assert two == presets.two_type(robot_speed=2.0)  # broadcast scalars and default col rewards follow N
    assert two.col_reward == (2.0, 4.0) and two.robot_radius == (0.3, 0.3)
    assert two.replace(robots_per_type=(4, 4, 4), tasks_per_label=(20, 20, 20)) == three
    custom = ArenaConfig(robot_speed=(1.0, 2.0, 3.0), col_reward=(1.0, 1.0, 1.0))
    with pytest.raises(ValueError, match=r"robot_speed must be a number or one entry per robot type \(2\)"):
        custom.replace(robots_per_type=(6, 6), tasks_per_label=(25, 25))
    with pytest.raises(ValueError, match=r"col_reward must be None or one finite number per robot type \(2\)"):
        custom.replace(robots_per_type=(6, 6), tasks_per_label=(25, 25), robot_speed=1.0)
    assert custom.replace(robots_per_type=(6, 6), tasks_per_label=(25, 25), robot_speed=1.0,
                          col_reward=None).col_reward == (2.0, 4.0)


def test_numbers_are_normalised():
    c = ArenaConfig(robots_per_type=[np.int64(2), 2], tasks_per_label=[3, np.int32(3)], arena_size=np.float32(12),
                    episode_length=np.int64(50), robot_radius=(0.25, 0.35), obstacle_radius_range=[0.5, 1])
    assert c.robots_per_type == (2, 2) and type(c.robots_per_type[0]) is int
    assert c.tasks_per_label == (3, 3)
    assert c.episode_length == 50 and type(c.episode_length) is int
    assert c.arena_size == 12.0 and type(c.arena_size) is float
    assert c.obstacle_radius_range == (0.5, 1.0)
    assert c.robot_radius == (0.25, 0.35)
    assert MODES == ("het", "seq", "col")


# ---------------------------------------------------------------------------------------------
# Encodings: Eq. 2-4
# ---------------------------------------------------------------------------------------------
def test_ste_matches_eq_4_for_three_types():
    assert encode("ste", 0, 3).tolist() == [0, +1, -1, -1, 0, 0, 0]  # (4a)
    assert encode("ste", 1, 3).tolist() == [0, -1, +1, -1, 0, 0, 0]  # (4b)
    assert encode("ste", 2, 3).tolist() == [0, -1, -1, +1, 0, 0, 0]  # (4c)


@pytest.mark.parametrize("n", [1, 2, 3, 5])
def test_encoding_tables(n):
    eye = np.eye(n)
    pad = lambda t: np.concatenate([np.zeros((n, 1)), t, np.zeros((n, 3))], axis=1)  # noqa: E731
    expected = {"ste": pad(2 * eye - 1), "ohe": pad(eye), "none": pad(np.zeros((n, n))),
                "ohe_centered": pad(eye - 1.0 / n), "ohe_scaled": pad(2 * eye)}
    assert set(expected) == set(ENCODINGS)
    for kind, table in expected.items():
        got = encoding_table(kind, n)
        assert got.dtype == np.float32 and got.shape == (n, 1 + n + 3)
        np.testing.assert_allclose(got, table, rtol=0, atol=1e-7)
        for i in range(n):
            np.testing.assert_array_equal(type_component(kind, i, n), got[i, 1:1 + n])
    ste = encoding_table("ste", n)
    # STE is dense: every entry of the type block is +-1, one +1 per row.
    assert set(np.unique(ste[:, 1:1 + n]).tolist()) <= {-1.0, 1.0}
    assert (ste[:, 1:1 + n].sum(axis=1) == 2 - n).all()
    if n == 1:
        assert ste.tolist() == [[0, 1, 0, 0, 0]]
    if n == 2:
        assert ste.tolist() == [[0, 1, -1, 0, 0, 0], [0, -1, 1, 0, 0, 0]]


def test_encoding_bad_input():
    with pytest.raises(ValueError, match=r"encoding must be one of \('none', 'ohe', 'ste', 'ohe_centered', 'ohe_scaled'\), got 'signed'"):
        encode("signed", 0, 3)
    with pytest.raises(ValueError, match=r"type_index must be in \[0, 3\), got 3"):
        encode("ste", 3, 3)
    with pytest.raises(ValueError, match=r"type_index must be in \[0, 3\), got -1"):
        type_component("ohe", -1, 3)


def test_the_ray_tags_are_one_table():
    """The ray kernel's tags (kernels/rays.py, which imports only warp) are `sim.config`'s, which the
    observation layout and the renderer read."""
    from kernels import rays
    from warp_het.sim import config, render

    for name in ("TAG_WALL", "TAG_OBSTACLE", "TAG_ROBOT", "TAG_ROBOT_ENGAGED", "TAG_TASK"):
        assert getattr(rays, name) == getattr(config, name) == getattr(render, name), name
    assert config.TAG_NAMES == ("wall", "obstacle", "robot", "robot_engaged")
    assert len(config.TAG_NAMES) == config.TAG_TASK


def test_one_probe_of_the_cpu():
    """The matmul dtype's and the grid layer's probes are `cpus.torch_cpu_supports`; the C++ layer's
    cache key reads `cpus.cpu_signature`."""
    from warp_het import cpus
    from warp_het.rl import grid_input, grid_sparse, policy

    assert policy.bfloat16_matmul_is_fast() == cpus.torch_cpu_supports("amx_tile", "avx512_bf16")
    assert grid_input.amx_tiles() == cpus.torch_cpu_supports("amx_tile")
    assert cpus.torch_cpu_supports("no_such_feature") is False
    assert grid_sparse.cpu_signature is cpus.cpu_signature and cpus.cpu_signature()
    if "model name" in cpus._cpuinfo_first_core():
        assert cpus.cpu_signature().startswith("model name: ")
