"""PettingZoo ParallelEnv and gymnasium VectorEnv over ArenaBatch."""

from __future__ import annotations

import warnings

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_space_limit, data_equivalence
from gymnasium.vector import AutoresetMode
from pettingzoo.test import api_test, parallel_api_test, parallel_seed_test
from pettingzoo.utils.conversions import parallel_to_aec

from warp_het.sim import presets
from warp_het.sim.arena import ArenaBatch
from warp_het.envs import (
    ENV_ID,
    HetArenaParallelEnv,
    HetArenaVectorEnv,
    make_vector_env,
    observation_bounds,
)

NAME_WARNING = "We recommend agents to be named"  # robot_A_0 does not match PettingZoo's [a-z]+_[0-9]+


def small(types: int = 2, mode: str = "het", encoding: str = "ste", episode_length: int = 20, **kw):
    return presets.by_types(types, mode=mode, encoding=encoding).replace(
        robots_per_type=(2,) * types, tasks_per_label=(4,) * types, obstacle_count=3,
        arena_size=10.0 if types <= 3 else 14.0,
        episode_length=episode_length, **kw)


def unexpected(records):
    return [str(w.message) for w in records if NAME_WARNING not in str(w.message)]


def random_actions(env, rng):
    return {agent: int(rng.integers(3)) for agent in env.agents}


# PettingZoo ---------------------------------------------------------------------------------
@pytest.mark.parametrize("mode,sensor", [("het", "rays"), ("col", "rays"), ("col", "grid")])
def test_parallel_api(mode, sensor):
    env = HetArenaParallelEnv(small(mode=mode, sensor=sensor), seed=1)
    with warnings.catch_warnings(record=True) as records:
        warnings.simplefilter("always")
        parallel_api_test(env, num_cycles=60)
    assert unexpected(records) == []


@pytest.mark.parametrize("types", [1, 3])
def test_aec_api(types):
    env = parallel_to_aec(HetArenaParallelEnv(small(types), seed=2, render_mode="rgb_array"))
    with warnings.catch_warnings(record=True) as records:
        warnings.simplefilter("always")
        api_test(env, num_cycles=30)
    assert unexpected(records) == []


def test_parallel_seed_test():
    parallel_seed_test(lambda: HetArenaParallelEnv(small(3, mode="seq")), num_cycles=25)


def test_agents_spaces_and_metadata():
    cfg = small(3)
    env = HetArenaParallelEnv(cfg)
    assert env.possible_agents == cfg.robot_names() == [
        "robot_A_0", "robot_A_1", "robot_B_0", "robot_B_1", "robot_C_0", "robot_C_1"]
    assert env.agents == []
    assert env.metadata["name"] == "warp_het_arena_v0" and env.metadata["is_parallelizable"]
    assert env.metadata["render_modes"] == ["rgb_array"] and env.metadata["render_fps"] == 10
    for agent in env.possible_agents:
        box, act = env.observation_space(agent), env.action_space(agent)
        assert isinstance(box, gymnasium.spaces.Box) and box.dtype == np.float32 and box.shape == (cfg.obs_dim,)
        assert act == gymnasium.spaces.Discrete(3)
        assert box is env.observation_space(agent) and act is env.action_space(agent)
    assert env.action_space("robot_A_0") is not env.action_space("robot_A_1")  # seeded independently
    with pytest.raises(KeyError, match="unknown agent"):
        env.observation_space("robot_Z_9")
    obs, infos = env.reset(seed=0)
    assert set(obs) == set(infos) == set(env.agents) == set(env.possible_agents)
    assert infos["robot_B_1"] == {"type": "B", "type_index": 1}


def test_observation_bounds_layout():
    for types in (1, 2, 3, 5):
        cfg = small(types)
        low, high = observation_bounds(cfg)
        E = cfg.encoding_width
        assert low.shape == high.shape == (cfg.obs_dim,) and low.dtype == np.float32
        assert np.all(low[:E] == -1) and np.all(high[:E] == 1)
        assert (low[E], high[E]) == (0, 1)  # the achieved forward fraction, clamped by the collision kernel
        assert np.all(low[E + 1:E + 4] == -1) and np.all(high[E + 1:E + 4] == 1)
        assert np.all(low[E + 4:] == 0) and np.all(high[E + 4:] == 1)
        assert np.all(low < high)
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            check_space_limit(HetArenaVectorEnv(cfg).single_observation_space, "observation")


@pytest.mark.parametrize("encoding", ["none", "ohe", "ste"])
def test_rollout_observations_stay_in_the_space(encoding):
    cfg = small(3, mode="col", encoding=encoding, episode_length=60, ray_count=8)
    env = HetArenaVectorEnv(cfg, arena_count=6, seed=4)
    obs, _ = env.reset()
    assert env.observation_space.contains(obs)
    rng = np.random.default_rng(0)
    for _ in range(120):
        obs, _, _, _, infos = env.step(rng.choice(3, size=env.num_envs, p=[0.7, 0.15, 0.15]))
        assert env.observation_space.contains(obs)
        if "final_obs" in infos:
            assert env.observation_space.contains(np.stack(infos["final_obs"]))


def rollout(env, seed, steps, action_seed=0):
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(action_seed)
    out = [obs]
    for _ in range(steps):
        step = env.step(random_actions(env, rng))
        out.append(step)
    return out


def test_seeding_determinism():
    cfg = small(2)
    a, b = HetArenaParallelEnv(cfg, seed=7), HetArenaParallelEnv(cfg, seed=9)
    # reset(seed=s) reseeds even after stepping and whatever the constructor seed was.
    a.reset()
    a.step(random_actions(a, np.random.default_rng(1)))
    assert data_equivalence(rollout(a, 3, 10), rollout(b, 3, 10))
    assert data_equivalence(rollout(a, 3, 10), rollout(a, 3, 10))
    first_3, _ = a.reset(seed=3)
    first_4, _ = a.reset(seed=4)
    assert not data_equivalence(first_3, first_4)
    # reset() without a seed continues the stream: a new episode, not a replay.
    again, _ = a.reset()
    assert not data_equivalence(again, first_4)
    # the constructor seed is used by the first reset()
    c, d = HetArenaParallelEnv(cfg, seed=11), HetArenaParallelEnv(cfg, seed=11)
    assert data_equivalence(c.reset()[0], d.reset(seed=11)[0])


def test_truncation_and_final_observation():
    cfg = small(2, episode_length=20)
    env = HetArenaParallelEnv(cfg, seed=5)
    ref = ArenaBatch(cfg, 1, seed=5)
    obs, _ = env.reset()
    ref_obs = ref.reset()
    assert np.array_equal(np.stack([obs[a] for a in env.possible_agents]), ref_obs)
    rng = np.random.default_rng(3)
    for t in range(1, 21):
        actions = random_actions(env, rng)
        obs, rewards, terms, truncs, infos = env.step(actions)
        ref_obs, ref_rew, _, ref_trunc, ref_info = ref.step(np.array([actions[a] for a in env.possible_agents]))
        expected = ref_info["final_obs"] if t == 20 else ref_obs
        next_first = ref_obs.copy()
        assert np.array_equal(np.stack([obs[a] for a in env.possible_agents]), expected)
        assert [rewards[a] for a in env.possible_agents] == [float(r) for r in ref_rew]
        assert all(isinstance(r, float) for r in rewards.values())
        assert not any(terms.values())
        assert all(truncs.values()) == (t == 20) and any(truncs.values()) == (t == 20)
        assert set(obs) == set(rewards) == set(terms) == set(truncs) == set(infos) == set(env.possible_agents)
        assert env.agents == ([] if t == 20 else env.possible_agents)
    # the last observation is the end of the episode, not the auto-reset start of the next one
    assert not np.array_equal(np.stack([obs[a] for a in env.possible_agents]), next_first)
    with pytest.raises(RuntimeError, match="reset"):
        env.step({a: 0 for a in env.possible_agents})
    obs, _ = env.reset()
    assert env.agents == env.possible_agents
    assert env.metrics()["steps"].tolist() == [20]


def test_observations_are_copies():
    env = HetArenaParallelEnv(small(2), seed=0)
    obs, _ = env.reset()
    kept = {a: o.copy() for a, o in obs.items()}
    env.step({a: 1 for a in env.agents})
    assert data_equivalence(obs, kept)


def test_step_rejects_bad_actions():
    env = HetArenaParallelEnv(small(2), seed=0)
    with pytest.raises(RuntimeError, match="reset"):
        env.step({})
    env.reset()
    full = {a: 0 for a in env.agents}
    with pytest.raises(ValueError, match="missing"):
        env.step({a: 0 for a in env.agents[1:]})
    with pytest.raises(ValueError, match="unknown"):
        env.step({**full, "robot_Q_0": 0})
    with pytest.raises(ValueError, match="robot_A_0"):
        env.step({**full, "robot_A_0": 3})
    with pytest.raises(ValueError, match="robot_A_0"):
        env.step({**full, "robot_A_0": 0.5})
    env.step({**full, "robot_A_0": np.int64(2)})
    with pytest.raises(ValueError, match="seed"):
        env.reset(seed=-1)
    with pytest.raises(ValueError, match="render_mode"):
        HetArenaParallelEnv(small(2), render_mode="human")
    with pytest.raises(ValueError, match="config"):
        HetArenaParallelEnv({"robots_per_type": (2, 2)})


def test_parallel_render_and_close():
    env = HetArenaParallelEnv(small(3), seed=0, render_mode="rgb_array")
    env.reset()
    frame = env.render()
    assert frame.shape == (480, 480, 3) and frame.dtype == np.uint8
    quiet = HetArenaParallelEnv(small(2), seed=0)
    quiet.reset()
    with pytest.warns(UserWarning, match="render_mode"):
        assert quiet.render() is None
    env.close()
    with pytest.raises(RuntimeError, match="closed"):
        env.reset()


def test_default_config_is_the_paper_three_type_setup():
    env = HetArenaParallelEnv()
    assert len(env.possible_agents) == 12 and env.config == presets.three_type()


# gymnasium vector ---------------------------------------------------------------------------
@pytest.mark.parametrize("sensor", ["rays", "grid"])
def test_vector_shapes_dtypes_and_spaces(sensor):
    cfg = small(2, episode_length=30, sensor=sensor)
    assert cfg.obs_dim == (6 + 4 + 16 * 8 if sensor == "rays" else 6 + 3 + 40 * 40 * 5)  # 2 types
    env = HetArenaVectorEnv(cfg, arena_count=3, seed=1)
    n = 3 * cfg.robot_count
    assert env.num_envs == n
    assert env.single_action_space == gymnasium.spaces.Discrete(3)
    assert env.action_space == gymnasium.spaces.MultiDiscrete([3] * n)
    assert env.single_observation_space.shape == (cfg.obs_dim,)
    assert env.observation_space.shape == (n, cfg.obs_dim) and env.observation_space.dtype == np.float32
    assert env.metadata["autoreset_mode"] == AutoresetMode.SAME_STEP
    obs, infos = env.reset(seed=2)
    assert obs.shape == (n, cfg.obs_dim) and obs.dtype == np.float32 and obs in env.observation_space
    assert infos["robot_type"].tolist() == [0, 0, 1, 1] * 3 and infos["_robot_type"].all()
    assert infos["arena"].tolist() == [0] * 4 + [1] * 4 + [2] * 4
    env.action_space.seed(0)
    obs, rew, term, trunc, infos = env.step(env.action_space.sample())
    assert obs.shape == (n, cfg.obs_dim) and obs.dtype == np.float32 and obs in env.observation_space
    assert rew.shape == (n,) and rew.dtype == np.float64
    assert term.shape == trunc.shape == (n,) and term.dtype == trunc.dtype == np.bool_
    assert infos == {}
    env.step(np.zeros(n, np.int32))
    env.step([1] * n)
    metrics = env.metrics()
    assert metrics["steps"].tolist() == [3, 3, 3] and metrics["right"].shape == (3, 2)


def test_vector_same_step_autoreset():
    cfg = small(2, episode_length=10)
    env = HetArenaVectorEnv(cfg, arena_count=2, seed=3)
    ref = ArenaBatch(cfg, 2, seed=3)
    obs, _ = env.reset()
    assert np.array_equal(obs, ref.reset())
    rng = np.random.default_rng(0)
    for t in range(1, 16):
        actions = rng.integers(0, 3, env.num_envs)
        obs, rew, term, trunc, infos = env.step(actions)
        ref_obs, ref_rew, _, _, ref_info = ref.step(actions)
        assert np.array_equal(obs, ref_obs) and np.array_equal(rew, ref_rew)
        assert not term.any()
        if t == 10:
            assert trunc.all()
            assert set(infos) == {"final_obs", "_final_obs", "final_info", "_final_info"}
            assert infos["final_obs"].dtype == object and infos["final_obs"].shape == (env.num_envs,)
            assert infos["_final_obs"].all() and infos["_final_info"].all()
            assert np.array_equal(np.stack(infos["final_obs"]), ref_info["final_obs"])
            assert not np.array_equal(np.stack(infos["final_obs"]), obs)  # obs is the next episode's first
            assert all(o in env.single_observation_space for o in infos["final_obs"])
        else:
            assert not trunc.any() and "final_obs" not in infos


def test_vector_returned_data_not_reused_unless_copy_false():
    cfg = small(2)
    env = HetArenaVectorEnv(cfg, arena_count=2, seed=0)
    obs0, _ = env.reset()
    obs1, rew1, _, trunc1, _ = env.step(np.zeros(env.num_envs, int))
    kept = (obs0.copy(), obs1.copy(), rew1.copy(), trunc1.copy())
    env.step(np.ones(env.num_envs, int))
    assert data_equivalence((obs0, obs1, rew1, trunc1), kept)
    fast = HetArenaVectorEnv(cfg, arena_count=2, seed=0, copy=False)
    view, _ = fast.reset()
    view_obs, *_ = fast.step(np.zeros(fast.num_envs, int))
    assert np.array_equal(view_obs, obs1)
    assert np.shares_memory(view, view_obs)  # the batch's reused buffer, no copy


def test_vector_matches_parallel_env_arena_zero():
    cfg = small(3, mode="seq")
    vec = HetArenaVectorEnv(cfg, arena_count=3, seed=8)
    par = HetArenaParallelEnv(cfg, seed=8)
    vobs, _ = vec.reset()
    pobs, _ = par.reset()
    R = cfg.robot_count
    assert np.array_equal(vobs[:R], np.stack([pobs[a] for a in par.possible_agents]))
    rng = np.random.default_rng(1)
    for _ in range(12):
        actions = rng.integers(0, 3, vec.num_envs)
        vobs, vrew, *_ = vec.step(actions)
        pobs, prew, *_ = par.step({a: int(actions[i]) for i, a in enumerate(par.possible_agents)})
        assert np.array_equal(vobs[:R], np.stack([pobs[a] for a in par.possible_agents]))
        assert np.array_equal(vrew[:R], [prew[a] for a in par.possible_agents])


def test_vector_seeding():
    cfg = small(2)
    a, b = HetArenaVectorEnv(cfg, arena_count=2, seed=0), HetArenaVectorEnv(cfg, arena_count=2, seed=1)

    def run(env, seed):
        out = [env.reset(seed=seed)[0]]
        for i in range(5):
            out.append(env.step(np.full(env.num_envs, i % 3))[:4])
        return out

    assert data_equivalence(run(a, 5), run(b, 5))
    assert not data_equivalence(run(a, 5)[0], run(a, 6)[0])
    assert a.np_random_seed == 6


def test_record_episode_statistics_with_same_step_autoreset():
    from gymnasium.wrappers.vector import RecordEpisodeStatistics

    env = RecordEpisodeStatistics(HetArenaVectorEnv(small(2, episode_length=12), arena_count=2, seed=0))
    env.reset(seed=0)
    returns = np.zeros(env.num_envs)
    for t in range(12):
        _, rew, _, _, infos = env.step(env.action_space.sample())
        returns += rew
    assert infos["_episode"].all() and (infos["episode"]["l"] == 12).all()
    assert np.allclose(infos["episode"]["r"], returns)


def test_vector_errors_and_render():
    cfg = small(2)
    env = HetArenaVectorEnv(cfg, arena_count=2, seed=0, render_mode="rgb_array")
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(env.num_envs, int))
    env.reset()
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros(3, int))
    with pytest.raises(ValueError):
        env.step(np.full(env.num_envs, 3))
    with pytest.raises(ValueError, match="one int"):
        env.reset(seed=[1, 2])
    frame = env.render()
    assert frame.shape == (480, 480, 3) and frame.dtype == np.uint8
    with pytest.raises(ValueError, match="arena_count"):
        HetArenaVectorEnv(cfg, arena_count=0)
    with pytest.raises(ValueError, match="render_arena"):
        HetArenaVectorEnv(cfg, arena_count=2, render_arena=2)
    quiet = HetArenaVectorEnv(cfg)
    with pytest.warns(UserWarning, match="render_mode"):
        assert quiet.render() is None
    env.close()
    assert env.closed
    with pytest.raises(RuntimeError, match="closed"):
        env.reset()


def test_make_vec_registration():
    spec = gymnasium.spec(ENV_ID)
    assert spec.vector_entry_point == "warp_het.envs:make_vector_env"
    env = gymnasium.make_vec(ENV_ID, num_envs=8, vectorization_mode="vector_entry_point", types=2,
                             robots_per_type=(2, 2), tasks_per_label=(3, 3), obstacle_count=2,
                             arena_size=10.0, max_episode_steps=15)
    assert isinstance(env.unwrapped, HetArenaVectorEnv)
    assert env.num_envs == 8 and env.unwrapped.arena_count == 2 and env.unwrapped.config.episode_length == 15
    assert env.spec.id == ENV_ID
    obs, _ = env.reset(seed=0)
    assert obs.shape == (8, env.unwrapped.config.obs_dim)
    # module-prefixed id imports warp_het.envs itself; arena_count instead of num_envs
    other = gymnasium.make_vec(f"warp_het.envs:{ENV_ID}", arena_count=3, mode="col", encoding="ohe")
    assert other.num_envs == 36 and other.unwrapped.config.mode == "col"
    with pytest.raises(ValueError, match="multiple of the 12 robots"):
        gymnasium.make_vec(ENV_ID, num_envs=10)
    with pytest.raises(ValueError, match="does not match"):
        make_vector_env(num_envs=10, arena_count=2)
    with pytest.raises(ValueError, match="contradicts"):
        make_vector_env(num_envs=4, config=small(2), types=3)
