"""Importing the project changes nothing outside it: every module of `warp_het`, `kernels` and
`pipelines` imported in a fresh interpreter leaves the environment, the file behind fd 2 and Warp's
log level as they were and Warp not started; the commands set their process up in one call
(`warp_het.cli.setup_process`) instead."""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

CHECK = r"""
import importlib, importlib.util, json, os, pkgutil, sys
# third-party packages first: what they do on import is theirs, not ours
for name in ("numpy", "torch", "warp", "gymnasium", "pettingzoo", "mlflow", "scipy", "matplotlib", "tqdm", "PIL", "ray"):
    try:
        importlib.import_module(name)
    except ImportError:
        pass
import warp as wp
from warp._src import context
env, fd2, level = dict(os.environ), os.readlink("/proc/self/fd/2"), wp.config.log_level
started = context.runtime is not None
names = []
for package in ("kernels", "warp_het", "pipelines"):
    names.append(package)
    names += [m.name for m in pkgutil.walk_packages(importlib.util.find_spec(package).submodule_search_locations,
                                                    prefix=package + ".") if not m.name.endswith("__main__")]
for name in sorted(names):
    importlib.import_module(name)
changed = sorted(k for k in set(env) | set(os.environ) if env.get(k) != os.environ.get(k))
print(json.dumps({"modules": len(names), "env": changed, "fd2": [fd2, os.readlink("/proc/self/fd/2")],
                  "level": [level, wp.config.log_level], "started": [started, context.runtime is not None]}))
"""


def test_importing_every_module_changes_nothing():
    with tempfile.TemporaryDirectory() as cwd:
        done = subprocess.run([sys.executable, "-c", CHECK], cwd=cwd, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    found = json.loads(done.stdout.strip().splitlines()[-1])
    assert found["modules"] > 100
    assert found["env"] == [], found["env"]
    assert found["fd2"][0] == found["fd2"][1]
    assert found["level"][0] == found["level"][1]
    assert found["started"] == [False, False]


def test_setup_process_does_it_all_in_one_call():
    code = ("import os, sys, warp as wp; from warp._src import context; from warp_het.cli import setup_process; "
            "before = 'torch' in sys.modules; setup_process(); "
            "print(os.environ['GOMP_SPINCOUNT'], before, context.runtime is not None, wp.config.log_level == wp.LOG_WARNING)")
    env = {"PATH": "/usr/bin:/bin", "HOME": str(Path.home())}
    done = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    assert done.stdout.split() == ["1000", "False", "True", "True"]
    assert "Warp CUDA warning" not in done.stderr
