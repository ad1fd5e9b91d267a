"""A study's cells as Ray tasks on a Ray cluster (`--ray-address ADDRESS | auto`).

`connect(address)` joins a running cluster, failing in seconds with a one-line `RayUnreachable`
naming the address (nothing answers at host:port, or `auto` finds no cluster); it never starts a
local Ray. `train_cell` is the task: one cell's `CurriculumPipeline` run in a Ray worker, asking
for the cell's CPUs (`cell_cpus`: its env runners), logging to the study's MLflow tracking
server; it returns the pipeline's results (run ids, checkpoint paths, evaluation summaries), and
the driver (`Study`, `warp_het.studies.engine`) writes the summaries and the report as on one
machine.

Where files live: a cell's checkpoints and history are written by the worker under the
study's `--checkpoint-dir` (resolved to an absolute path on the driver); a cell that starts
from another cell's checkpoint (seq, col and the control start from het) needs that folder on a
filesystem every node shares. The curves and evaluation tables of a summary are read back from
the tracking server when the worker's files are not on the driver's machine.
"""

from __future__ import annotations

import io
import socket
import time
from pathlib import Path

from warp_het.curriculum.settings import PipelineSettings


class RayUnreachable(ValueError):
    """No Ray cluster answers at the given address (one line, naming it)."""


def connect(address: str, timeout_s: float = 5.0):
    """`ray` joined to the cluster at `address` ("host:port" of its head, or "auto"); raises
    RayUnreachable within about `timeout_s` when none answers."""
    try:
        import ray
    except ImportError as error:
        raise RayUnreachable("--ray-address needs Ray: pip install 'warp-het[ray]'") from error
    if address != "auto":
        host, _, port = address.rpartition(":")
        if not host or not port.isdigit():
            raise RayUnreachable(f"--ray-address must be host:port of a Ray head (or auto), got {address!r}")
        try:
            with socket.create_connection((host, int(port)), timeout=timeout_s):
                pass
        except OSError as error:
            raise RayUnreachable(f"--ray-address {address}: no Ray head answers there "
                                 f"({error.strerror or error}); start one with `ray start --head`") from None
    if not ray.is_initialized():
        import kernels
        import warp_het

        # The workers import this checkout's code, shipped with the job, whatever the nodes have installed.
        modules = [str(Path(m.__file__).parent) for m in (warp_het, kernels)]
        try:
            ray.init(address=address, include_dashboard=False, log_to_driver=False, logging_level="ERROR",
                     runtime_env={"py_modules": modules})
        except (ConnectionError, RuntimeError, ValueError) as error:
            raise RayUnreachable(f"--ray-address {address}: cannot join a Ray cluster "
                                 f"({str(error).splitlines()[0][:200]})") from None
    return ray


def cell_cpus(settings: PipelineSettings) -> int:
    """CPUs a cell asks Ray for: one per env runner (the learner shares them between updates)."""
    return max(1, int(settings.runners))


def train_cell(settings: PipelineSettings, tracking_uri: str, run_name: str, tags: dict, given: dict,
               start: dict | None, resume: bool, parent_run_id: str | None) -> dict:
    """The Ray task: one cell's pipeline, trained (or resumed) in this worker. Returns
    {"results": {stage: result}, "pipeline_run_id", "wall_s", "log": the tail of its output}."""
    from warp_het.curriculum.pipeline import CurriculumPipeline

    out = io.StringIO()
    t0 = time.monotonic()
    pipeline = CurriculumPipeline(settings, tracking_uri=tracking_uri, resume=resume, progress=False, out=out,
                                  parent_run_id=parent_run_id, run_name=run_name, given=given, start=start,
                                  tags=tags, single_run=True)
    results = pipeline.run()
    return {"results": results, "pipeline_run_id": pipeline.parent_id, "wall_s": time.monotonic() - t0,
            "log": out.getvalue()[-4000:]}
