"""Benchmarks: simulator, training and learning throughput, printed and, with --write, logged (`python -m warp_het.bench`)."""
