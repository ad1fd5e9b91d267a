"""Stopping a run at a point the test controls (`warp_het.faults`: with WARP_HET_HOLD=STAGE@N a
pipeline waits after iteration N of STAGE until the marker file it wrote is removed), so a test
never races a run's budget: one helper for every test that interrupts or inspects a held run."""

from __future__ import annotations

import json
import time
from pathlib import Path

import pytest

WAIT_S = 300
"""Generous bound for a slow machine; the tests wait for conditions, never for time."""


def wait_hold(proc, hold_dir: Path, stage: str, iteration: int) -> tuple[Path, dict]:
    """Waits until `proc` holds at stage@iteration (its marker in `hold_dir`); returns the marker
    and what it says. Fails the test, with the run's output, when the run ends first or does not
    get there within WAIT_S."""
    marker = Path(hold_dir) / f"hold-{stage}-{iteration}.json"
    deadline = time.monotonic() + WAIT_S
    while not marker.exists():
        if proc.poll() is not None:
            out, err = proc.communicate()
            pytest.fail(f"run ended (exit {proc.returncode}) before holding at {stage}@{iteration}\n{out[-2000:]}\n"
                        f"{err[-3000:]}")
        if time.monotonic() > deadline:
            proc.kill()
            pytest.fail(f"run did not reach {stage}@{iteration}")
        time.sleep(0.02)
    return marker, json.loads(marker.read_text())
