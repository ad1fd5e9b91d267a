"""A stage's pictures: training curves (PNG) and a GIF of the evaluated policy, written atomically."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from warp_het.files import atomic_path

__all__ = ["make_gif", "plot_curves"]


_PER_LABEL = re.compile(r"^(right|wrong)_per_1000_(?:(decisions|steps)_)?(.+)$")
"""Per-label interaction rates: per 1000 decisions (`_decisions_`) or, with one decision per physics step, plain.
The physics-step twins (`_steps_`) are not drawn: one clock per figure."""
_TOTALS = ("decisions", "steps")  # right_per_1000_decisions etc.: totals over labels, not a label


def plot_curves(history: list[dict], path: Path, title: str) -> None:
    """Training curves in four panels: cumulative reward, task completion, right and wrong
    interactions per label (one colour per label in both, the legend outside the panels), all per
    1000 decisions (= per 1000 steps with one decision per physics step)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    steps = np.array([h.get("agent_steps", i) for i, h in enumerate(history)], float) / 1e6
    keys = {k for h in history for k in h}
    clock = "decisions" if any("_decisions" in k for k in keys) else "steps"
    per_label: dict[str, dict[str, str]] = {}
    for key in sorted(keys):
        m = _PER_LABEL.match(key)
        if m and m.group(3) not in _TOTALS and m.group(2) == ("decisions" if clock == "decisions" else None):
            per_label.setdefault(m.group(3), {})[m.group(1)] = key
    fig, axes = plt.subplots(1, 4, figsize=(15, 3.6))
    for ax, key, label in ((axes[0], "cum_reward_per_1000", "cumulative reward"),
                           (axes[1], "task_completion_per_1000", "task completion")):
        ax.plot(steps, [h.get(key, np.nan) for h in history], color="k")
        ax.set_title(f"{label} / 1000 {clock}")
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for i, (name, pair) in enumerate(per_label.items()):
        for ax, kind in ((axes[2], "right"), (axes[3], "wrong")):
            if kind in pair:
                ax.plot(steps, [h.get(pair[kind], np.nan) for h in history], color=colors[i % len(colors)],
                        label=name)
    axes[2].set_title(f"right interactions / 1000 {clock}")
    axes[3].set_title(f"wrong interactions / 1000 {clock}")
    for ax in axes:
        ax.set_xlabel("agent-steps [M]")
        ax.grid(alpha=0.3)
    fig.suptitle(title)
    fig.tight_layout(rect=(0, 0, 0.93 if per_label else 1, 1))
    if per_label:
        handles, labels = axes[2].get_legend_handles_labels()
        fig.legend(handles, labels, title="task label", loc="center right", fontsize=8)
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
