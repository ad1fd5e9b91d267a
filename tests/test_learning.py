"""Real learning, default PPO settings, 2-type het (Table I), 2 process runners.

STE from scratch must reach a task completion per 1000 steps of at least 5x the random
policy's and at least 5 right interactions per wrong one; the `none` encoding, with the same
budget, must separate right from wrong clearly less (it cannot tell which tasks are its own).
Evaluation: `Algorithm.evaluate`, 1000 steps on 64 fresh arenas, stochastic policy, per arena
per 1000 steps. The random policy is the untrained one (uniform to within 0.02 per action).

Measured (BUDGET = 1.2M agent-steps, default settings: 512 arenas x 16 steps, 32 minibatches,
3 epochs, synchronous sampling, bfloat16 matmuls; evaluation means per arena per 1000 steps;
2-core Xeon with AMX):
    random policy:  right 34.7, wrong 51.3 (docs/DESIGN.md §2 calibration: 36, 53)
    ste  seed 0:    right 392.4, wrong 26.7, ratio 14.7   (thresholds: right >= 174, ratio >= 5)
    ste  seed 1:    right 392.4, wrong 26.5, ratio 14.8
    ste  seed 2:    right 386.5, wrong 25.3, ratio 15.3
    none seed 0:    right 142.6, wrong 123.7, ratio 1.15
    none seed 1:    right 147.7, wrong 159.3, ratio 0.93
    none seed 2:    right 157.3, wrong 135.4, ratio 1.16
(float32 matmuls gave ste 395/387/388 right, ratio 15.1-15.5; none ratio 0.97-1.42.)
(At ~1.0M, STE is already near ratio 5-8.) Each run takes ~11 s on an idle 2-core machine,
~30 s on a busy one; the module ~3 minutes busy.

The grid sensor (issue 11; the test is in test_learning_grid.py, a file of its own so that the
suite's workers share the load): the same 2-type STE run with `sensor="grid"` (40 x 40 cells x 5
tags + 9 = 8,009 inputs, Table II's width less the third type's encoding bit), one seed,
GRID_BUDGET = 2M agent-steps, the same thresholds against the random policy of the grid world.
Measured on one learner thread: right 374.6, wrong 38.3, ratio 9.79, completion 10.7x random
(random: right 34.9, wrong 51.6); ~3 min on a busy machine. At 1.2M the ratio was 4.4-6.9.

Every run trains with one learner thread (`learned`): the update would otherwise take one or two
threads by the machine's load, so the same test gave different numbers on a busy and an idle
machine. Measured that way (2026-12-16, busy machine): ste rays right 395.8 / 399.8 / 396.2,
ratio 14.3 / 14.3 / 14.9; none ratio 1.03 / 0.96 / 1.20.
"""

import functools

import pytest
import torch

from warp_het.sim import presets
from warp_het.rl.metrics import summarize_metrics
from warp_het.training.algorithm import PPOConfig

BUDGET = 1_200_000
GRID_BUDGET = 2_000_000
"""The grid run's budget: at 1.2M its right/wrong sat at the threshold (6.9, 4.8 and, on one
learner thread, 4.39 in three runs), so it gets more steps, not a lower bar."""
SEEDS = (0, 1, 2)


def config(encoding: str, seed: int, sensor: str = "rays") -> PPOConfig:
    return (PPOConfig()
            .environment(config=presets.two_type(encoding=encoding, sensor=sensor), seed=seed)
            .env_runners(num_env_runners=2, backend="process"))


@functools.lru_cache(maxsize=None)
def learned(encoding: str, seed: int, sensor: str = "rays") -> dict:
    # One learner thread: the update otherwise takes 1 or 2 threads by the machine's load
    # (warp_het.cpus), which changes bf16 rounding and so the run; pinned, every run is the same.
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        with config(encoding, seed, sensor).build() as algo:
            algo.train_steps(GRID_BUDGET if sensor == "grid" else BUDGET, progress=False)
            result = summarize_metrics(algo.evaluate(steps=1000, arena_count=64), algo.type_names)
    finally:
        torch.set_num_threads(threads)
    print(f"\n{encoding} {sensor} seed {seed}: right {result['right_per_1000']:.1f} wrong {result['wrong_per_1000']:.1f} "
          f"ratio {result['right_wrong_ratio']:.2f} completion {result['task_completion_per_1000']:.1f}")
    return result


@functools.lru_cache(maxsize=None)
def random_policy(sensor: str = "rays") -> dict:
    with config("ste", 0, sensor).env_runners(backend="inline", num_env_runners=1).build() as algo:
        result = summarize_metrics(algo.evaluate(steps=1000, arena_count=64), algo.type_names)
    print(f"\nrandom: right {result['right_per_1000']:.1f} wrong {result['wrong_per_1000']:.1f}")
    return result


def test_random_policy_matches_the_calibration():
    # docs/DESIGN.md §2: random policy right 36, wrong 53 per arena per 1000 steps.
    baseline = random_policy()
    assert 25 < baseline["task_completion_per_1000"] < 50
    assert 40 < baseline["wrong_per_1000"] < 70


@pytest.mark.parametrize("seed", SEEDS)
def test_ste_learns_to_pick_its_own_tasks(seed):
    result = learned("ste", seed)
    assert result["task_completion_per_1000"] >= 5 * random_policy()["task_completion_per_1000"]
    assert result["right_wrong_ratio"] >= 5


@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.slow
def test_none_encoding_separates_clearly_less(seed):
    none, ste = learned("none", seed), learned("ste", seed)
    assert none["right_wrong_ratio"] < 2.0  # docs/DESIGN.md §2: never above 1.4
    assert none["right_wrong_ratio"] < ste["right_wrong_ratio"] / 2.5
