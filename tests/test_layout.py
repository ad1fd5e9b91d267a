"""The architecture as docs/DESIGN.md §4 draws it, checked on the source: modules that say
their job, no import circle, dependencies pointing one way, short kernel launches, and the
public names and commands of the README still there."""

from __future__ import annotations

import ast
import importlib
import subprocess
import sys
from pathlib import Path

import pytest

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


def imports_of(name: str, path: Path, known: set[str]) -> set[str]:
    """Project modules `name` imports at module level (imports inside functions are deferred
    on purpose — e.g. warp only where arenas are stepped — and cannot form a load-time circle)."""
    tree = ast.parse(path.read_text())
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = set()
    for node in tree.body:
        targets = []
        if isinstance(node, ast.Import):
            targets = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                base = ".".join(package.split(".")[: len(package.split(".")) - node.level + 1] + ([base] if base else []))
            targets = [base] + [f"{base}.{alias.name}" for alias in node.names]
        for target in targets:
            while target and target not in known:
                target = target.rpartition(".")[0]
            if target and target != name:
                found.add(target)
    return found


def test_every_module_says_its_job():
    """Modules are split by concept, not by a line cap; each says what it is for."""
    for name, path in modules().items():
        if path.stat().st_size:
            doc = ast.get_docstring(ast.parse(path.read_text()))
            assert doc and doc.strip(), f"{name} has no module docstring"


def test_no_import_circle():
    mods = modules()
    graph = {name: imports_of(name, path, set(mods)) for name, path in mods.items()}
    state: dict[str, int] = {}

    def visit(node, stack):
        state[node] = 1
        for nxt in graph[node]:
            # a package's __init__ importing its own submodules is how re-exports work
            if nxt.startswith(node + "."):
                continue
            if state.get(nxt) == 1:
                cycle = stack[stack.index(nxt):] + [nxt] if nxt in stack else [node, nxt]
                pytest.fail("import circle: " + " -> ".join(cycle))
            if nxt not in state:
                visit(nxt, stack + [nxt])
        state[node] = 2

    for name in graph:
        if name not in state:
            visit(name, [name])


def test_dependencies_point_one_way():
    mods = modules()
    graph = {name: imports_of(name, path, set(mods)) for name, path in mods.items()}
    for name, deps in graph.items():
        if name.startswith("kernels"):
            assert all(d.startswith("kernels") for d in deps), (name, deps)
            assert {a.name for n in ast.parse(mods[name].read_text()).body if isinstance(n, ast.Import)
                    for a in n.names} <= {"warp"}, name
        if name.startswith("warp_het.sim"):
            assert not any(d.startswith(("warp_het.rl", "warp_het.curriculum", "warp_het.studies")) for d in deps), name
        if name.startswith("warp_het.rl"):
            assert not any(d.startswith(("warp_het.curriculum", "warp_het.studies")) for d in deps), name
        if name.startswith("warp_het.curriculum"):
            assert not any(d.startswith("warp_het.studies") for d in deps), name


def test_the_learner_never_imports_warp():
    code = ("import sys; import warp_het.rl.algorithm, warp_het.rl.ppo, warp_het.rl.policy, warp_het.rl.runners; "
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
    "from warp_het.rl.algorithm import PPOConfig",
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
