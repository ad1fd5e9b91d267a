"""`python -m warp_het.bench BENCHMARK [options]`: one benchmark per subcommand, each with its own `--help`.

Every benchmark prints its table and writes no file; with `--write` it also appends its record
(the headline, the command, the machine, the load and the printed table) to the benchmark log and
regenerates the page of latest figures from it (`warp_het.bench.summary`); `table` only
regenerates the page.
"""

import argparse
import importlib
import sys

from warp_het.cli import run_main

BENCHMARKS = {
    "sim": ("simulator", "main", "simulator throughput: agent-steps/s per arena count, one and two processes"),
    "train": ("training", "main", "end-to-end PPO training throughput (sampling + update)"),
    "learner": ("learner", "main", "one PPO update per implementation (autograd specification vs fused)"),
    "learning": ("learning", "main", "learning per agent-step and per second by sampling mode and dtype"),
    "grid-layer": ("grid_layer", "main", "the grid policy's first layer per method, at 1 and 2 torch threads"),
    "floor": ("grid_layer", "floor_main", "the arithmetic floor of a grid-policy PPO update's minibatch"),
    "concurrent": ("concurrent", "main", "N default curricula at once against one alone"),
    "table": ("summary", "main", "regenerate the page of latest figures from the benchmark log (measures nothing)"),
}
"""subcommand: (module of warp_het.bench, its entry point, what it measures)."""


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m warp_het.bench",
                                     description="Benchmarks of warp-het, one per subcommand; each prints its table, and with --write "
                                                 "logs it and regenerates the page of latest figures.",
                                     epilog="`python -m warp_het.bench BENCHMARK --help` lists that benchmark's options.")
    commands = parser.add_subparsers(dest="benchmark", metavar="BENCHMARK", required=True)
    for name, (_, _, what) in BENCHMARKS.items():
        commands.add_parser(name, help=what, add_help=False)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    args = build_parser().parse_args(argv[:1])  # the subcommand; its own parser reads the rest
    module, entry, _ = BENCHMARKS[args.benchmark]
    return getattr(importlib.import_module(f"warp_het.bench.{module}"), entry)(argv[1:])


if __name__ == "__main__":
    run_main(main)
