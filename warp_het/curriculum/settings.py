"""PipelineSettings: everything a curriculum run depends on, and the PPO algorithm of one stage."""

from __future__ import annotations

import dataclasses
import hashlib
import json
from dataclasses import dataclass

from warp_het.curriculum import stages as stage_lib
from warp_het.curriculum import tracking
from warp_het.sim import presets
from warp_het.sim.config import ENCODINGS, ArenaConfig
from warp_het.training.config import BACKENDS, RunnerSettings
from warp_het.validation import check_int

__all__ = ["PRESETS", "PROTOCOLS", "WORLD_COMPUTE_DTYPES", "NothingToResume", "PipelineSettings",
           "algorithm_config", "build_algorithm", "dtype_training", "stage_seed_offset", "world_compute_dtype"]

PRESETS = ("paper", "smoke")
PROTOCOLS = {presets.DEFAULT_WORLD: 2, "paper_scale": 3}
"""The protocol of each world, part of every pipeline key beside the settings: bumped for a world
when the code changes what the same settings train in it, so a result of older code is never
reused as a current one; per world, so a change to one world's simulator leaves the other
world's results current. 1 (both worlds): every training arena started its first episode at
step 0. 2 (both): training arenas stagger their first episodes (docs/DESIGN.md §2). 3
(paper_scale, commit c93f0e4, 2026-12-19): the grid sensor's walls follow ML-Agents' GridSensor
rule, box colliders `grid_wall_thickness` (0.5 m) thick just outside the arena with nothing seen
beyond them, a cell shared by several things reporting the one closest to the robot
(kernels/grid.py). The rule before it painted every cell outside the arena as wall: of the
~1,030 cells (of 1,600) set in a robot's grid, about 790 were wall, most of them outside the
arena, where ML-Agents' BoxOverlapChecker tags nothing (it tags a cell only where a collider
with a detectable tag overlaps it). The paper_scale results of protocol 2 were retired
when the grid of protocol 3 was complete (git history: results/paper_scale_v1/)."""

WORLD_COMPUTE_DTYPES = {"paper_scale": "float32"}
"""The matmul dtype (`PolicyConfig.compute_dtype`) of a world's runs where it is not "auto"
(bfloat16 on a CPU with AMX or AVX512-BF16, float32 elsewhere): paper_scale pins float32, so a grid
resumed on an AMX machine and on an AVX2 machine does not mix dtypes, and a single run of the
curriculum command matches the grid's."""


def world_compute_dtype(world: str) -> str:
    """The compute dtype a world's runs take by default (`WORLD_COMPUTE_DTYPES`, else "auto")."""
    return WORLD_COMPUTE_DTYPES.get(presets.check_world(world), "auto")


def dtype_training(compute_dtype: str) -> tuple[tuple[str, object], ...]:
    """`PipelineSettings.training` pinning `compute_dtype`; "auto" stays out (keys without it keep theirs)."""
    return (("compute_dtype", compute_dtype),) if compute_dtype != "auto" else ()


@dataclass(frozen=True)
class PipelineSettings:
    """Everything a curriculum run depends on (its params in MLflow)."""

    stages: tuple[str, ...] = stage_lib.STAGES
    types: int = 3
    encoding: str = ArenaConfig.encoding
    seed: int = 0
    steps: tuple[tuple[str, int], ...] = ()
    """Per-stage budgets in agent-steps; stages not named get the paper's."""
    init_from: str = "het"
    runners: int = RunnerSettings.num_env_runners
    backend: str = RunnerSettings.backend
    arenas: int | None = None
    """Training arenas over all runners; None: the algorithm's default."""
    eval_arenas: int = 64
    eval_steps: int = stage_lib.EVAL_STEPS
    gif_frames: int = 150
    preset: str = "paper"
    experiment: str = tracking.DEFAULT_EXPERIMENT
    checkpoint_dir: str = "mlruns/checkpoints"
    checkpoint_every_s: float = 120.0
    training: tuple[tuple[str, object], ...] = ()
    """Extra PPO settings (name, value) passed to `PPOConfig.training`."""
    max_runner_restarts: int = RunnerSettings.max_restarts
    """Restarts allowed per runner when one dies or hangs (0: a runner failure stops the run);
    `RunnerSettings.max_restarts` by default."""
    world: str = presets.DEFAULT_WORLD
    """The world every stage's arena is built in (`presets.WORLDS`: `default` or `paper_scale`)."""
    also_evaluate_in: tuple[str, ...] = ()
    """Task modes in which each stage's final policy is evaluated too, on the same evaluation
    arenas (seed and count) as its own mode, with a uniform-random policy beside it in each of
    these modes and its own: e.g. ("seq", "col") for het, the transferred policy of Section III.B."""
    start_from: str = ""
    """The pipeline key of the run whose het result the first stage starts from ("": from
    scratch); the pipeline is given that result (`CurriculumPipeline(start=...)`). A het stage
    started from het is the compute-matched control of fine-tuning: pi_het trained on in het."""

    def __post_init__(self) -> None:
        # Errors name the field; a command line says its flag instead (`warp_het.options.parse_or_exit`).
        if self.preset not in PRESETS:
            raise ValueError(f"preset must be one of {PRESETS}, got {self.preset!r}")
        if self.backend not in BACKENDS:
            raise ValueError(f"backend must be one of {BACKENDS}, got {self.backend!r}")
        presets.check_world(self.world)
        if self.encoding not in ENCODINGS:
            raise ValueError(f"encoding must be one of {ENCODINGS}, got {self.encoding!r}")
        check_int("types", self.types, 1)
        check_int("runners", self.runners, 1)
        check_int("max_runner_restarts", self.max_runner_restarts, 0)
        if self.arenas is not None and check_int("arenas", self.arenas, 1) < self.runners:
            raise ValueError(f"arenas must be >= runners ({self.runners}), got {self.arenas}")
        check_int("eval_arenas", self.eval_arenas, 1)
        check_int("eval_steps", self.eval_steps, 1)
        stage_lib.plan(self.stages, self.types, self.init_from, dict(self.steps))  # validates
        unknown = [m for m in self.also_evaluate_in if m not in stage_lib.STAGES]
        if unknown or len(set(self.also_evaluate_in)) != len(self.also_evaluate_in):
            raise ValueError(f"also_evaluate_in must name distinct modes of {stage_lib.STAGES}, got "
                             f"{self.also_evaluate_in!r}")

    @classmethod
    def smoke(cls, **changes) -> "PipelineSettings":
        """A run of a minute or two: small budgets and arenas, same code path."""
        stages = changes.get("stages", stage_lib.STAGES)
        base = dict(steps=tuple((s, 300_000 if s == "het" else 150_000) for s in stages), arenas=32,
                    eval_arenas=8, gif_frames=60, preset="smoke", checkpoint_every_s=30.0)
        base.update(changes)
        return cls(**base)

    def plan(self) -> list[stage_lib.StageSpec]:
        return stage_lib.plan(self.stages, self.types, self.init_from, dict(self.steps))

    def arena_config(self, stage: str) -> ArenaConfig:
        """The arena of `stage`: the Table I preset of `types` in this world, task mode and encoding."""
        return stage_lib.stage_config(self.types, stage, self.encoding, world=self.world)

    def to_dict(self) -> dict:
        """The settings as params (stages joined, steps per stage, training as a dict)."""
        out = dataclasses.asdict(self)
        out["stages"] = ",".join(self.stages)
        out["steps"] = {s.name: s.steps for s in self.plan()}
        out["training"] = dict(self.training)
        for name in ("also_evaluate_in", "start_from"):  # keys of runs without them stay what they were
            if not out[name]:
                del out[name]
        if self.also_evaluate_in:
            out["also_evaluate_in"] = ",".join(self.also_evaluate_in)
        return out

    def key(self, protocol: int | None = None) -> str:
        """Identifies 'the same pipeline' for --resume and reuse: everything that changes the
        result, and its world's protocol (`PROTOCOLS`). `protocol` (None: that one) gives the key
        the same settings had under another protocol."""
        d = {**self.to_dict(), "protocol": PROTOCOLS[self.world] if protocol is None else protocol}
        for name in ("checkpoint_every_s", "experiment", "checkpoint_dir", "max_runner_restarts"):
            d.pop(name, None)
        return hashlib.sha1(json.dumps(d, sort_keys=True, default=str).encode()).hexdigest()[:16]

    def other_world_keys(self) -> dict[str, str]:
        """{world: key} of these same settings in every other world (to name the world of a run
        that --resume cannot continue)."""
        return {w: dataclasses.replace(self, world=w).key() for w in presets.WORLDS if w != self.world}


class NothingToResume(ValueError):
    pass


def _training_kwargs(settings: PipelineSettings) -> dict:
    return dict(settings.training)


def stage_seed_offset(settings: PipelineSettings, stage: str) -> int:
    """The training seed offset of `stage`: its index in STAGES, so het, seq and col train on
    different arenas; a stage started from another run's het (`start_from`) adds len(STAGES), so
    the control does not replay the arenas its source trained on."""
    return stage_lib.STAGES.index(stage) + (len(stage_lib.STAGES) if settings.start_from else 0)


def algorithm_config(settings: PipelineSettings, stage: str, seed_offset: int = 0):
    """The PPO configuration of one stage (arena config of that stage's mode), not yet built."""
    from warp_het.training.algorithm import PPOConfig

    arena = settings.arena_config(stage)
    env_kwargs = {"config": arena, "seed": settings.seed + seed_offset}
    if settings.arenas is not None:
        env_kwargs["arena_count"] = settings.arenas
    return (PPOConfig()
            .environment(**env_kwargs)
            .env_runners(num_env_runners=settings.runners, backend=settings.backend,
                         restart_failed=settings.max_runner_restarts > 0,
                         max_restarts=settings.max_runner_restarts)
            .training(**_training_kwargs(settings)))


def build_algorithm(settings: PipelineSettings, stage: str, seed_offset: int = 0):
    """The PPO configuration of one stage and its algorithm, built."""
    config = algorithm_config(settings, stage, seed_offset)
    return config, config.build()
