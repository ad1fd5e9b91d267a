"""The learner: the shared policy (Table II), the PPO update, the grid input layer and its kernel.

Nothing here steps arenas or imports the simulator (`warp_het.sim`, `kernels`, warp): a batch
arrives as tensors whose row layout `warp_het.obs_layout` describes. Sampling, the training
loop and evaluation, which put arenas and learner together, are in `warp_het.training`.
"""
