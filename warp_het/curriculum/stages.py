"""Curriculum stages (paper Section III.B, Algorithm 2) and their evaluation (Tables V-VI).

A stage is a task mode (`het`, `seq`, `col`) with a step budget and the stage whose final
weights it starts from (`None`: from scratch). The observation width is the same in every mode,
so seq and col fine-tune the het policy with no change of architecture.

`evaluate_policy` runs a policy for 1000 steps on fresh arenas (a seed the training never
used) and `evaluation_table` turns the per-arena counters into the paper's rows: right and
wrong interactions per task type, interaction delay, waiting per robot type, task completion,
full completions and cumulative reward, each per arena per 1000 steps (mean and std over
arenas).
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass

import numpy as np
import torch

from warp_het.sim import presets
from warp_het.sim.arena import ArenaBatch
from warp_het.sim.config import ArenaConfig
from warp_het.rl.policy import SharedPolicy

STAGES = ("het", "seq", "col")
INIT_MODES = ("het", "chain", "scratch")
# The paper's budgets (Section V): 2-type het 10M, 3-type het 20M, then +10M for seq and col.
_PAPER_HET_STEPS = {1: 10_000_000, 2: 10_000_000, 3: 20_000_000}
_PAPER_FINE_TUNE_STEPS = 10_000_000
EVAL_STEPS = 1000
EVAL_SEED_OFFSET = 1_000_003  # evaluation arenas never share a random stream with training


@dataclass(frozen=True)
class StageSpec:
    """One stage of a pipeline."""

    name: str
    """Task mode: `het`, `seq` or `col`."""
    steps: int
    """Training budget in agent-steps (robots x steps, as the paper counts)."""
    init_from: str | None
    """Stage whose final weights this one starts from; None trains from scratch."""

    def to_dict(self) -> dict:
        return asdict(self)


def paper_steps(types: int, stage: str) -> int:
    """The paper's step budget of `stage` for `types` robot types."""
    if stage == "het":
        return _PAPER_HET_STEPS.get(types, 20_000_000)
    return _PAPER_FINE_TUNE_STEPS


def parse_stages(text: str) -> tuple[str, ...]:
    """`"het,seq,col"` -> ("het", "seq", "col"); any subset of STAGES in their order."""
    names = tuple(s.strip() for s in text.split(",") if s.strip())
    unknown = [s for s in names if s not in STAGES]
    if not names or unknown:
        raise ValueError(f"--stages: unknown stage(s) {unknown or [text]}; allowed: any of {','.join(STAGES)} in that order")
    if len(set(names)) != len(names) or list(names) != sorted(names, key=STAGES.index):
        raise ValueError(f"--stages: {text!r} is out of order or repeats a stage; allowed: any of {','.join(STAGES)} in that order")
    return names


def plan(stages: tuple[str, ...], types: int, init_mode: str = "het", steps: dict[str, int] | None = None) -> list[StageSpec]:
    """The stage list of a pipeline.

    init_mode `het` (the paper's): every stage after het starts from het's final weights;
    `chain`: each stage starts from the one before it; `scratch`: every stage from scratch.
    """
    if init_mode not in INIT_MODES:
        raise ValueError(f"--init-from must be one of {INIT_MODES}, got {init_mode!r}")
    steps = dict(steps or {})
    unknown = [s for s in steps if s not in stages]
    if unknown:
        raise ValueError(f"--steps names stage(s) {unknown} that are not in --stages {','.join(stages)}")
    specs = []
    for i, name in enumerate(stages):
        if init_mode == "scratch" or i == 0:
            source = None
        elif init_mode == "het":
            source = "het" if "het" in stages else None
        else:
            source = stages[i - 1]
        budget = steps.get(name, paper_steps(types, name))
        if budget < 1:
            raise ValueError(f"--steps {name}={budget}: a stage needs at least 1 agent-step")
        specs.append(StageSpec(name, int(budget), source))
    return specs


def stage_config(types: int, stage: str, encoding: str, **overrides) -> ArenaConfig:
    """The Table I arena of `types` types in the task mode of `stage`."""
    return presets.by_types(types, mode=stage, encoding=encoding, **overrides)


# Evaluation ---------------------------------------------------------------------------------
def evaluate_policy(
    policy: SharedPolicy,
    config: ArenaConfig,
    arena_count: int = 64,
    steps: int = EVAL_STEPS,
    seed: int = 0,
    greedy: bool = False,
    record_frames: int = 0,
    frame_every: int = 2,
) -> tuple[dict[str, np.ndarray], list[dict]]:
    """Runs `policy` for `steps` steps on `arena_count` fresh arenas.

    Returns the per-arena counters of `ArenaBatch.metrics` and, when `record_frames` > 0, up to
    that many snapshots (copies of `state()` of arena 0 plus step, reward so far) taken every
    `frame_every` steps, for a GIF. Actions are sampled from the policy (as ML-Agents does at
    inference) with a seeded generator, or its most likely action when `greedy`.
    """
    if steps < 1 or arena_count < 1:
        raise ValueError(f"evaluation needs steps >= 1 and arena_count >= 1, got {steps}, {arena_count}")
    batch = ArenaBatch(config, arena_count, seed=(seed + EVAL_SEED_OFFSET) % 2**31)
    obs = batch.reset()
    generator = torch.Generator().manual_seed(seed)
    policy.eval()
    threads = torch.get_num_threads()
    # One thread, as in a runner: the same numbers on every machine, and no OpenMP threads
    # spinning against another job's processes (warp_het.cpus).
    torch.set_num_threads(1)
    try:
        return _evaluate_steps(policy, batch, obs, steps, generator, greedy, record_frames, frame_every)
    finally:
        torch.set_num_threads(threads)


def _evaluate_steps(policy, batch, obs, steps, generator, greedy, record_frames, frame_every):
    frames: list[dict] = []
    arena0_reward = 0.0
    with torch.inference_mode():
        for t in range(steps):
            obs_t = torch.from_numpy(obs)
            if greedy:
                logits, _ = policy(obs_t)
                actions = logits.argmax(-1)
            else:
                actions, _, _ = policy.act(obs_t, generator)
            obs, reward, _, _, _ = batch.step(actions.numpy().astype(np.int32))
            arena0_reward += float(reward[: batch.robot_count].sum())
            if record_frames and len(frames) < record_frames and t % frame_every == 0:
                state = {k: (v.copy() if k == "arena_bounds" else v[:1].copy()) for k, v in batch.state().items()}
                frames.append({"state": state, "step": t + 1, "reward": arena0_reward})
    return batch.metrics(), frames


def _per_1000(values: np.ndarray, steps: np.ndarray) -> np.ndarray:
    scale = 1000.0 / np.maximum(steps, 1)
    return values * (scale if values.ndim == 1 else scale[:, None])


def evaluation_table(metrics: dict[str, np.ndarray], config: ArenaConfig) -> dict:
    """The paper's metric rows (Tables V-VI), per arena per 1000 steps, mean and std over arenas.

    Returns {"rows": [{"metric", "mean", "std"}...], "summary": {...}} where summary holds the
    headline numbers (cum_reward, task_completion, full_completions, right_wrong_ratio).
    """
    steps = metrics["steps"]
    names = config.type_names
    rows = []

    def add(metric: str, values: np.ndarray, unit: str = "per 1000 steps") -> None:
        finite = values[np.isfinite(values)]
        mean = float(finite.mean()) if finite.size else float("nan")
        std = float(finite.std(ddof=1)) if finite.size > 1 else float("nan")
        rows.append({"metric": metric, "unit": unit, "mean": mean, "std": std})

    right = _per_1000(metrics["right"].astype(float), steps)
    wrong = _per_1000(metrics["wrong"].astype(float), steps)
    for i, name in enumerate(names):
        add(f"right {name}", right[:, i])
    for i, name in enumerate(names):
        add(f"wrong {name}", wrong[:, i])
    for i, name in enumerate(names):
        add(f"interaction delay {name}", metrics["interaction_delay"][:, i], "steps")
        add(f"interaction delay {name} (s)", metrics["interaction_delay"][:, i] * config.dt, "s")
    if config.mode == "col":
        for i, name in enumerate(names):
            add(f"waiting {name}", metrics["waiting"][:, i], "steps per engagement")
    completion = _per_1000(metrics["task_completion"].astype(float), steps)
    full = _per_1000(metrics["full_completions"].astype(float), steps)
    reward = _per_1000(metrics["cum_reward"].astype(float), steps)
    add("task completion", completion)
    add("full completions", full)
    add("cumulative reward", reward)
    total_right, total_wrong = float(metrics["right"].sum()), float(metrics["wrong"].sum())
    summary = {
        "cum_reward": float(reward.mean()),
        "task_completion": float(completion.mean()),
        "full_completions": float(full.mean()),
        "right_wrong_ratio": total_right / total_wrong if total_wrong else float("inf"),
        "arenas": int(len(steps)),
        "steps_per_arena": int(steps.max()) if len(steps) else 0,
    }
    return {"mode": config.mode, "types": list(names), "rows": rows, "summary": summary}


def table_markdown(table: dict, title: str | None = None) -> str:
    """The evaluation table as GitHub markdown."""
    lines = [f"### {title}", ""] if title else []
    lines += ["| metric | mean | std | unit |", "| --- | ---: | ---: | --- |"]
    for row in table["rows"]:
        mean = "n/a" if not math.isfinite(row["mean"]) else f"{row['mean']:.1f}"
        std = "n/a" if not math.isfinite(row["std"]) else f"{row['std']:.1f}"
        lines.append(f"| {row['metric']} | {mean} | {std} | {row['unit']} |")
    s = table["summary"]
    lines += ["", f"{s['arenas']} arenas x {s['steps_per_arena']} steps; right/wrong = {s['right_wrong_ratio']:.2f}."]
    return "\n".join(lines)


def table_json(table: dict) -> str:
    def clean(value):
        if isinstance(value, float) and not math.isfinite(value):
            return None
        return value

    rows = [{k: clean(v) for k, v in row.items()} for row in table["rows"]]
    summary = {k: clean(v) for k, v in table["summary"].items()}
    return json.dumps({**table, "rows": rows, "summary": summary}, indent=2)
