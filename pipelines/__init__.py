"""The commands (`python -m pipelines.NAME`). Importing one changes nothing: each command's
`run_main` sets its process up (`warp_het.cli.setup_process`) before `main` imports the heavy
modules (torch, Warp, MLflow)."""
