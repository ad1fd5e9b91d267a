"""The reports' figures: mean training curves with a t-based CI band, legends, figures saved atomically."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy import stats as sps

from warp_het.files import atomic_path


def mean_ci_band(curves: list[tuple[np.ndarray, np.ndarray]], points: int = 100,
                 confidence: float = 0.95) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None:
    """Curves interpolated onto the steps all of them cover; mean and t-based CI over curves."""
    curves = [c for c in curves if c is not None and len(c[0]) >= 1]
    if not curves:
        return None
    lo, hi = max(c[0][0] for c in curves), min(c[0][-1] for c in curves)
    grid = np.linspace(lo, hi, points) if hi > lo else np.array([hi])
    ys = np.array([np.interp(grid, x, y) for x, y in curves])
    mean = ys.mean(0)
    if len(curves) < 2:
        return grid, mean, mean, mean
    half = sps.t.ppf(0.5 * (1 + confidence), len(curves) - 1) * ys.std(0, ddof=1) / np.sqrt(len(curves))
    return grid, mean, mean - half, mean + half


def plot_band(ax, curves, label: str, color=None, points: int = 100) -> None:
    band = mean_ci_band(curves, points)
    if band is None:
        return
    grid, mean, low, high = band
    line, = ax.plot(grid / 1e6, mean, label=f"{label} (n={len([c for c in curves if c is not None])})", color=color)
    ax.fill_between(grid / 1e6, low, high, alpha=0.25, color=line.get_color())


def legend(ax, fontsize: int = 8) -> None:
    """A legend when the axes has labelled artists (a study with one seed has no band to label)."""
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=fontsize)


def new_figure(ncols: int, width: float = 4.2, height: float = 3.4):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, ncols, figsize=(width * ncols, height), squeeze=False)
    return fig, axes[0]


def save_figure(fig, path: Path) -> str:
    import matplotlib.pyplot as plt

    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=90, format="png")
    plt.close(fig)
    return path.name
