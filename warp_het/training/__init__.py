"""Training: the RLlib-style loop that puts arenas and learner together.

- `config`: the settings of a run (EnvironmentSettings, RunnerSettings, TrainingSettings) in
  one checked `AlgorithmConfig`;
- `algorithm`: `Algorithm` (collect, GAE, update, push weights; checkpoints, evaluation) and
  the `PPOConfig` builder that makes it;
- `runners/`: rollout buffers, the `EnvRunner` and its inline / process / Ray backends;
- `evaluation`: per-arena metrics of a policy on fresh arenas.

It is the layer above the simulator (`warp_het.sim`) and the learner (`warp_het.rl`), which do
not know each other.
"""
