"""The architecture as docs/DESIGN.md §4 draws it, checked on the source: modules that say
their job, the learner's modules loading without warp, short kernel launches, the public names
of the README still there, and every command's `--help` listing that command's own options
(every module of `pipelines/`, every `python -m warp_het.bench` subcommand and the standalone
`python -m warp_het.bench.grid_bytes`; a new command without a help test fails). The layers,
what `kernels` and `rl` may import and the absence of import circles (every import: module
level, in functions, under TYPE_CHECKING) are import-linter contracts (pyproject.toml
`[tool.importlinter]`, `lint-imports` in .ci/run)."""

from __future__ import annotations

import ast
import importlib
import json
import re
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


PLACEHOLDER = re.compile(r"\b(todo|fixme|xxx|tbd|placeholder|lorem|docstring)\b", re.IGNORECASE)


def summary(path: Path) -> str | None:
    """The first paragraph of a module's docstring, whitespace collapsed; None without a docstring."""
    doc = ast.get_docstring(ast.parse(path.read_text()))
    return " ".join(doc.split("\n\n", 1)[0].split()) if doc else None


def test_every_module_says_its_job():
    """Every non-empty module opens with a summary of its job (its docstring's first paragraph): a sentence of
    five words or more ending in a full stop or question mark, no placeholder, said by no other module (two
    modules with one summary are one job split in two); a command module's summary starts with its command."""
    said_by: dict[str, str] = {}
    for name, path in modules().items():
        if not path.read_text().strip():
            continue
        text = summary(path)
        assert text, f"{name} has no module docstring"
        assert len(text.split()) >= 5 and text.endswith((".", "?")), f"{name}: its summary is no sentence: {text!r}"
        assert not PLACEHOLDER.search(text), f"{name}: a placeholder summary: {text!r}"
        assert text not in said_by, f"{name} and {said_by.get(text)} say the same job: {text!r}"
        said_by[text] = name
    for command in pipeline_commands():
        text = summary(ROOT / "pipelines" / f"{command}.py")
        assert text.startswith(f"`python -m pipelines.{command}`"), (command, text)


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


# Every command's --help ------------------------------------------------------------------------

PIPELINE_HELP: dict[str, tuple[set[str], dict[str, str]]] = {
    "compare_encodings": ({"--encodings"}, {"--types": "2,3"}),
    "curriculum": ({"--stages", "--resume", "--init-from"}, {"--stages": "het,seq,col"}),
    "curriculum_study": ({"--fine-tune"}, {"--fine-tune": "seq,col"}),
    "evaluate": ({"source", "--stage", "--greedy"}, {}),
    "judging_replay": ({"REV", "--since"}, {}),
    "paper_grid": ({"--encodings", "--require-dtype", "--scratch-types", "--reproduction-out"}, {}),
    "reproduction": ({"--out"}, {"--out": "REPRODUCTION.md", "--results-dir": "results"}),
    "scratch_vs_curriculum": (set(), {"--types": "3", "--seeds": "7"}),
    "type_scaling": (set(), {"--types": "2,3,4,5,6", "--seeds": "3"}),
}
"""pipelines.<command>: (its own arguments: listed by its --help and by no other command's but those naming them
here; the defaults its --help states, where the defaults are what sets a study apart from the others)."""

BENCH_HELP: dict[str, tuple[set[str], dict[str, str]]] = {
    "sim": ({"--budget", "--no-two", "--profile"}, {"--sensor": "rays"}),
    "train": ({"--iterations", "--layouts", "--grid-layers"}, {}),
    "learner": ({"--implementations", "--obs-dim", "--grid-layer"}, {"--minibatches": "32"}),
    "learning": ({"--modes", "--seeds"}, {}),
    "grid-layer": ({"--methods", "--no-reference", "--outside-walls"}, {}),
    "floor": (set(), {"--minibatches": "96", "--threads": "1,2"}),
    "concurrent": ({"--jobs"}, {"--steps": "het=4M,seq=2M,col=2M"}),
    "table": ({"--check"}, {}),
}
"""`python -m warp_het.bench <subcommand>`: the same, among the subcommands; every one but `table` (which measures
nothing) also lists the shared --write."""

COMMAND_MODULES = {"warp_het.bench.__main__", "warp_het.bench.grid_bytes"}
"""The modules outside pipelines/ that run as `python -m` commands, each with its help test below."""

BENCH_HELP_SCRIPT = """
import contextlib, io, json, runpy, sys

def help_of(argv):  # `python -m warp_het.bench *argv`, as the shell runs it: (exit code, stdout)
    sys.argv, out = ["warp_het.bench", *argv], io.StringIO()
    with contextlib.redirect_stdout(out):
        try:
            runpy.run_module("warp_het.bench", run_name="__main__", alter_sys=True)
            code = "returned instead of exiting"
        except SystemExit as stop:
            code = stop.code
    return code, out.getvalue()

from warp_het.bench.__main__ import BENCHMARKS
print(json.dumps({"": help_of(["--help"]), **{name: help_of([name, "--help"]) for name in BENCHMARKS}}))
"""
"""Every benchmark's --help (and the dispatcher's, under "") in one child: importing the benchmarks loads torch
and warp, and the dispatcher's `run_main` sets the process up first (`warp_het.cli.setup_process`)."""


def pipeline_commands() -> list[str]:
    return sorted(path.stem for path in (ROOT / "pipelines").glob("*.py") if path.stem != "__init__")


def help_entries(text: str) -> dict[str, str]:
    """Each argument an argparse --help lists (its option strings, a positional's name) -> its entry, whitespace
    collapsed. Entries start two spaces in; their wrapped lines are indented further."""
    entries: dict[str, str] = {}
    names: list[str] = []
    for line in text.splitlines():
        if re.match(r"  \S", line):
            invocation, *rest = re.split(r" {2,}", line.strip(), maxsplit=1)
            names = (re.findall(r"(?:^|, )(--?[\w-]+)", invocation) if invocation.startswith("-")
                     else invocation.split()[:1])
            for name in names:
                entries[name] = " ".join(rest)
        elif line.startswith("   ") and names:
            for name in names:
                entries[name] += " " + line.strip()
        else:
            names = []
    return {name: " ".join(entry.split()) for name, entry in entries.items()}


def check_helps(helps: dict[str, str], table: dict[str, tuple[set[str], dict[str, str]]], prog: str) -> None:
    """Every command of `table` has a help (and no other command has) whose usage line names it, that lists
    its own arguments, no other command's own, and states its defaults."""
    assert set(helps) == set(table), "commands without a help test, or tested but gone: " + \
        ", ".join(sorted(set(helps) ^ set(table)))
    listed = {command: help_entries(text) for command, text in helps.items()}
    for command, (own, defaults) in table.items():
        usage = f"usage: {prog}{command} "
        assert helps[command].startswith(usage), (command, helps[command][:200])
        assert own <= set(listed[command]), (command, sorted(own - set(listed[command])))
        for option, value in defaults.items():
            entry = listed[command].get(option, "")
            assert f"(default: {value})" in entry, (command, option, entry)
    for option in set().union(*(own for own, _ in table.values())):
        owners = {command for command, (own, _) in table.items() if option in own}
        listing = {command for command in table if option in listed[command]}
        assert listing == owners, f"{option} is listed by {sorted(listing)}, owned by {sorted(owners)}"


def test_every_pipeline_lists_its_own_options():
    helps = {command: importlib.import_module(f"pipelines.{command}").build_parser().format_help()
             for command in pipeline_commands()}
    check_helps(helps, PIPELINE_HELP, "python -m pipelines.")


def test_every_benchmark_lists_its_own_options():
    out = subprocess.run([sys.executable, "-c", BENCH_HELP_SCRIPT], cwd=ROOT, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr[-2000:]
    results = json.loads(out.stdout)
    for command, (code, _) in results.items():
        assert code == 0, (command, code, out.stderr[-2000:])
    dispatcher = results.pop("")[1]
    assert dispatcher.startswith("usage: python -m warp_het.bench "), dispatcher[:200]
    helps = {command: text for command, (_, text) in results.items()}
    for command in helps:  # the dispatcher names every subcommand; each one's help is its own, not the dispatcher's
        assert re.search(rf"(?m)^ +{re.escape(command)}( |$)", dispatcher), (command, dispatcher)
        assert ("--write" in help_entries(helps[command])) == (command != "table"), command
    check_helps(helps, BENCH_HELP, "python -m warp_het.bench ")


def test_grid_bytes_lists_its_own_options():
    from warp_het.bench import grid_bytes

    text = grid_bytes.build_parser().format_help()
    assert text.startswith("usage: python -m warp_het.bench.grid_bytes "), text[:200]
    assert {"REV", "--pairs", "--check", "--keep", "--repo"} <= set(help_entries(text)), help_entries(text)


MAIN_GUARDS = ("__name__ == '__main__'", "'__main__' == __name__")


def test_every_command_module_has_a_help_test():
    """A module outside pipelines/ run as `python -m` (an `if __name__ == "__main__":` at its top level) is one
    the help tests cover; the pipelines' commands are listed from their folder by the tests above."""
    found = set()
    for name, path in modules().items():
        if name.startswith("pipelines"):
            continue
        for node in ast.parse(path.read_text()).body:
            if isinstance(node, ast.If) and ast.unparse(node.test) in MAIN_GUARDS:
                found.add(name)
    assert found == COMMAND_MODULES, sorted(found ^ COMMAND_MODULES)
