"""Do two commits' grid sensors give the same bytes? `python -m warp_het.bench.grid_bytes REV_A REV_B [...]`.

A kernel commit that claims "same bits" (kernels/grid.py made faster, rewritten, compiled with
other flags) is only as good as the check behind it. This command checks it end to end, outside
the commit's own tests: for each revision it extracts that commit's `kernels` and `warp_het`
(`git archive REV kernels warp_het | tar -x`) into a temporary directory, runs a child Python
with `PYTHONPATH` set to that tree (the child asserts that `warp_het` and `kernels` are imported
from there, not from the editable install), builds the fixed `SCENARIOS` and saves every
scenario's grid cell codes (`ObsLayout.codes` of the tree under test: one uint8 per cell, 0 empty,
1 + t tag t) after `reset()` and after each of `STEPS` steps to an .npz. The actions are drawn
from `np.random.default_rng(SEED)`, the same for every revision. Then it compares consecutive
revisions (A vs B, B vs C, ...) or the pairs of `--pairs A:B,C:D` and prints one table: pair,
scenario, cells compared, cells differing, and a total line per pair.

Only the simulator's public API is used in the child (`presets.paper_scale`, `ArenaBatch(config,
arenas, seed=...)`, `reset()`, `step(actions)`, `config.obs_layout`), the same in every commit of
the grid-kernel series, so old trees run unchanged. Warp caches compiled kernels by content, so
each distinct kernels/grid.py compiles once (tens of seconds); stepping is a few seconds per
revision. A revision named twice (or two names of one commit) is run once.

Exit codes: 0 it ran (whatever the counts); 1 some pair differs and `--check` was given; 2 bad
input (e.g. an unknown revision: one line naming it); 3 a revision's tree could not be run (its
child's error is printed).
"""

from __future__ import annotations

import argparse
import inspect
import json
import os
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from warp_het.code_version import extract_tree, resolve_commit

SCENARIOS = tuple((f"{types}type-{mode}", types, mode) for types in (2, 3) for mode in ("het", "seq", "col"))
"""(name, types, mode) of every scenario: `presets.paper_scale(types, mode=mode)` (the 40 x 40 grid
sensor, STE encoding) for 2 and 3 types in each mode."""
ARENAS = 16
"""Arenas per scenario (16 x 12 robots = 192 grid rows per observation)."""
SEED = 11
"""`ArenaBatch` seed and the seed of the actions' `np.random.default_rng`."""
STEPS = 40
"""Decisions stepped after `reset()` (each 5 physics steps and one grid observation)."""
TREE_PATHS = ("kernels", "warp_het")
"""What is extracted from each revision: all the child imports."""
CHILD_TIMEOUT_S = 1800


class BadInput(Exception):
    """A revision or pair the command cannot use (exit code 2)."""


class ChildFailed(Exception):
    """A revision's tree could not be run (exit code 3)."""


@dataclass(frozen=True)
class Row:
    """One line of the table: `differing` of `compared` cell codes differ between two revisions."""

    pair: str
    scenario: str
    compared: int
    differing: int


def drive(tree: str, out: str, scenarios: list, arenas: int, seed: int, steps: int) -> None:
    """The child's program (sent as source with `python -c`, so it must stay self-contained: its
    imports inside it, only the simulator's stable API): asserts that `warp_het` and `kernels` come
    from `tree`, then saves to `out` one uint8 array [steps + 1, rows, cells] of grid codes per
    scenario name (after reset, then after each step)."""
    import sys
    from pathlib import Path

    import numpy as np

    import kernels.grid
    import warp_het
    from warp_het.sim import presets
    from warp_het.sim.arena import ArenaBatch

    root = Path(tree).resolve()
    for module in (warp_het, kernels.grid, presets, sys.modules["warp_het.sim.arena"]):
        where = Path(module.__file__).resolve()
        if root not in where.parents:
            raise SystemExit(f"grid_bytes child: {module.__name__} was imported from {where}, not from the tree "
                             f"under test {root}")
    saved = {}
    for name, types, mode in scenarios:
        config = presets.paper_scale(types, mode=mode)
        layout = config.obs_layout
        if not layout.packed:
            raise SystemExit(f"grid_bytes child: scenario {name} has no packed grid layout ({layout})")
        batch = ArenaBatch(config, arenas, seed=seed)
        rows = batch.rows
        actions = np.random.default_rng(seed).integers(0, 3, size=(steps, rows)).astype(np.int32)
        codes = np.empty((steps + 1, rows, layout.cells), np.uint8)
        codes[0] = layout.codes(batch.reset())
        for step in range(steps):
            obs = batch.step(actions[step])[0]
            codes[step + 1] = layout.codes(obs)
        saved[name] = codes
    np.savez_compressed(out, **saved)


def resolve(repo: Path, rev: str) -> str:
    """The full commit id of `rev` in `repo`, else BadInput naming it."""
    try:
        return resolve_commit(repo, rev)
    except ValueError as error:
        raise BadInput(str(error)) from None


def extract(repo: Path, commit: str, dest: Path) -> Path:
    """`TREE_PATHS` of `commit` unpacked into `dest` (created); ChildFailed if git cannot archive it."""
    try:
        return extract_tree(repo, commit, dest, TREE_PATHS)
    except RuntimeError as error:
        raise ChildFailed(str(error)) from None


def collect(repo: Path, commit: str, workdir: Path, label: str | None = None, scenarios=SCENARIOS,
            arenas: int = ARENAS, seed: int = SEED, steps: int = STEPS) -> dict[str, np.ndarray]:
    """`commit`'s tree extracted into `workdir / label` and run by `run_tree`; `workdir` must not
    hold a folder named `label` (default: the commit's first 12 digits)."""
    label = label or commit[:12]
    tree = extract(repo, commit, workdir / label)
    return run_tree(tree, workdir / f"{label}.npz", f"{label} ({commit[:12]})", scenarios, arenas, seed, steps)


def run_tree(tree: Path, out: Path, label: str, scenarios=SCENARIOS, arenas: int = ARENAS, seed: int = SEED,
             steps: int = STEPS) -> dict[str, np.ndarray]:
    """Runs `drive` on the source tree `tree` (holding `kernels` and `warp_het`) in a child
    `sys.executable` with PYTHONPATH and the working directory set to it, saving to `out`; returns
    {scenario: uint8 codes [steps + 1, rows, cells]}, or ChildFailed with the child's error."""
    args = {"tree": str(tree), "out": str(out), "scenarios": [list(s) for s in scenarios], "arenas": arenas,
            "seed": seed, "steps": steps}
    program = inspect.getsource(drive) + "\nimport json, sys\ndrive(**json.loads(sys.argv[1]))\n"
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(tree)] + ([env["PYTHONPATH"]] if env.get("PYTHONPATH") else []))
    try:
        done = subprocess.run([sys.executable, "-c", program, json.dumps(args)], cwd=tree, env=env,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, timeout=CHILD_TIMEOUT_S)
    except subprocess.TimeoutExpired as error:
        raise ChildFailed(f"revision {label}: the child ran past {CHILD_TIMEOUT_S} s") from error
    if done.returncode != 0 or not out.is_file():
        tail = "\n".join(done.stderr.decode(errors="replace").strip().splitlines()[-20:])
        raise ChildFailed(f"revision {label}: the child exited {done.returncode}:\n{tail}")
    with np.load(out) as data:
        return {name: data[name] for name in data.files}


def compare(a: dict[str, np.ndarray], b: dict[str, np.ndarray], pair: str = "") -> list[Row]:
    """One Row per scenario of `a` (in its order): cell codes compared and differing. The two
    must hold the same scenarios with arrays of the same shape (else ValueError naming it)."""
    if list(a) != list(b):
        raise ValueError(f"{pair}: scenarios differ: {list(a)} against {list(b)}")
    rows = []
    for name in a:
        if a[name].shape != b[name].shape:
            raise ValueError(f"{pair} {name}: shapes differ: {a[name].shape} against {b[name].shape}")
        rows.append(Row(pair, name, int(a[name].size), int(np.count_nonzero(a[name] != b[name]))))
    return rows


def table(rows: list[Row]) -> str:
    """The printed table: a line per scenario and a total line per pair."""
    lines = []
    header = ("pair", "scenario", "cells compared", "cells differing")
    body = []
    pairs = list(dict.fromkeys(row.pair for row in rows))
    for pair in pairs:
        mine = [row for row in rows if row.pair == pair]
        body += [(pair, row.scenario, f"{row.compared:,}", f"{row.differing:,}") for row in mine]
        body.append((pair, "total", f"{sum(r.compared for r in mine):,}", f"{sum(r.differing for r in mine):,}"))
    widths = [max(len(line[i]) for line in [header] + body) for i in range(4)]
    fmt = lambda line: "  ".join(cell.ljust(w) if i < 2 else cell.rjust(w)  # noqa: E731
                                 for i, (cell, w) in enumerate(zip(line, widths))).rstrip()
    lines.append(fmt(header))
    lines.append("  ".join("-" * w for w in widths))
    lines += [fmt(line) for line in body]
    return "\n".join(lines)


def parse_pairs(revisions: list[str], pairs: str | None) -> list[tuple[str, str]]:
    """The (A, B) pairs to compare: `--pairs A:B,C:D`, else consecutive revisions (BadInput when
    there are fewer than two, or both or neither are given)."""
    if pairs is not None:
        if revisions:
            raise BadInput("give revisions or --pairs, not both")
        out = []
        for item in pairs.split(","):
            parts = item.strip().split(":")
            if len(parts) != 2 or not all(parts):
                raise BadInput(f"--pairs entry {item!r} is not REV_A:REV_B")
            out.append((parts[0], parts[1]))
        return out
    if len(revisions) < 2:
        raise BadInput("give at least two revisions (or --pairs A:B,...)")
    return list(zip(revisions, revisions[1:]))


def run(pairs: list[tuple[str, str]], repo: Path, workdir: Path, scenarios=SCENARIOS, arenas: int = ARENAS,
        seed: int = SEED, steps: int = STEPS, progress=None) -> tuple[dict[str, str], list[Row]]:
    """Resolves every revision (BadInput on an unknown one, before anything runs), collects each
    distinct commit once, and compares the pairs: ({revision: commit id}, the rows of `table`)."""
    commits = {rev: resolve(repo, rev) for pair in pairs for rev in pair}
    codes: dict[str, dict[str, np.ndarray]] = {}
    for rev, commit in commits.items():
        if commit in codes:
            continue
        if progress:
            progress(f"grid_bytes: {rev} ({commit[:12]}): extracting and stepping {len(scenarios)} scenarios")
        codes[commit] = collect(repo, commit, workdir, commit[:12], scenarios, arenas, seed, steps)
    rows = []
    for a, b in pairs:
        rows += compare(codes[commits[a]], codes[commits[b]], f"{a}:{b}")
    return commits, rows


def default_repo() -> Path:
    """The checkout holding this module (for the editable install, the working tree)."""
    return Path(__file__).resolve().parents[2]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m warp_het.bench.grid_bytes",
        description="Compare the grid sensor's cell codes (bytes) produced by git revisions of this repository over "
                    f"fixed scenarios ({len(SCENARIOS)} paper_scale presets: types 2, 3 x modes het, seq, col; "
                    f"{ARENAS} arenas, seed {SEED}, reset + {STEPS} steps of seeded random actions) and print how "
                    "many cells differ per pair.",
        epilog="Exit codes: 0 ran (whatever the counts), 1 a pair differs and --check was given, 2 bad input "
               "(e.g. an unknown revision), 3 a revision's tree could not be run.")
    parser.add_argument("revisions", nargs="*", metavar="REV",
                        help="revisions compared consecutively (REV_A vs REV_B, REV_B vs REV_C, ...)")
    parser.add_argument("--pairs", metavar="A:B,C:D", help="explicit pairs to compare instead of REVs")
    parser.add_argument("--check", action="store_true", help="exit 1 if any pair differs")
    parser.add_argument("--repo", type=Path, default=None,
                        help="the git repository (default: the checkout holding this module)")
    parser.add_argument("--keep", type=Path, default=None, metavar="DIR",
                        help="extract the trees and write the .npz files into DIR (new or empty) and keep them "
                             "(default: a temporary directory, removed)")
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    progress = lambda line: print(line, file=sys.stderr, flush=True)  # noqa: E731
    try:
        pairs = parse_pairs(args.revisions, args.pairs)
        repo = (args.repo or default_repo()).resolve()
        if args.keep is not None:
            if args.keep.exists() and (not args.keep.is_dir() or any(args.keep.iterdir())):
                raise BadInput(f"--keep {args.keep} must be a new or empty folder")
            args.keep.mkdir(parents=True, exist_ok=True)
            commits, rows = run(pairs, repo, args.keep.resolve(), progress=progress)
        else:
            with tempfile.TemporaryDirectory(prefix="grid_bytes-") as workdir:
                commits, rows = run(pairs, repo, Path(workdir), progress=progress)
    except BadInput as error:
        print(f"grid_bytes: {error}", file=sys.stderr)
        return 2
    except ChildFailed as error:
        print(f"grid_bytes: {error}", file=sys.stderr)
        return 3
    print(f"scenarios: {', '.join(name for name, _, _ in SCENARIOS)} (presets.paper_scale, {ARENAS} arenas, "
          f"seed {SEED}, reset + {STEPS} steps)")
    for rev, commit in commits.items():
        print(f"revision {rev} = {commit}")
    print(table(rows))
    differing = [pair for pair in dict.fromkeys(r.pair for r in rows)
                 if any(r.differing for r in rows if r.pair == pair)]
    print(f"pairs differing: {', '.join(differing) if differing else 'none'}")
    return 1 if args.check and differing else 0


if __name__ == "__main__":
    sys.exit(main())
