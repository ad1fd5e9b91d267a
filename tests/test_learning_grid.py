"""Real learning with Table II's grid sensor: the 2-type STE run of test_learning.py with
`sensor="grid"` (its docstring gives the budget, thresholds and measured figures).

A file of its own: on a CPU without AMX (its matmuls then run in float32) the run is the suite's
longest test (`--durations` in pyproject.toml prints the slowest), and pytest-xdist
(`--dist loadfile`) gives each file to one worker, so it runs beside the other files instead of
after test_learning.py's rays runs.
"""

import pytest

from test_learning import learned, random_policy

pytestmark = pytest.mark.slow  # about 8-14 min on a 2-core CPU without AMX: the slow tier


def test_ste_learns_with_the_grid_sensor():
    result, baseline = learned("ste", 0, "grid"), random_policy("grid")
    assert result["task_completion_per_1000"] >= 5 * baseline["task_completion_per_1000"]
    assert result["right_wrong_ratio"] >= 5
