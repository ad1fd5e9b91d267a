"""Fault-injection hooks for tests: points where a test stops a run at a moment it controls.

A test that interrupts a run after "some training" races the run's budget: on a fast machine
the run finishes first. Instead the test names a point, the run stops there and waits, and the
test acts (sends a signal, kills a runner, damages a file) while nothing else moves.

- `WARP_HET_HOLD=seq@2` (comma-separated `STAGE@ITERATION` entries) with
  `WARP_HET_HOLD_DIR=<dir>`: after iteration 2 of stage `seq` of a pipeline (its metrics
  logged and a checkpoint set saved), the run writes `<dir>/hold-seq-2.json` (its pid and its
  runner processes' pids) and waits until that file is removed. A stop signal while it waits
  stops the run as it would at any other moment. `bench@0`: the simulator benchmark, after
  compiling its kernels.
- `WARP_HET_STUDY_FAIL` (see `warp_het.studies`): cells that raise instead of running.

Nothing happens when the variables are unset.
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

from warp_het.files import atomic_write_text

HOLD_ENV = "WARP_HET_HOLD"
HOLD_DIR_ENV = "WARP_HET_HOLD_DIR"
FAIL_ENV = "WARP_HET_STUDY_FAIL"
"""Comma-separated cell-name patterns (fnmatch) that raise instead of running."""


def hold_requested(stage: str, iteration: int) -> bool:
    wanted = {item.strip() for item in os.environ.get(HOLD_ENV, "").split(",") if item.strip()}
    return f"{stage}@{iteration}" in wanted


def hold(stage: str, iteration: int, info: dict | None = None, poll_s: float = 0.02) -> bool:
    """Waits at point `stage@iteration` if the environment asks for it; True if it held."""
    if not hold_requested(stage, iteration):
        return False
    directory = Path(os.environ.get(HOLD_DIR_ENV) or ".")
    directory.mkdir(parents=True, exist_ok=True)
    marker = directory / f"hold-{stage}-{iteration}.json"
    atomic_write_text(marker, json.dumps({"pid": os.getpid(), **(info or {})}))
    while marker.exists():
        time.sleep(poll_s)
    return True
