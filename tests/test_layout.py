"""The architecture as docs/DESIGN.md §4 draws it, checked on the source: modules that say
their job, the learner's modules loading without warp, short kernel launches, and the public
names and commands of the README still there. The layers, what `kernels` and `rl` may import and
the absence of import circles (every import: module level, in functions, under TYPE_CHECKING) are
import-linter contracts (pyproject.toml `[tool.importlinter]`, `lint-imports` in .ci/run)."""

from __future__ import annotations

import ast
import importlib
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("warp_het", "kernels", "pipelines")
MAX_LAUNCH_ARGS = 10


def modules() -> dict[str, Path]:
    out = {}
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            parts = path.relative_to(ROOT).with_suffix("").parts
            name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
            out[name] = path
    return out


def test_every_module_says_its_job():
    """Modules are split by concept, not by a line cap; each says what it is for."""
    for name, path in modules().items():
        if path.stat().st_size:
            doc = ast.get_docstring(ast.parse(path.read_text()))
            assert doc and doc.strip(), f"{name} has no module docstring"


def test_the_learner_never_imports_warp():
    code = ("import sys; import warp_het.training.algorithm, warp_het.rl.ppo, warp_het.rl.policy, warp_het.training.runners; "
            "print('warp' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_kernel_launches_take_few_arguments():
    for name, path in modules().items():
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Call) and getattr(node.func, "attr", None) == "launch":
                for keyword in node.keywords:
                    if keyword.arg in ("inputs", "outputs") and isinstance(keyword.value, (ast.List, ast.Tuple)):
                        count = len(keyword.value.elts)
                        assert count <= MAX_LAUNCH_ARGS, f"{name}:{node.lineno}: a launch with {count} {keyword.arg}"


README_IMPORTS = (
    "from warp_het.sim import presets",
    "from warp_het.sim.arena import ArenaBatch",
    "from warp_het.training.algorithm import PPOConfig",
    "import warp_het.envs; warp_het.envs.HetArenaParallelEnv; warp_het.envs.HetArenaVectorEnv",
    "from warp_het import ArenaConfig, ArenaBatch, ENCODINGS, MODES",
)


def test_the_readme_imports_still_work():
    # One fresh interpreter for all of them (each would pay torch's and warp's import again).
    code = "\n".join(f"exec({statement!r})" for statement in README_IMPORTS)
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr[-2000:]


def test_the_readme_commands_have_help():
    for module in ("pipelines.curriculum", "pipelines.evaluate", "pipelines.compare_encodings",
                   "pipelines.curriculum_study", "pipelines.scratch_vs_curriculum", "pipelines.reproduction"):
        assert importlib.import_module(module).build_parser().format_help()
    for args in (["warp_het.bench", "--help"], ["warp_het.bench", "learning", "--help"],
                 ["warp_het.bench", "learner", "--help"]):
        out = subprocess.run([sys.executable, "-m", *args], cwd=ROOT, capture_output=True, text=True)
        assert out.returncode == 0 and "usage" in out.stdout, (args, out.stderr[-2000:])
        if args[1] == "learner":  # the subcommand's own options, not the dispatcher's
            assert "--implementations" in out.stdout and "usage: python -m warp_het.bench learner" in out.stdout
