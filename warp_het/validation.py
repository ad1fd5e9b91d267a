"""The one check of an integer setting, shared by the library's settings and constructors.

Errors name the field (as the library spells it: `rollout_length`, not a command-line flag), the
value and the allowed range; a command line maps the field to its flag (`warp_het.options`).
"""

from __future__ import annotations

import numpy as np

__all__ = ["check_int"]


def check_int(field: str, value, low: int, high: int | None = None) -> int:
    """`value` as an int if it is an int (numpy ints too, bools not) in [low, high) (no upper
    bound when `high` is None); else ValueError "<field> must be an int >= low, got <value>"
    ("an int in [low, high)" with a bound)."""
    ok = not isinstance(value, bool) and isinstance(value, (int, np.integer)) and value >= low
    if not ok or (high is not None and value >= high):
        allowed = f">= {low}" if high is None else f"in [{low}, {_bound(high)})"
        raise ValueError(f"{field} must be an int {allowed}, got {value!r}")
    return int(value)


def _bound(n: int) -> str:
    """2**31 rather than 2147483648."""
    return f"2**{n.bit_length() - 1}" if n >= 2**16 and n & (n - 1) == 0 else str(n)
