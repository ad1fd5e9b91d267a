"""A stage's pictures: training curves (PNG) and a GIF of the evaluated policy, written atomically."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from warp_het.files import atomic_path

__all__ = ["make_gif", "plot_curves"]


def plot_curves(history: list[dict], path: Path, title: str) -> None:
    """Training curves: cumulative reward, task completion and right/wrong per 1000 steps."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    steps = np.array([h.get("agent_steps", i) for i, h in enumerate(history)], float) / 1e6
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.6))
    for ax, key, label in ((axes[0], "cum_reward_per_1000", "cumulative reward / 1000 steps"),
                           (axes[1], "task_completion_per_1000", "task completion / 1000 steps")):
        ax.plot(steps, [h.get(key, np.nan) for h in history])
        ax.set_xlabel("agent-steps [M]")
        ax.set_title(label)
        ax.grid(alpha=0.3)
    keys = sorted({k for h in history for k in h if k.startswith(("right_per_1000_", "wrong_per_1000_"))})
    for key in keys:
        axes[2].plot(steps, [h.get(key, np.nan) for h in history], label=key.replace("_per_1000_", " "),
                     linestyle="-" if key.startswith("right") else "--")
    axes[2].set_title("interactions / 1000 steps")
    axes[2].set_xlabel("agent-steps [M]")
    axes[2].grid(alpha=0.3)
    if keys:
        axes[2].legend(fontsize=7)
    fig.suptitle(title)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=90, format="png")
    plt.close(fig)


def make_gif(frames: list[dict], config, path: Path, title: str) -> None:
    """A GIF of the evaluation frames of arena 0 (`evaluate_policy(record_frames=...)`)."""
    from warp_het.sim.render import render_arena, write_gif

    pictures = [render_arena(f["state"], 0, size=400, labels=config.type_names,
                             title=f"{title}  step {f['step']}  reward {f['reward']:.1f}") for f in frames]
    if pictures:
        write_gif(pictures, path, fps=12)
