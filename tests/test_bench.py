"""The benchmark log (benchmarks/log.jsonl) and the page generated from it (`warp_het.bench.summary`),
and what a benchmark writes: nothing, unless --write."""

from __future__ import annotations

import argparse
import datetime as dt
import hashlib
import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

from warp_het.bench import common, summary

BENCH_DIR = Path(summary.__file__).parent


def _record(**fields) -> dict:
    base = {"benchmark": "sim", "setting": "16 rays", "date": "2026-01-01T10:00:00Z", "cpu": "CPU A", "dtype": None,
            "figure": "1 / 2 agent-steps/s", "runs": 5, "basis": None, "note": None, "in_table": True,
            "load": "idle", "command": "python -m warp_het.bench sim", "machine": "CPU A, 2 logical cores",
            "title": "Simulator throughput", "heading": None, "output": "| a |\n| --- |\n| 1 |", "text": None}
    return {**base, **fields}


SYNTHETIC = [
    _record(),
    _record(figure="3 / 4 agent-steps/s"),  # the same date, later in the log: the newer
    _record(benchmark="train", setting="default world", cpu="CPU B", dtype="float32", date="2026-01-02",
            figure="9 agent-steps/s", runs=1),
    _record(benchmark="train", setting="default world", cpu="CPU B", dtype="bfloat16", date="2026-01-01T00:00Z",
            figure="10 agent-steps/s", runs=2),  # another dtype: a row of its own
    _record(date="2025-12-31T09:00:00Z", figure="older, later in the log", runs=2),
    _record(cpu="CPU B", date="2025-12-31T09:00:00Z", figure="5 agent-steps/s", runs=None, basis="3 seeds, each shown",
            note="a busy machine"),
    _record(cpu="CPU B", date="2026-02-01T00:00:00Z", figure="a variant", in_table=False),  # kept, not in the table
    _record(benchmark=None, setting="a study's wall time", cpu="CPU A", figure="2:52:53", runs=1),
]

EXPECTED_ROWS = [
    "| [sim](#sim-simulator-throughput) | 16 rays | CPU A | — | 2026-01-01 10:00 | 3 / 4 agent-steps/s | median of 5 |",
    "| [sim](#sim-simulator-throughput) | 16 rays | CPU B | — | 2025-12-31 09:00 | 5 agent-steps/s; a busy machine | "
    "3 seeds, each shown |",
    "| [train](#train-training-throughput) | default world | CPU B | bfloat16 | 2026-01-01 00:00 | 10 agent-steps/s | "
    "median of 2 (fewer than 3) |",
    "| [train](#train-training-throughput) | default world | CPU B | float32 | 2026-01-02 | 9 agent-steps/s | "
    "1 run (not a median) |",
]


def _rows(page: str) -> list[str]:
    block = page[page.index("## Latest figure"):]
    block = block[:block.index("\n\n", block.index("| --- "))]
    return [line for line in block.splitlines() if line.startswith("| [")]


def _write_log(path: Path, records: list[dict]) -> Path:
    path.write_text("".join(json.dumps(record) + "\n" for record in records))
    return path


def _digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def test_the_table_of_a_synthetic_log():
    """The newest record per benchmark, setting, CPU and dtype (the same date: the later in the
    log; a later record with an older date loses); records left out of the table and those of
    no benchmark are listed under their section, not in the table; rendering is deterministic."""
    page = summary.render(SYNTHETIC)
    assert _rows(page) == EXPECTED_ROWS
    assert page == summary.render([dict(record) for record in SYNTHETIC])
    assert page.startswith("# Benchmarks\n") and page.endswith("\n") and "\n\n\n" not in page
    assert "- 2026-02-01 00:00 \\* · CPU B, 16 rays: a variant" in page  # listed, marked, not in the table
    assert "## Other measurements" in page and "2:52:53" in page
    for name in summary.BENCHMARK_ORDER:  # every benchmark has its section, with or without entries
        assert f"## {name}: {summary.READING[name].title}\n" in page
    anchors = set(re.findall(r"\]\(#([^)]+)\)", page))
    headings = {summary._anchor(line[3:]) for line in page.splitlines() if line.startswith("## ")}
    assert anchors <= headings  # every link lands on a heading


def test_the_committed_page_is_what_the_log_gives():
    """BENCHMARKS.md is generated from benchmarks/log.jsonl, byte for byte."""
    page = summary.PAGE_FILE.read_text(encoding="utf-8")
    assert summary.render(summary.read_log()) == page, "BENCHMARKS.md is stale: run python -m warp_het.bench table"
    rows = _rows(page)
    assert len(rows) >= 10 and any("| AMD EPYC |" in row for row in rows) and any("| Intel(R) Xeon(R)" in row for row in rows)
    assert len(page.splitlines()) < 300


def test_every_record_of_the_log_has_the_required_fields():
    records = summary.read_log()
    assert len(records) >= 44
    lines = summary.LOG_FILE.read_text(encoding="utf-8").splitlines()
    assert len(lines) == len(records)  # one record per line, no blank lines
    for number, (line, record) in enumerate(zip(lines, records), 1):
        where = f"benchmarks/log.jsonl:{number}"
        assert set(summary.REQUIRED) <= set(record), where
        assert list(record)[:len(summary.FIELDS)] == list(summary.FIELDS), where  # the writer's order
        assert record["benchmark"] in (*summary.BENCHMARK_ORDER, None), where
        when = dt.datetime.fromisoformat(record["date"])
        assert when.tzinfo in (None, dt.timezone.utc) and re.fullmatch(r"\d{4}-\d\d-\d\d(T\d\d:\d\d(:\d\d)?Z)?",
                                                                       record["date"]), where
        for field in ("cpu", "figure", "load", "machine"):
            assert isinstance(record[field], str) and record[field].strip(), (where, field)
        assert isinstance(record["setting"], str) and isinstance(record["in_table"], bool), where
        assert record["runs"] is None or (isinstance(record["runs"], int) and record["runs"] >= 1), where
        assert record["dtype"] in (None, "float32", "bfloat16") or record["benchmark"] is None, where
        if record["benchmark"] is not None:
            assert record["command"] and (record["output"] or record["text"]), where
        assert "<!-- bench:" not in line, where  # no markdown markers: the log is the data


def test_only_the_writer_names_the_page_and_nothing_parses_markdown():
    for path in sorted(BENCH_DIR.glob("*.py")):
        text = path.read_text(encoding="utf-8")
        if path.name != "summary.py":
            assert "BENCHMARKS.md" not in text, path.name
        assert "<!-- bench" not in text and "MARKER" not in text, path.name


def test_publish_prints_and_writes_only_with_write(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(common, "machine_description", lambda: "CPU Z, 2 logical cores")
    monkeypatch.setattr(common, "cpu_model", lambda: "CPU Z")
    log, page = tmp_path / "benchmarks" / "log.jsonl", tmp_path / "BENCHMARKS.md"
    headline = {"setting": "16 rays", "figure": "350,000 / 690,000 agent-steps/s (1 / 2 processes, 1024 arenas)",
                "runs": 5, "note": None}
    argv = ["--arenas", "64,1024", "--log", str(log), "--output", str(page)]
    quiet = common.publish(argparse.Namespace(write=False, log=log, output=page), "sim", argv, "Simulator throughput",
                           "| table |", headline, "load 0.2")
    assert "| table |" in capsys.readouterr().out and not log.exists() and not page.exists()
    written = common.publish(argparse.Namespace(write=True, log=log, output=page), "sim", ["--write", *argv],
                             "Simulator throughput", "| table |", headline, "load 0.2")
    (record,) = summary.read_log(log)
    assert record == written and record["command"] == "python -m warp_het.bench sim --arenas 64,1024"
    assert {key: record[key] for key in quiet if key != "date"} == {key: quiet[key] for key in quiet if key != "date"}
    assert (record["cpu"], record["machine"], record["output"], record["load"]) == (
        "CPU Z", "CPU Z, 2 logical cores", "| table |", "load 0.2")
    assert re.fullmatch(r"\d{4}-\d\d-\d\dT\d\d:\d\d:\d\dZ", record["date"]) and record["in_table"] is True
    assert page.read_text() == summary.render([record])
    log.write_text(log.read_text().rstrip("\n"))  # a log without its last newline still gets whole lines
    common.publish(argparse.Namespace(write=True, log=log, output=page), "sim", argv, "Simulator throughput",
                   "| table |", headline, "load 0.2")
    assert len(summary.read_log(log)) == 2 and len(log.read_text().splitlines()) == 2


def test_a_benchmark_changes_no_file_unless_asked(tmp_path, monkeypatch):
    """`floor` at a tiny size: without --write the log and the page (temporary copies standing in
    for the committed ones as the defaults) are untouched; with --write the log gains exactly one
    record and the page is regenerated from it. The committed files are never touched."""
    from warp_het.bench import grid_layer

    committed = {path: _digest(path) for path in (summary.LOG_FILE, summary.PAGE_FILE)}
    log, page = tmp_path / "log.jsonl", tmp_path / "BENCHMARKS.md"
    log.write_bytes(summary.LOG_FILE.read_bytes())
    page.write_bytes(summary.PAGE_FILE.read_bytes())
    monkeypatch.setattr(summary, "LOG_FILE", log)
    monkeypatch.setattr(summary, "PAGE_FILE", page)
    before = {path: (path.read_bytes(), path.stat().st_mtime_ns) for path in (log, page)}
    tiny = ["--threads", "1", "--repeats", "1", "--samples", "64", "--minibatches", "2"]
    assert grid_layer.floor_main(tiny) == 0
    assert {path: (path.read_bytes(), path.stat().st_mtime_ns) for path in (log, page)} == before
    assert grid_layer.floor_main([*tiny, "--write"]) == 0
    old_lines, new_lines = before[log][0].decode().splitlines(), log.read_text().splitlines()
    assert new_lines[:-1] == old_lines and len(new_lines) == len(old_lines) + 1
    record = json.loads(new_lines[-1])
    assert record["benchmark"] == "floor" and record["command"] == "python -m warp_het.bench floor " + " ".join(tiny)
    assert record["figure"].endswith("per update of 2 minibatches (1 thread)") and record["runs"] == 3
    assert "| x 2 minibatches (one update) |" in record["output"] and "load average" in record["load"]
    assert page.read_text() == summary.render(summary.read_log(log))
    assert {path: _digest(path) for path in committed} == committed


def test_the_headlines_the_benchmarks_give(monkeypatch):
    """Each benchmark makes its record's headline from what it measured (no table is read back)."""
    import torch

    from warp_het.bench import concurrent, grid_layer, simulator, training

    rows = [{"arenas": 64, "one": 300_000.0, "two": 500_000.0}, {"arenas": 1024, "one": 350_000.0, "two": 690_000.4}]
    assert simulator.headline(rows, "grid", 5) == {
        "setting": "grid sensor", "dtype": None, "runs": 5,
        "figure": "350,000 / 690,000 agent-steps/s (1 / 2 processes, 1024 arenas)"}
    assert simulator.headline([{"arenas": 1, "one": 4.0, "two": None}], "rays", 1)["figure"] == \
        "4 agent-steps/s (1 process, 1 arenas)"
    rates = {("set_cells", 1): [90.0, 92.0, 94.0], ("set_cells", 2): [160.0, 165.0, 170.0],
             ("dense_by_tag", 1): [50.0] * 3, ("dense_by_tag", 2): [80.0] * 3}
    layer = grid_layer.headline(rates, torch.bfloat16, True, 3)
    assert layer["figure"] == "92 / 165 samples/s (1 / 2 threads, set_cells)" and layer["dtype"] == "float32"
    assert layer["setting"] == "outside walls (the retired rule's density)"
    floor = grid_layer.floor_headline({1: {"a": 30.0, "b": 4.375}, 2: {"a": 16.0}}, 96, 9)
    assert floor["figure"] == "3.30 s / 1.54 s per update of 96 minibatches (1 / 2 threads)"
    monkeypatch.setattr(training, "default_dtype", lambda: "bfloat16")
    row = {"backend": "process", "runners": 2, "mode": "sync", "agent_steps_per_s": 33_074.2}
    trained = training.headline([{**row, "runners": 1, "grid_layer": "set_cells"},
                                 {**row, "grid_layer": "dense (float32)"}], "paper_scale", 2, 3)
    assert trained == {"setting": "paper_scale world, 2-type", "dtype": "float32", "runs": 3,
                       "figure": "33,074 agent-steps/s (process x2 sync, first layer dense (float32))"}
    monkeypatch.setattr(concurrent, "default_dtype", lambda: "bfloat16")
    jobs = concurrent.headline(210_470.0, 253_881.0, 2, concurrent.DEFAULT_STEPS, 3)
    assert jobs["figure"] == "253,881 agent-steps/s for 2 jobs together, 121% of one alone (210,470)"
    assert jobs["setting"] == "" and concurrent.headline(1.0, 2.0, 3, "het=4M", 1)["setting"] == "3 jobs, steps het=4M"


def test_every_benchmark_prints_by_default_and_writes_with_write():
    parser = common.bench_parser("sim", "test")
    args = parser.parse_args([])
    assert (args.write, args.log, args.output) == (False, summary.LOG_FILE, summary.PAGE_FILE)
    assert parser.parse_args(["--write"]).write and not parser.parse_args([]).write
    text = parser.format_help()
    assert "--write" in text and "--no-write" not in text
    assert common.command_of("grid-layer", ["--repeats", "5", "--write", "--log", "x", "--output=y"]) == \
        "python -m warp_het.bench grid-layer --repeats 5"


def test_the_table_subcommand(tmp_path):
    log, page = _write_log(tmp_path / "log.jsonl", SYNTHETIC), tmp_path / "BENCHMARKS.md"
    check = [sys.executable, "-m", "warp_het.bench", "table", "--log", str(log), "--output", str(page), "--check"]
    assert subprocess.run(check, capture_output=True, text=True).returncode == 1 and not page.exists()
    assert subprocess.run(check[:-1], capture_output=True, text=True).returncode == 0
    assert subprocess.run(check, capture_output=True, text=True).returncode == 0
    assert _rows(page.read_text()) == EXPECTED_ROWS
    page.write_text(page.read_text().replace("3 / 4 agent-steps/s", "edited by hand"))
    assert subprocess.run(check, capture_output=True, text=True).returncode == 1
    out = subprocess.run([sys.executable, "-m", "warp_het.bench", "table", "--help"], capture_output=True, text=True)
    assert "usage: python -m warp_het.bench table" in out.stdout and "--check" in out.stdout


def test_a_bad_log_line_names_its_place(tmp_path):
    log = tmp_path / "log.jsonl"
    log.write_text(json.dumps(_record()) + "\n{not json\n")
    with pytest.raises(ValueError, match=r"log.jsonl:2: not a JSON record"):
        summary.read_log(log)
    log.write_text(json.dumps({"benchmark": "sim"}) + "\n")
    with pytest.raises(ValueError, match=r"log.jsonl:1: the record has no setting"):
        summary.read_log(log)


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
