"""How the study reports write numbers and table cells in markdown: values, p values, agent-steps,
CIs, wall times, a group's mean ± std, a test's t / p, table rows, figures, the stages' names."""

from __future__ import annotations

import math


def hms(seconds: float | None) -> str:
    """h:mm:ss, or n/a."""
    if seconds is None or not math.isfinite(seconds):
        return "n/a"
    seconds = int(round(seconds))
    return f"{seconds // 3600}:{seconds // 60 % 60:02d}:{seconds % 60:02d}"


def fmt(value, spec: str = ".1f") -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "–"
    return format(value, spec)


def fmt_p(p) -> str:
    if p is None or not math.isfinite(p):
        return "–"
    return f"{p:.2e}" if p < 1e-3 else f"{p:.4f}"


def fmt_steps(value: float | None) -> str:
    """Agent-steps in millions ("2.46M"), "never" for an infinite or NaN count, "–" for None."""
    if value is None:
        return "–"
    return f"{value / 1e6:.2f}M" if math.isfinite(value) else "never"


def fmt_ci(low, high, spec: str = ".1f") -> str:
    if low is None or high is None:
        return "–"
    return f"({fmt(low, spec)}, {fmt(high, spec)})"


def stats_cell(g: dict, spec: str = ".1f") -> str:
    if not g.get("n"):
        return "–"
    if g["n"] < 2:
        return f"{fmt(g['mean'], spec)} (n=1)"
    return f"{fmt(g['mean'], spec)} ± {fmt(g['std'], spec)}"


def tp(r: dict | None, kind: str) -> str:
    return f"{fmt(r[kind + '_t'], '.2f')} / {fmt_p(r[kind + '_p'])}" if r else "–"


def row_cells(row: dict, keys: tuple[str, ...], paper: bool = False) -> str:
    def one(v):
        if paper and v is not None and abs(v * 10 - round(v * 10)) > 1e-6:
            return fmt(v, ".2f")  # keep the paper's two decimals (e.g. 2.18, 50.57)
        return fmt(v)
    return " | ".join(one(row.get(k)) for k in keys)


def img(name: str, alt: str) -> str:
    return f"![{alt}]({name})"


SETTING = {"het": "Heterogeneous", "seq": "Sequential", "col": "Collaborative"}
