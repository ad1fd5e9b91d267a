"""What every benchmark shares: the machine's description and load, its parser's output options,
and `publish`: print the table, and with --write log the measurement (`warp_het.bench.summary`)."""

from __future__ import annotations

import argparse
import os
import platform
import sys
from pathlib import Path

import numpy as np

from warp_het.bench import summary
from warp_het.bench.summary import ROOT
from warp_het.cpus import cpu_model
from warp_het.options import new_parser

__all__ = ["ROOT", "bench_parser", "busy_note", "command_of", "default_dtype", "load_note", "machine_description",
           "machine_load", "publish"]


def machine_description() -> str:
    """CPU model, logical cores, memory, OS, Python and library versions."""
    cpu = cpu_model()
    memory = ""
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemTotal"):
                memory = f", {int(line.split()[1]) / 2**20:.0f} GiB RAM"
                break
    except OSError:
        pass
    import warp as wp

    versions = [f"Python {platform.python_version()}", f"warp {wp.config.version}", f"numpy {np.__version__}"]
    try:
        import torch

        versions.append(f"torch {torch.__version__}")
    except ImportError:
        pass
    return f"{cpu}, {os.cpu_count()} logical cores{memory}, {platform.system()} {platform.release()}; " + ", ".join(versions)


def load_note(start: float, end: float) -> str:
    """The 1-minute load average around a measurement: figures taken beside other work are low."""
    note = f"1-minute load average at start / end: {start:.2f} / {end:.2f} (the end value includes this benchmark)"
    if start > 1.0:
        note += "; other processes were using the cores at the start: figures are lower than on an idle machine"
    return note + "."


def machine_load() -> str:
    """1-minute load average and 10 s CPU pressure, e.g. "load 0.91, cpu pressure 3%"."""
    try:
        load = Path("/proc/loadavg").read_text().split()[0]
    except OSError:
        return "n/a"
    try:
        pressure = Path("/proc/pressure/cpu").read_text().splitlines()[0].split()[1].split("=")[1]
        return f"load {load}, cpu pressure {float(pressure):.0f}%"
    except (OSError, IndexError, ValueError):
        return f"load {load}"


def default_dtype() -> str:
    """The matmul dtype of `compute_dtype="auto"` on this machine (bfloat16 where the CPU has AMX or AVX512-BF16)."""
    from warp_het.rl.policy import bfloat16_matmul_is_fast  # torch: not for every benchmark's --help

    return "bfloat16" if bfloat16_matmul_is_fast() else "float32"


def busy_note(start: float) -> str | None:
    """The record's note where the 1-minute load average was above 1 at the start (figures taken
    beside other work are low), else None."""
    return "cores busy at the start" if start > 1.0 else None


def command_of(flag: str, argv: list[str]) -> str:
    """The command that measured, as the record keeps it: without --write, --log and --output,
    which say where the record goes, not what is measured."""
    kept, skip = [], False
    for arg in argv:
        if skip:
            skip = False
        elif arg == "--write":
            continue
        elif arg in ("--log", "--output"):
            skip = True
        elif not arg.startswith(("--log=", "--output=")):
            kept.append(arg)
    return " ".join(["python -m warp_het.bench", flag, *kept]).strip()


def bench_parser(flag: str, description: str) -> argparse.ArgumentParser:
    """The parser of `python -m warp_het.bench <flag>`, with the options every benchmark has
    (--write, --log, --output); defaults are shown in --help."""
    parser = new_parser(f"warp_het.bench {flag}".strip(), description)
    output = parser.add_argument_group("output (a benchmark prints its table and writes no file unless --write)")
    output.add_argument("--write", action="store_true",
                        help="also append this measurement's record to the benchmark log and regenerate the page "
                             "of latest figures from it")
    output.add_argument("--log", type=Path, default=summary.LOG_FILE, help="the log --write appends the record to")
    output.add_argument("--output", type=Path, default=summary.PAGE_FILE,
                        help="the page --write regenerates from the log")
    return parser


def publish(args: argparse.Namespace, flag: str, argv: list[str], title: str, body: str, headline: dict,
            load: str | None) -> dict:
    """Prints a benchmark's `body` (its markdown table and notes) and returns its record: the
    `headline` fields (setting, dtype, figure, runs; basis, note), the `load` around it, this
    machine, the command and the UTC date. With --write, appends the record to --log and
    regenerates --output from the log (`warp_het.bench.summary.append`)."""
    print(body)
    record = {"benchmark": flag, "setting": "", "date": summary.utc_now(), "cpu": cpu_model(), "dtype": None,
              "runs": None, "basis": None, "note": None, "in_table": True, "load": load,
              "command": command_of(flag, argv), "machine": machine_description(), "title": title,
              "heading": None, "output": body, "text": None, **headline}
    if "figure" not in record:
        raise ValueError(f"the headline of {flag} has no figure")
    if args.write:
        summary.append(record, args.log, args.output)
        print(f"\nlogged to {args.log}; {args.output} regenerated", file=sys.stdout)
    return record
