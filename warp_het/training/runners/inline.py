"""The inline backend: runners in the learner's process, stepped one after the other."""

from __future__ import annotations

import traceback

import torch

from warp_het.training.runners.buffers import RolloutBuffers
from warp_het.training.runners.group import RunnerError, RunnerGroup

__all__ = ["InlineRunnerGroup"]


class InlineRunnerGroup(RunnerGroup):
    """Runners in this process, stepped one after the other."""

    backend = "inline"

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.buffers = RolloutBuffers.allocate(self.layout)
        self.runners = [self.runner_class(**self.runner_kwargs(i), buffers=self.buffers.row_view(*self.row_ranges[i]))
                        for i in range(self.num_env_runners)]

    def _call_now(self, method, args, only=None):
        ids = range(self.num_env_runners) if only is None else only
        if self.closed:
            raise RuntimeError("the runner group is closed")
        out = []
        threads = torch.get_num_threads()
        torch.set_num_threads(1)  # like a runner process: inline and process samples agree bit for bit
        try:
            for i in ids:
                try:
                    out.append(getattr(self.runners[i], method)(*args[i]))
                except Exception as error:
                    raise RunnerError(i, f"{method} raised {type(error).__name__}: {error}",
                                      traceback.format_exc()) from error
        finally:
            torch.set_num_threads(threads)
        return out

    def close(self):
        if not self.closed:
            for runner in self.runners:
                runner.close()
        super().close()
