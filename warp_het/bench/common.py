"""What every benchmark shares: the machine's description and load, and appending a section to BENCHMARKS.md
(with its marker, and the table at the top rebuilt: `warp_het.bench.summary`)."""

from __future__ import annotations

import argparse
import datetime as _dt
import sys
import os
import platform
from pathlib import Path

import numpy as np

from warp_het.bench import summary
from warp_het.bench.summary import BENCHMARKS_FILE, ROOT
from warp_het.cpus import cpu_model
from warp_het.files import atomic_write_text
from warp_het.options import new_parser

__all__ = ["BENCHMARKS_FILE", "ROOT", "append_benchmarks", "bench_parser", "default_dtype", "load_note", "machine_description",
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


def append_benchmarks(title: str, command: str, body: str, path: Path = BENCHMARKS_FILE,
                      benchmark: str | None = None, headline: dict | None = None) -> None:
    """Appends one dated section to BENCHMARKS.md and rebuilds the table at its top (atomically).

    With `benchmark` (a subcommand of `python -m warp_het.bench`) the section carries the marker
    the table is built from: this machine's CPU and default dtype, the date, and `headline`
    (setting, figure, runs, ...; by default `summary.headline` reads them from `body`)."""
    old = path.read_text() if path.exists() else "# Benchmarks\n\nFigures measured by the benchmark scripts; newest last.\n"
    stamp = _dt.datetime.now().strftime("%Y-%m-%d %H:%M")
    mark = ""
    if benchmark is not None:
        fields = headline if headline is not None else summary.headline(benchmark, title, body, default_dtype())
        mark = summary.marker({"benchmark": benchmark, "setting": "", "cpu": cpu_model(), "dtype": default_dtype(),
                               "date": stamp, **fields}) + "\n\n"
    section = (f"\n## {title} — {stamp}\n\n{mark}Machine: {machine_description()}\n\nCommand: `{command}`\n\n{body}\n")
    atomic_write_text(path, summary.render(old.rstrip("\n") + "\n" + section))


def bench_parser(flag: str, description: str) -> argparse.ArgumentParser:
    """The parser of `python -m warp_het.bench <flag>`, with the options every benchmark has
    (--no-write, --output); defaults are shown in --help."""
    parser = new_parser(f"warp_het.bench {flag}".strip(), description)
    output = parser.add_argument_group("output")
    output.add_argument("--no-write", action="store_true", help="print only; do not append to BENCHMARKS.md")
    output.add_argument("--output", type=Path, default=BENCHMARKS_FILE, help="file to append the section to")
    return parser


def publish(args: argparse.Namespace, flag: str, argv: list[str], title: str, body: str,
            headline: dict | None = None) -> None:
    """Prints a benchmark's section and, unless --no-write, appends it to --output with the
    command that made it and its marker (`headline`, else read from `body`), and rebuilds the
    table of the latest figures at the top of --output."""
    print(body)
    if not args.no_write:
        command = " ".join(["python -m warp_het.bench", flag, *argv]).replace("  ", " ").strip()
        append_benchmarks(title, command, body, args.output, flag, headline)
        print(f"\nappended to {args.output}", file=sys.stdout)

