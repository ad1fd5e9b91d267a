"""The benchmark log and the page generated from it: the one writer of BENCHMARKS.md.

Every measurement a benchmark takes with `--write` is one line of `benchmarks/log.jsonl`: a
JSON record with the fields of `FIELDS` (the benchmark, its setting, the UTC date, CPU, matmul
dtype, headline figure, the command, the load, the machine and everything the benchmark
printed). BENCHMARKS.md is generated from the log, never read: `python -m warp_het.bench table`
(and every `--write`) rewrites it as an introduction, the table of the latest figure per
benchmark, setting, CPU and dtype, and one section per benchmark (`READING`: what it measures,
how to read its figure, its command) listing its dated entries.

To correct an entry, edit its line of the log and run `table`; to explain a benchmark better,
edit `READING`.
"""

from __future__ import annotations

import argparse
import datetime as _dt
import fcntl
import json
import os
import re
import sys
from dataclasses import dataclass
from pathlib import Path

from warp_het.files import atomic_write_text
from warp_het.options import new_parser

__all__ = ["BENCHMARK_ORDER", "FIELDS", "LOG_FILE", "PAGE_FILE", "READING", "REQUIRED", "ROOT", "append", "latest",
           "main", "read_log", "render", "update", "utc_now"]

ROOT = Path(__file__).resolve().parents[2]
"""The repository (the log and the page live here; benchmarks run the CLIs from here)."""
LOG_NAME = "benchmarks/log.jsonl"
PAGE_NAME = "BENCHMARKS.md"
LOG_FILE = ROOT / LOG_NAME
"""The log: one JSON record per measurement, oldest first; `--write` appends to it."""
PAGE_FILE = ROOT / PAGE_NAME
"""The page generated from the log."""

FIELDS = ("benchmark", "setting", "date", "cpu", "dtype", "figure", "runs", "basis", "note", "in_table", "load",
          "command", "machine", "title", "heading", "output", "text")
"""A record's fields, in the order a line of the log writes them:

benchmark: the subcommand of `python -m warp_het.bench` (None: a measurement no subcommand makes,
  e.g. a study's wall time); setting: what of its options the figure depends on ("grid sensor");
date: UTC, ISO 8601 ("2026-12-24T08:27:41Z"; to the minute, or the day, in entries from before the log);
cpu: `warp_het.cpus.cpu_model`; dtype: the matmuls' dtype (None: no matmuls);
figure: the headline, one line; runs: how many runs the figure is the median of (None: see basis);
basis: what the figure is, where not a median ("mean of 3 seeds"); note: shown beside the figure;
in_table: whether the table of latest figures may show it (False: a variant or an entry from before
  the benchmark had its present form, kept for the record); load: the machine's load around it;
command: what made it; machine: CPU, cores, memory, OS, library versions;
title: the benchmark's title of it; heading: the heading it had on the page before the log (None since);
output: what the benchmark printed (its markdown table and notes; None: assembled by hand);
text: what a person wrote about it (the reading, reruns, caveats), markdown."""
REQUIRED = ("benchmark", "setting", "date", "cpu", "dtype", "command", "load", "machine", "figure", "runs", "note",
            "output")
"""Fields every record has (their value may be None, as FIELDS says)."""

BENCHMARK_ORDER = ("sim", "train", "learner", "learning", "grid-layer", "floor", "concurrent")
"""The subcommands of `python -m warp_het.bench`, in the order of its --help (the table's rows)."""


@dataclass(frozen=True)
class Reading:
    """A benchmark's section of the page: its title, what it measures, how to read its figure and
    the command that takes it."""
    title: str
    measures: str
    reading: str
    command: str


READING = {
    "sim": Reading(
        "Simulator throughput",
        "Random actions in the 3-type het world (Table I) with 16 sphere-cast rays, or with `--sensor grid` the "
        "40x40 grid of Table II's 8,010 inputs: agent-steps per second (robots x steps) at each arena count, in one "
        "process and in two processes that split the arenas (started together; all agent-steps over the slower "
        "one's wall time), and the time per kernel of one step.",
        "The headline is 1024 arenas, one / two processes. Two near twice one means the step scales over the "
        "cores; the kernel split says where a step goes. No policy or learner runs: `train` has them.",
        "python -m warp_het.bench sim --sensor grid --arenas 64,1024 --repeats 5"),
    "train": Reading(
        "Training throughput",
        "End-to-end PPO training (sampling + update + weight push, default settings, 3-type het) per layout: inline, "
        "1 and 2 process runners, synchronous or overlapped (`async_sampling`); `--world paper_scale` trains the "
        "8,010-input grid policy (its agent-steps are decisions of 5 physics steps) and `--grid-layers` puts "
        "first-layer methods side by side. Each figure is all agent-steps of a window of iterations over its wall "
        "time, after one warm-up iteration.",
        "The headline is process x2 sync, the default layout. The time split says what bounds it: the wait for the "
        "rollout (the simulator and the runners' inference) or the learner's update.",
        "python -m warp_het.bench train --world paper_scale --layouts process:2 --grid-layers set_cells,dense_by_tag"),
    "learner": Reading(
        "Learner update by implementation",
        "One full `Learner.update` (3 epochs x 32 minibatches of a 98,304-sample batch) per PPO implementation: "
        "`autograd` (the loss and `backward()`, the specification) and `fused` (hand-written backward passes), run "
        "interleaved after a warm-up update each; `--sensor grid` uses the 8,010-input policy on packed grid rows "
        "of real arenas.",
        "Seconds per update, lower is better. The implementations run interleaved, so a change in the load hits "
        "both: their ratio is the figure to compare between sittings.",
        "python -m warp_het.bench learner --sensor grid --repeats 3"),
    "learning": Reading(
        "Learning by sampling mode",
        "Trains het from scratch for `--steps` agent-steps per seed and mode (sync or async sampling, runners, "
        "matmul dtype, e.g. `sync:2:bfloat16`) and evaluates the final policy (1000 steps on 64 fresh arenas).",
        "The eval reward and the training reward per agent-step do not depend on the load (each mode is "
        "deterministic for its seed); agent-steps/s and the rewards per second do. Figures are means over seeds.",
        "python -m warp_het.bench learning --types 2 --seeds 3"),
    "grid-layer": Reading(
        "Grid input layer",
        "Forward + backward of the grid policy's first layer, Linear(8010, 256), on 3,072-row minibatches of packed "
        "3-type grid rows from real arenas, per `grid_layer` method at 1 and 2 torch threads, beside the float32 "
        "nn.Linear on the same rows made dense; `--outside-walls` tags the retired wall rule's extra cells.",
        "Samples/s, higher is better; the headline is the method `auto` picks on that CPU. Methods and thread "
        "counts run interleaved: compare the `vs fastest` column, not levels from different days.",
        "python -m warp_het.bench grid-layer --repeats 5"),
    "floor": Reading(
        "Floor of a grid-policy update",
        "What no first-layer method can skip in a minibatch of the 8,010-input policy: the first layer's forward "
        "and weight-gradient matmuls in bfloat16 in their fastest layouts, one write of the one-hot and the fused "
        "Adam step, and their sum over the minibatches of one update.",
        "A lower bound on the update's time: the learner's grid update (`learner --sensor grid`) against it shows "
        "what is left to gain.",
        "python -m warp_het.bench floor --repeats 9"),
    "concurrent": Reading(
        "Training jobs at once",
        "The default curriculum (`pipelines.curriculum`, 3-type, STE, 512 arenas on 2 process runners) alone, then "
        "N copies at once, each in its own directory and MLflow store; agent-steps/s from the runs' checkpoint "
        "histories (together: inside the window where every job trained).",
        "`vs one alone` above 100% means two jobs get more done than one; below, they starve each other (e.g. "
        "spinning OpenMP threads).",
        "python -m warp_het.bench concurrent --repeats 3"),
}
"""The page's section of each benchmark (its entries are listed under it)."""

OTHER = Reading(
    "Other measurements",
    "Measurements no subcommand takes (a study's wall time, before-and-after comparisons, machines side by side).",
    "Each entry's text in the log says how it was measured.", "")

INTRO = f"""# Benchmarks

<!-- Generated by `python -m warp_het.bench table` from {LOG_NAME}: edit the log (or READING in
warp_het/bench/summary.py) and run it; never edit this file by hand. -->

What the simulator, the learner and training cost on the project's CPU machines: simulator and
training throughput, the PPO update per implementation, the grid policy's first layer, learning
per agent-step and per second, and training jobs sharing a machine.

Run one with `python -m warp_het.bench BENCHMARK [options]` (`--help` lists its options): it
prints its table and changes no file. With `--write` it also appends its record to
[{LOG_NAME}]({LOG_NAME}), one JSON line per measurement (benchmark, setting, UTC date, CPU,
dtype, headline figure, command, load, machine and everything it printed), and regenerates this
page.

**Compare ratios, not levels.** These are 2-core VMs: the same code measures 2-5x apart between
sittings (other jobs on the cores, a different host under the same CPU name), so compare figures
measured in one run (the benchmarks interleave their candidates for this) and read a figure with
its load. The log keeps every measurement with its full table and notes; this page shows the
latest headline of each."""


# --------------------------------------------------------------------------- the log
def utc_now() -> str:
    """The date of a new record: UTC, ISO 8601 to the second, e.g. "2026-12-24T08:27:41Z"."""
    return _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")


def read_log(path: Path = LOG_FILE) -> list[dict]:
    """The records of the log at `path`, oldest first ([] where there is none yet)."""
    if not path.exists():
        return []
    records = []
    for number, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
        if not line.strip():
            continue
        try:
            record = json.loads(line)
        except json.JSONDecodeError as error:
            raise ValueError(f"{path}:{number}: not a JSON record ({error})") from None
        missing = [field for field in REQUIRED if field not in record]
        if missing:
            raise ValueError(f"{path}:{number}: the record has no {', '.join(missing)}")
        records.append(record)
    return records


def _line(record: dict) -> str:
    ordered = {field: record.get(field) for field in FIELDS}
    ordered.update((key, value) for key, value in record.items() if key not in ordered)
    return json.dumps(ordered, ensure_ascii=False) + "\n"


def append(record: dict, log: Path = LOG_FILE, page: Path = PAGE_FILE) -> None:
    """Appends `record` to the log (one line, one write) and regenerates the page from the log,
    holding a lock on the log so that two benchmarks finishing at once neither interleave their
    lines nor leave the page without one of them."""
    missing = [field for field in REQUIRED if field not in record]
    if missing:
        raise ValueError(f"a benchmark record needs {', '.join(missing)}")
    log.parent.mkdir(parents=True, exist_ok=True)
    with open(log, "a+b") as handle:
        fcntl.flock(handle, fcntl.LOCK_EX)
        try:
            handle.seek(0, 2)
            lead = b""
            if handle.tell():
                handle.seek(-1, 2)
                lead = b"" if handle.read(1) == b"\n" else b"\n"
            handle.write(lead + _line(record).encode("utf-8"))
            handle.flush()
            os.fsync(handle.fileno())
            update(log, page)
        finally:
            fcntl.flock(handle, fcntl.LOCK_UN)


# --------------------------------------------------------------------------- the page
def _when(record: dict) -> _dt.datetime:
    when = _dt.datetime.fromisoformat(record["date"])
    return when if when.tzinfo else when.replace(tzinfo=_dt.timezone.utc)


def _day(record: dict) -> str:
    """The record's date as the page shows it: "2026-12-24 08:27" (UTC), or the day alone."""
    return record["date"][:16].replace("T", " ").rstrip("Z")


def _rank(benchmark) -> int:
    return BENCHMARK_ORDER.index(benchmark) if benchmark in BENCHMARK_ORDER else len(BENCHMARK_ORDER)


def latest(records: list[dict]) -> list[dict]:
    """The newest record (by date, then place in the log) per benchmark, setting, CPU and dtype
    among those of a benchmark with `in_table`, in the order of BENCHMARK_ORDER, then setting,
    CPU and dtype."""
    newest: dict[tuple, tuple] = {}
    for position, record in enumerate(records):
        if record.get("benchmark") is None or record.get("in_table") is False:
            continue
        key = (record["benchmark"], record.get("setting") or "", record["cpu"], record.get("dtype") or "")
        if key not in newest or (_when(record), position) >= (_when(newest[key][1]), newest[key][0]):
            newest[key] = (position, record)
    return [newest[key][1] for key in sorted(newest, key=lambda key: (_rank(key[0]), key))]


def _runs(record: dict) -> str:
    if record.get("basis"):
        return record["basis"]
    runs = record.get("runs")
    if runs is None:
        return "see the entry"
    if runs == 1:
        return "1 run (not a median)"
    return f"median of {runs}" + ("" if runs >= 3 else " (fewer than 3)")


def _cell(text) -> str:
    return "—" if text in (None, "") else str(text).replace("|", "\\|").replace("\n", " ")


def _figure(record: dict) -> str:
    return record["figure"] + (f"; {record['note']}" if record.get("note") else "")


def _table(records: list[dict]) -> list[str]:
    lines = ["## Latest figure per benchmark, setting, CPU and dtype", "",
             "| benchmark | setting | CPU | dtype | date (UTC) | headline figure | runs |",
             "| --- | --- | --- | --- | --- | --- | --- |"]
    for record in latest(records):
        name = record["benchmark"]
        lines.append(f"| [{name}](#{_anchor(_heading(name, _reading(name)))}) | {_cell(record.get('setting'))} | "
                     f"{_cell(record['cpu'])} | {_cell(record.get('dtype'))} | {_day(record)} | "
                     f"{_cell(_figure(record))} | {_cell(_runs(record))} |")
    lines += ["", "dtype is that of the matmuls (bfloat16 where the CPU has AMX or AVX512-BF16, under "
              "`compute_dtype=\"auto\"`; — where the benchmark has none). \"AMD EPYC\" without family and model is "
              "the AVX2-only EPYC of 2026-12-17/19, another CPU than the family-26 one."]
    return lines


def _entry(record: dict, reading: Reading | None) -> str:
    """One line of a benchmark's entries: date, CPU, dtype, setting, figure, and the record's
    title where it says more than the benchmark's own ("The set_cells first layer (issue 27, ...)")."""
    where = ", ".join(_cell(part) for part in (record.get("cpu"), record.get("dtype"), record.get("setting")) if part)
    title = record.get("title") or ""
    plain = re.sub(r"^\d+ ", "", title.split(" (")[0]).lower()
    named = "" if reading is not None and plain == reading.title.lower() else f" — {_cell(title)}"
    mark = "" if record.get("in_table") is not False or record.get("benchmark") is None else " \\*"
    return f"- {_day(record)}{mark} · {where}: {_cell(_figure(record))}{named}"


def _reading(name: str) -> Reading:
    return READING.get(name) or Reading(name, "(not described yet: add it to READING)", "see its entries",
                                        f"python -m warp_het.bench {name}")


def _heading(name: str, reading: Reading) -> str:
    return f"{name}: {reading.title}"


def _anchor(heading: str) -> str:
    """GitHub's anchor of a heading: lower case, punctuation but hyphens dropped, spaces to hyphens."""
    return re.sub(r"[^\w\- ]", "", heading.strip().lower()).replace(" ", "-")


def _section(name: str | None, reading: Reading, records: list[dict]) -> list[str]:
    lines = [f"## {reading.title if name is None else _heading(name, reading)}", "", reading.measures, "",
             f"How to read it: {reading.reading}"]
    if reading.command:
        lines += ["", f"Command: `{reading.command}`"]
    mine = [record for record in records if record.get("benchmark") == name]
    if mine:
        lines += ["", "Entries, oldest first:", ""] + [_entry(record, reading if name else None) for record in mine]
    return lines


def render(records: list[dict]) -> str:
    """The page for the log's `records` (oldest first)."""
    names = list(BENCHMARK_ORDER) + sorted({record["benchmark"] for record in records
                                           if record.get("benchmark") not in (None, *BENCHMARK_ORDER)})
    lines = [INTRO, ""] + _table(records)
    lines += ["", f"Each benchmark's entries below are the records of {LOG_NAME} (every table it printed and "
              "every note written about it: find a record by its date); \\* marks an entry left out of the table "
              "above (a variant, or a measurement from before the benchmark had its present form)."]
    for name in names:
        lines += [""] + _section(name, _reading(name), records)
    if any(record.get("benchmark") is None for record in records):
        lines += [""] + _section(None, OTHER, records)
    return "\n".join(lines) + "\n"


def update(log: Path = LOG_FILE, page: Path = PAGE_FILE) -> bool:
    """Regenerates the page from the log (atomically); True if it changed."""
    new = render(read_log(log))
    old = page.read_text(encoding="utf-8") if page.exists() else None
    if new != old:
        atomic_write_text(page, new)
    return new != old


def build_parser() -> argparse.ArgumentParser:
    parser = new_parser("warp_het.bench table",
                        f"Regenerates {PAGE_NAME} from the benchmark log ({LOG_NAME}): the latest figure per "
                        "benchmark, setting, CPU and dtype, and each benchmark's section with its entries. Measures "
                        "nothing.")
    parser.add_argument("--log", type=Path, default=LOG_FILE, help="the benchmark log to read")
    parser.add_argument("--output", type=Path, default=PAGE_FILE, help="the page to write")
    parser.add_argument("--check", action="store_true",
                        help="write nothing; exit 1 if the page is not what the log gives")
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(sys.argv[1:] if argv is None else argv)
    if args.check:
        current = args.output.read_text(encoding="utf-8") if args.output.exists() else None
        stale = render(read_log(args.log)) != current
        print(f"{args.output}: {'stale: run python -m warp_het.bench table' if stale else 'up to date'}")
        return 1 if stale else 0
    changed = update(args.log, args.output)
    print(f"{args.output}: {'regenerated' if changed else 'already up to date'} from {args.log}")
    return 0
