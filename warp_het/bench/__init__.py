"""Benchmarks: simulator, training and learning throughput, written to BENCHMARKS.md (`python -m warp_het.bench`)."""
