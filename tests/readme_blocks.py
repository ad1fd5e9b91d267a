"""Runs what the README shows, as a newcomer would: every Python block and every shell block that is
not exempt, each in a fresh process in a temporary folder, and imports every public module.

Used by tests/test_readme.py and, without pytest, by .ci/run in a fresh venv that has only the
README's first install (`python tests/readme_blocks.py`): so the README works after command 1 alone.

Exempt shell blocks (`EXEMPT`): the set-up commands (they install; the main job is a budget of
minutes), the MLflow UI (a server) and the studies (hours). The one override (`TRAIN_STEPS`): the
training snippet's `algo.train_steps(...)` budget becomes one PPO iteration; nothing else changes.
"""

from __future__ import annotations

import argparse
import importlib
import importlib.util
import os
import pkgutil
import re
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
README = ROOT / "README.md"
EXEMPT = ("pip install", "mlflow ui", "pipelines.compare_encodings", "pipelines.curriculum_study",
          "pipelines.scratch_vs_curriculum", "pipelines.paper_grid", "pipelines.type_scaling")
"""A shell block containing one of these is not run (see the module docstring)."""
TRAIN_STEPS = (re.compile(r"algo\.train_steps\([0-9_]+\)"), "algo.train_steps(50_000)")
"""The documented override: the training snippet trains one iteration instead of its budget."""
PUBLIC_PACKAGES = ("warp_het", "kernels", "pipelines")
OPTIONAL = {"warp_het.training.runners.ray_actors": "ray", "warp_het.studies.ray_cells": "ray"}
"""Modules that need an extra the first install leaves out ({module: the missing package})."""
TIMEOUT_S = 1800


def blocks(text: str | None = None) -> list[tuple[str, str, int]]:
    """(language, code, line) of every fenced block of the README, in order."""
    text = README.read_text() if text is None else text
    found = []
    for match in re.finditer(r"^```(\w*)\n(.*?)^```", text, flags=re.S | re.M):
        found.append((match.group(1), match.group(2), text[:match.start()].count("\n") + 1))
    return found


def runnable(text: str | None = None) -> list[tuple[str, str, int]]:
    """The blocks to run: Python blocks (with `TRAIN_STEPS` applied) and the non-exempt shell blocks."""
    out = []
    for language, code, line in blocks(text):
        if language == "python":
            out.append((language, TRAIN_STEPS[0].sub(TRAIN_STEPS[1], code), line))
        elif language in ("bash", "sh", "shell") and not any(word in code for word in EXEMPT):
            out.append(("bash", code, line))
    return out


def run_block(language: str, code: str, cwd: Path) -> subprocess.CompletedProcess:
    """One block in a fresh process in `cwd` (the repository is not on the path: the install is used)."""
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "MLFLOW_TRACKING_URI")}
    if language == "python":
        script = cwd / "block.py"
        script.write_text(code)
        command = [sys.executable, str(script)]
    else:
        command = ["bash", "-euo", "pipefail", "-c", code]
        env["PATH"] = f"{Path(sys.executable).parent}{os.pathsep}{env.get('PATH', '')}"
    return subprocess.run(command, cwd=cwd, env=env, capture_output=True, text=True, timeout=TIMEOUT_S)


def public_modules() -> list[str]:
    """Every module of `PUBLIC_PACKAGES` as installed (found without importing them)."""
    names = []
    for package in PUBLIC_PACKAGES:
        spec = importlib.util.find_spec(package)
        names.append(package)
        names += [m.name for m in pkgutil.walk_packages(spec.submodule_search_locations, prefix=f"{package}.")
                  if not m.name.endswith("__main__")]
    return sorted(names)


def import_all() -> list[str]:
    """Imports every public module in one fresh process; the failures (one line each), optional
    extras that are missing excepted."""
    code = ("import importlib, json, sys\nfailed = []\n"
            f"for name in {public_modules()!r}:\n"
            "    try:\n        importlib.import_module(name)\n"
            "    except ModuleNotFoundError as error:\n"
            f"        if {OPTIONAL!r}.get(name) != error.name:\n            failed.append(f'{{name}}: {{error!r}}')\n"
            "    except Exception as error:\n        failed.append(f'{name}: {error!r}')\n"
            "print(json.dumps(failed))\n")
    with tempfile.TemporaryDirectory() as cwd:
        done = subprocess.run([sys.executable, "-c", code], cwd=cwd, capture_output=True, text=True, timeout=600)
    if done.returncode != 0:
        return [f"the import process failed: {done.stderr.strip().splitlines()[-1:]}"]
    import json

    return json.loads(done.stdout.strip().splitlines()[-1])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python tests/readme_blocks.py", description=__doc__.splitlines()[0])
    parser.add_argument("--no-imports", action="store_true", help="run the blocks only")
    args = parser.parse_args(argv)
    failures = [] if args.no_imports else import_all()
    for failure in failures:
        print(f"import failed: {failure}", flush=True)
    for language, code, line in runnable():
        with tempfile.TemporaryDirectory(prefix="readme-") as cwd:
            done = run_block(language, code, Path(cwd))
        status = "ok" if done.returncode == 0 else f"FAILED (exit {done.returncode})"
        print(f"README.md:{line} {language} block: {status}", flush=True)
        if done.returncode != 0:
            failures.append(f"README.md:{line}")
            print((done.stdout + done.stderr)[-3000:], flush=True)
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
