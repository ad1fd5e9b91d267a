"""The commands (`python -m pipelines.NAME`). Importing the package sets the OpenMP environment of
the command's processes before anything loads torch (`warp_het.cpus.process_environment`)."""

from warp_het.cpus import process_environment

process_environment()
