"""The flat PPO batch a `Learner.update` takes: its keys, and the checks made before any step.

obs [N, obs_width] float (the policy's stored rows; of packed grid rows only the vector part is
a float, the rest are cell codes, checked to be in range), actions [N] int, logprobs [N], values
[N] (the rollout's), advantages [N] and returns [N] floats, every float finite. A malformed
batch raises ValueError / KeyError, a non-finite one FloatingPointError, naming the key; no
parameter has moved yet.
"""

from __future__ import annotations

import math

import torch

from warp_het.rl.grid_input import cell_codes

BATCH_KEYS = ("obs", "actions", "logprobs", "values", "advantages", "returns")
ROLLOUT_KEYS = ("obs", "actions", "logprobs", "values", "returns")
"""The keys the loss reads per minibatch row (the advantages are normalised per minibatch first)."""
_FLOAT_KEYS = ("obs", "logprobs", "values", "advantages", "returns")


def check_batch(batch: dict[str, torch.Tensor], policy, settings) -> int:
    """Validates keys, shapes, dtypes, action range and finiteness of a flat batch for
    `policy` and its fit to `settings`' minibatches; returns the batch size N."""
    missing = [key for key in BATCH_KEYS if key not in batch]
    if missing:
        raise KeyError(f"batch is missing {missing}; it needs {list(BATCH_KEYS)}")
    obs = batch["obs"]
    width = policy.obs_width
    if obs.ndim != 2 or obs.shape[1] != width:
        raise ValueError(f"batch['obs'] must have shape [N, {width}], got {list(obs.shape)}")
    size = obs.shape[0]
    layout = policy.layout
    if layout.packed:
        if obs.dtype != torch.float32:
            raise ValueError(f"batch['obs'] holds packed grid rows and must stay float32, got {obs.dtype}")
        try:
            cell_codes(obs, layout)
        except ValueError as error:  # a code out of range
            raise ValueError(f"batch['obs']: {error}") from None
    for key in BATCH_KEYS[1:]:
        if list(batch[key].shape) != [size]:
            raise ValueError(f"batch[{key!r}] must be flat with shape [{size}] like obs, "
                             f"got {list(batch[key].shape)}")
    for key in _FLOAT_KEYS:
        if not batch[key].is_floating_point():
            raise ValueError(f"batch[{key!r}] must be a float tensor, got {batch[key].dtype}")
        values = batch[key][:, :layout.vector] if key == "obs" and layout.packed else batch[key]
        # A finite sum (one cheap pass) proves every entry finite; only then is it skipped.
        if not math.isfinite(float(values.sum())) and not bool(torch.isfinite(values).all()):
            bad = int((~torch.isfinite(values)).sum())
            raise FloatingPointError(f"batch[{key!r}] contains {bad} non-finite (NaN/Inf) values; "
                                     "no update was made")
    actions = batch["actions"]
    if actions.is_floating_point() or actions.dtype == torch.bool:
        raise ValueError(f"batch['actions'] must be an integer tensor, got {actions.dtype}")
    action_count = policy.config.action_count
    if size and (int(actions.min()) < 0 or int(actions.max()) >= action_count):
        raise ValueError(f"batch['actions'] must lie in [0, {action_count}), got range "
                         f"[{int(actions.min())}, {int(actions.max())}]")
    count = settings.minibatch_count
    if size == 0 or size % count != 0:
        raise ValueError(f"minibatch_count must divide the batch size {size}, got {count}")
    if settings.normalize_advantages and size // count < 2:
        raise ValueError(f"normalize_advantages needs minibatches of >= 2 samples, but batch size {size} "
                         f"/ minibatch_count {count} gives {size // count}")
    return size
