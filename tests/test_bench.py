"""The table of the latest figures at the top of BENCHMARKS.md (`warp_het.bench.summary`)."""

from __future__ import annotations

import re
import subprocess
import sys

from warp_het.bench import common, summary
from warp_het.bench.summary import marker

SIM_BODY = """| arenas | agents | 1 process (agent-steps/s) | 2 processes (agent-steps/s) | 2-process speed-up |
| ---: | ---: | ---: | ---: | ---: |
| 64 | 768 | 300,000 | 500,000 | 1.67x |
| 1024 | 12288 | 350,000 | 690,000 | 1.97x |

Median of 5 runs per figure. 1-minute load average at start / end: 0.20 / 1.32 (the end value includes this benchmark)."""


def _sim(cpu: str, date: str, figure: str, runs: int | None = 5, **extra) -> str:
    return marker({"benchmark": "sim", "setting": "16 rays", "cpu": cpu, "dtype": None, "date": date,
                   "figure": figure, "runs": runs, **extra})


SYNTHETIC = f"""# Benchmarks

Newest last.

## Simulator throughput — 2026-01-01 10:00

{_sim("CPU A", "2026-01-01 10:00", "1 / 2 agent-steps/s")}

Machine: CPU A

## Simulator throughput — 2026-01-01 10:00

{_sim("CPU A", "2026-01-01 10:00", "3 / 4 agent-steps/s")}

```
# a comment in a code block, not a heading
```

## Training throughput: by hand — 2026-01-02

{marker({"benchmark": "train", "setting": "default world", "cpu": "CPU B", "dtype": "float32", "date": "2026-01-02",
         "figure": "9 agent-steps/s", "runs": 1})}

## A section without a marker — 2026-01-03

## Simulator throughput — 2025-12-31 09:00

{_sim("CPU A", "2025-12-31 09:00", "older, later in the log", 2)}
{_sim("CPU B", "2025-12-31 09:00", "5 agent-steps/s", None, basis="3 seeds, each shown", note="a busy machine")}
"""

EXPECTED_ROWS = [
    "| sim | 16 rays | CPU A | — | 2026-01-01 10:00 | 3 / 4 agent-steps/s | median of 5 | "
    "[Simulator throughput](#simulator-throughput--2026-01-01-1000-1) |",
    "| sim | 16 rays | CPU B | — | 2025-12-31 09:00 | 5 agent-steps/s; a busy machine | 3 seeds, each shown | "
    "[Simulator throughput](#simulator-throughput--2025-12-31-0900) |",
    "| train | default world | CPU B | float32 | 2026-01-02 | 9 agent-steps/s | 1 run (not a median) | "
    "[Training throughput: by hand](#training-throughput-by-hand--2026-01-02) |",
]


def _rows(text: str) -> list[str]:
    block = text[text.index(summary.TABLE_BEGIN):text.index(summary.TABLE_END)]
    return [line for line in block.splitlines() if line.startswith("| ") and not line.startswith(("| benchmark", "| ---"))]


def test_the_table_of_a_synthetic_log():
    """The newest entry per benchmark, setting and CPU (the same date: the later in the log;
    a later section with an older date loses), linked to GitHub's anchor of its heading (a
    repeated heading gets -1); the table goes before the first section, and rebuilding is
    idempotent."""
    rendered = summary.render(SYNTHETIC)
    assert _rows(rendered) == EXPECTED_ROWS
    assert rendered.index(summary.TABLE_END) < rendered.index("## Simulator throughput — 2026-01-01 10:00")
    assert rendered.startswith("# Benchmarks\n\nNewest last.\n\n" + summary.TABLE_BEGIN)
    assert summary.render(rendered) == rendered
    assert summary.render(rendered.replace("| 3 / 4 agent-steps/s", "| stale")) == rendered
    assert summary.latest(summary.entries(rendered))[0]["figure"] == "3 / 4 agent-steps/s"  # the table's own text is not read
    assert summary.entries(SYNTHETIC)[3]["runs"] == 2 and "median of 2 (fewer than 3)" == summary._runs({"runs": 2})


def test_the_committed_table_is_what_the_generator_gives():
    text = common.BENCHMARKS_FILE.read_text()
    assert summary.render(text) == text, "BENCHMARKS.md's table is stale: run python -m warp_het.bench table"
    rows = _rows(text)
    assert len(rows) >= 10 and any("| AMD EPYC |" in row for row in rows) and any("| Intel(R) Xeon(R)" in row for row in rows)
    anchors = set(re.findall(r"\]\(#([^)]+)\)", "\n".join(rows)))
    seen: dict[str, int] = {}
    headings = {summary.slug(line.lstrip("#").strip(), seen) for line in text.splitlines() if re.match(r"#{1,6} ", line)}
    assert anchors <= headings  # every link lands on a heading


def test_the_headlines_read_from_the_committed_sections_match_their_markers():
    """`summary.headline` (what `publish` writes) reads the sections the benchmarks appended
    as the hand-written markers of those sections say."""
    text = common.BENCHMARKS_FILE.read_text()
    checked = 0
    for section in re.split(r"\n(?=## )", text)[1:]:
        found = summary.entries(section)
        if len(found) != 1 or "\nCommand: `python -m warp_het.bench " not in section or "### " in section:
            continue
        entry, title = found[0], section.splitlines()[0][3:].split(" — ")[0]
        if entry["benchmark"] == "learner" and entry["setting"] == "16 rays":
            continue  # the figure is of a rerun the text describes, not of the section's first table
        fields = summary.headline(entry["benchmark"], title, section, entry["dtype"] or "float32")
        for key in ("setting", "figure", "runs"):
            assert fields[key] == entry[key], (title, key, fields[key], entry[key])
        checked += 1
    assert checked >= 7


def test_publish_appends_a_marked_section_and_rebuilds_the_table(tmp_path, monkeypatch):
    monkeypatch.setattr(common, "machine_description", lambda: "CPU Z, 2 logical cores")
    monkeypatch.setattr(common, "cpu_model", lambda: "CPU Z")
    monkeypatch.setattr(common, "default_dtype", lambda: "float32")
    output = tmp_path / "BENCHMARKS.md"
    args = type("Args", (), {"no_write": False, "output": output})()
    common.publish(args, "sim", ["--arenas", "64,1024"], "Simulator throughput", SIM_BODY)
    common.publish(args, "floor", [], "Floor of a grid-policy update", "no table here")
    text = output.read_text()
    assert summary.render(text) == text
    (sim, floor) = summary.entries(text)
    assert sim["figure"] == "350,000 / 690,000 agent-steps/s (1 / 2 processes, 1024 arenas)" and sim["runs"] == 5
    assert (sim["cpu"], sim["dtype"], sim["setting"]) == ("CPU Z", None, "16 rays")
    assert floor["figure"] == "see the entry" and floor["dtype"] == "float32"
    rows = _rows(text)
    assert rows[0].startswith("| sim | 16 rays | CPU Z | — | ") and "| median of 5 | [Simulator throughput](#" in rows[0]
    assert "Command: `python -m warp_het.bench sim --arenas 64,1024`" in text


def test_the_table_subcommand(tmp_path):
    path = tmp_path / "BENCHMARKS.md"
    path.write_text(SYNTHETIC)
    check = [sys.executable, "-m", "warp_het.bench", "table", "--file", str(path), "--check"]
    assert subprocess.run(check, capture_output=True, text=True).returncode == 1
    assert subprocess.run(check[:-1], capture_output=True, text=True).returncode == 0
    assert subprocess.run(check, capture_output=True, text=True).returncode == 0
    assert _rows(path.read_text()) == EXPECTED_ROWS
    out = subprocess.run([sys.executable, "-m", "warp_het.bench", "table", "--help"], capture_output=True, text=True)
    assert "usage: python -m warp_het.bench table" in out.stdout and "--check" in out.stdout


def test_outside_walls_tag_the_cells_partly_outside_the_arena():
    """`bench grid-layer --outside-walls` (the retired rule's density): a robot 5 m east of the
    centre facing east sees the last 10 of its 40 rows (cells of 0.5 m) beyond x = 10 m, and only
    empty cells change, to wall."""
    import numpy as np

    from warp_het.bench.grid_layer import _paint_outside
    from warp_het.sim import presets

    config = presets.three_type(sensor="grid")
    layout = config.obs_layout
    rows = np.zeros((2, layout.width), np.float32)
    codes = layout.codes(rows)
    codes[0, 39 * 40 + 5] = 3  # a task in a cell beyond the wall keeps its tag
    state = {"robot_pos": np.array([[[5.0, 0.0], [0.0, 0.0]]], np.float32),
             "robot_heading": np.array([[0.0, 0.0]], np.float32)}
    _paint_outside(rows, layout, config, state)
    grid = layout.codes(rows).reshape(2, 40, 40)
    assert (grid[0, :30] == 0).all() and grid[0, 39, 5] == 3
    assert (grid[0, 30:] == 1).sum() == 10 * 40 - 1
    assert (grid[1] == 0).all()  # at the centre, facing along x, the 20 m grid is the 20 m arena
