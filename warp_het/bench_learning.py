"""Former command `python -m warp_het.bench_learning`, kept: it runs `warp_het.bench.learning`."""

from warp_het.bench.learning import main

if __name__ == "__main__":
    from warp_het.cli import run_main

    run_main(main)
