"""Warp's start on a CPU-only machine: no CUDA-driver notice, every other line it prints kept."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import warp as wp

from warp_het.sim import model

ROOT = Path(__file__).resolve().parent.parent


def test_the_cuda_notice_is_dropped_and_other_lines_are_kept(monkeypatch, capfd):
    def noisy_init():  # what the native library does: fprintf to file descriptor 2
        os.write(2, f"{model.CUDA_NOTICE}. GPU execution will not be available.\nsomething else Warp says\n".encode())

    monkeypatch.setattr(wp, "init", noisy_init)
    monkeypatch.setattr(model, "_started", [])  # as in a process where Warp has not started
    model.init_warp_on_cpu()
    err = capfd.readouterr().err
    assert model.CUDA_NOTICE not in err and err == "something else Warp says\n"


def test_a_batch_starts_without_the_notice():
    code = ("from warp_het.sim import presets; from warp_het.sim.arena import ArenaBatch; "
            "b = ArenaBatch(presets.three_type(), arena_count=2, seed=0); b.reset(); print('stepped')")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0 and out.stdout == "stepped\n", out.stderr[-2000:]
    assert "Warp CUDA warning" not in out.stderr
