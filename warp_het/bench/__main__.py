"""`python -m warp_het.bench`: the simulator benchmark; `--train`, `--learner`, `--learning`, `--grid-layer`, `--concurrent` pick the others."""

from warp_het.bench.simulator import main
from warp_het.cli import run_main

run_main(main)
