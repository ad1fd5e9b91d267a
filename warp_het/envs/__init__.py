"""Standard RL interfaces over `ArenaBatch`; importing this package registers ``warp_het/Arena-v0``.

- `HetArenaParallelEnv` (parallel.py): a PettingZoo `ParallelEnv` of ONE arena; one agent per
  robot (`robot_A_0`, ..., names from `ArenaConfig.robot_names()`), `Discrete(3)` actions
  (forward, left, right), one `Box` observation per agent. Episodes end by truncation after
  `config.episode_length` steps; then `agents` is empty until `reset()`.
- `HetArenaVectorEnv` (vector.py): a gymnasium `VectorEnv` where every robot of every arena is
  one sub-environment (`num_envs = arena_count * robot_count`, rows in `ArenaBatch` order: robot
  r of arena a is row `a * robot_count + r`), so single-agent PPO code (CleanRL style) trains
  the shared policy directly. Autoreset is same-step (`AutoresetMode.SAME_STEP`): at the end of
  an episode the returned observation is already the next episode's first, and the last one is
  in ``infos["final_obs"]`` (object array of rows, mask ``infos["_final_obs"]``), as in
  gymnasium 1.x's `SyncVectorEnv` with same-step autoreset.
- ``gymnasium.make_vec("warp_het/Arena-v0", num_envs=24, types=2, episode_length=200)`` builds a
  `HetArenaVectorEnv` through `make_vector_env` (num_envs must be a multiple of the robots per
  arena; `arena_count=` may be given instead).
- `observation_bounds` / `observation_space` (spaces.py): the Box of one robot's observation.

Both envs copy observations, rewards and flags out of the batch (the batch reuses its buffers),
unless `HetArenaVectorEnv(copy=False)`. `render()` draws the batch's current state: right after
the last step of an episode that is already the auto-reset start of the next one (ArenaBatch
keeps only the final observation, not the final state).
"""

import gymnasium

from warp_het.envs.parallel import HetArenaParallelEnv
from warp_het.envs.spaces import RENDER_FPS, RENDER_MODES, observation_bounds, observation_space
from warp_het.envs.vector import HetArenaVectorEnv, make_vector_env

ENV_ID = "warp_het/Arena-v0"

__all__ = [
    "ENV_ID",
    "HetArenaParallelEnv",
    "HetArenaVectorEnv",
    "RENDER_FPS",
    "RENDER_MODES",
    "make_vector_env",
    "observation_bounds",
    "observation_space",
]

if ENV_ID not in gymnasium.registry:
    gymnasium.register(ENV_ID, vector_entry_point="warp_het.envs:make_vector_env")
