"""A study's cells as Ray tasks on a Ray cluster (`--ray-address ADDRESS | auto`).

`run_on_ray(study, ...)` is `Study.run`'s loop on a cluster. `connect(address)` joins a running cluster, failing in seconds with a one-line `RayUnreachable`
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

import dataclasses
import io
import socket
import time
from pathlib import Path

from warp_het.curriculum.settings import PipelineSettings
from warp_het.studies.cell import CellSkipped, cell_tags
from warp_het.studies.reports.markdown import hms
from warp_het.studies.summaries import make_summary


class RayUnreachable(ValueError):
    """No Ray cluster answers at the given address (one line naming the field `ray_address` and the address;
    the study CLI names its flag)."""


def connect(address: str, timeout_s: float = 5.0):
    """`ray` joined to the cluster at `address` ("host:port" of its head, or "auto"); raises
    RayUnreachable within about `timeout_s` when none answers."""
    try:
        import ray
    except ImportError as error:
        raise RayUnreachable("ray_address needs Ray: pip install 'warp-het[ray]'") from error
    if address != "auto":
        host, _, port = address.rpartition(":")
        if not host or not port.isdigit():
            raise RayUnreachable(f"ray_address must be host:port of a Ray head (or auto), got {address!r}")
        try:
            with socket.create_connection((host, int(port)), timeout=timeout_s):
                pass
        except OSError as error:
            raise RayUnreachable(f"ray_address {address}: no Ray head answers there "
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
            raise RayUnreachable(f"ray_address {address}: cannot join a Ray cluster "
                                 f"({str(error).splitlines()[0][:200]})") from None
    return ray


def cell_cpus(settings: PipelineSettings) -> int:
    """CPUs a cell asks Ray for: one per env runner (the learner shares them between updates)."""
    return max(1, int(settings.runners))


def train_cell(settings: PipelineSettings, tracking_uri: str, run_name: str, tags: dict, given: dict,
               start: dict | None, resume: bool, parent_run_id: str | None) -> dict:
    """The Ray task: one cell's pipeline, trained (or resumed) in this worker. Returns
    {"results": {stage: result}, "pipeline_run_id", "wall_s", "since" (its start, epoch seconds), "log":
    the tail of its output}."""
    from warp_het.curriculum.pipeline import CurriculumPipeline
    from warp_het.rl.memory import keep_freed_memory

    keep_freed_memory()  # this Ray worker is the learner's process: its entry point (warp_het.rl.memory)
    out = io.StringIO()
    t0, since = time.monotonic(), time.time()
    pipeline = CurriculumPipeline(settings, tracking_uri=tracking_uri, resume=resume, progress=False, out=out,
                                  parent_run_id=parent_run_id, run_name=run_name, given=given, start=start,
                                  tags=tags, single_run=True)
    results = pipeline.run()
    return {"results": results, "pipeline_run_id": pipeline.parent_id, "wall_s": time.monotonic() - t0,
            "since": since, "log": out.getvalue()[-4000:]}


def run_on_ray(study, by_name: dict) -> None:
    """Every cell of `study` (a `warp_het.studies.engine.Study`) as a Ray task, as many at once as
    the cluster's CPUs allow; a cell waits for the cells it starts from. Reuse, summaries and the
    report are the driver's, as in the sequential loop."""
    ray = connect(study.opts.ray_address)
    task = ray.remote(train_cell)
    pending, running = list(study.cells), {}
    try:
        while pending or running:
            progress = True
            while progress:  # submit every cell whose dependencies are done (reused ones free others)
                waiting = {c.name for c in pending} | {c.name for c, _ in running.values()}
                ready = [c for c in pending if not ({d for _, d in c.given} | {c.start} - {""}) & waiting]
                progress = bool(ready)
                for cell in ready:
                    pending.remove(cell)
                    try:
                        ref = _submit(study, task, cell, by_name)
                    except KeyboardInterrupt:
                        raise
                    except Exception as error:
                        study.record_failure(cell, error)
                        continue
                    if ref is not None:
                        running[ref] = (cell, study.sources.get(cell.name, "trained"))
            if not running:
                if pending:  # every pending cell waits for another pending one: a cycle
                    for cell in pending:
                        study.record_failure(cell, CellSkipped("waits for cells that never finish"))
                break
            done, _ = ray.wait(list(running), num_returns=1)
            for ref in done:
                cell, source = running.pop(ref)
                try:
                    out = ray.get(ref)
                except KeyboardInterrupt:
                    raise
                except Exception as error:
                    study.record_failure(cell, getattr(error, "cause", None) or error)
                    continue
                summary = make_summary(study.name, cell, out["results"], study.client, out["pipeline_run_id"],
                                       study.exp_id, source, out["wall_s"], since=out.get("since"))
                study.index.add(study.study_dir / "runs" / f"{cell.name}-{cell.key}.json", summary)
                study.summaries[cell.name] = summary
                study.say(f"[{cell.name}] {source} on Ray in {hms(out['wall_s'])}")
    except KeyboardInterrupt:
        for ref in running:
            ray.cancel(ref, force=True)
        raise

def _submit(study, task, cell, by_name: dict):
    """The cell's reused summary (returns None), or its pipeline submitted as a Ray task."""
    found = study.reused(cell)
    if found is not None:
        study.summaries[cell.name] = found
        study.say(f"[{cell.name}] {study.sources[cell.name]}")
        return None
    given, start = study.given_results(cell, by_name), study.start_result(cell, by_name)
    resumable, parent = study.unfinished_parent(cell.key) if study.opts.reuse else (False, None)
    study.sources[cell.name] = "resumed" if resumable else "trained"
    settings = dataclasses.replace(cell.settings, experiment=study.experiment,
                                   checkpoint_dir=str(Path(cell.settings.checkpoint_dir).resolve()))
    cpus = cell_cpus(settings)
    study.say(f"[{cell.name}] {'resuming' if resumable else 'submitted'} on Ray ({cpus} CPU{'s' * (cpus > 1)})")
    return task.options(num_cpus=cpus, name=cell.name).remote(
        settings, study.uri, cell.name, cell_tags(study.name, cell), given, start, resumable, parent)
