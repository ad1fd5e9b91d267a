"""Which code made a run: the commit, whether its tree was clean, and a hash of the sources that set
a run's numbers.

A run summary and its MLflow params carry `code_version()` (through `run_provenance` and
`Algorithm.execution`), so a result can be traced to the code that made it and a comparison can
tell when its runs came from different code:

- `code_hash`: sha256 over the sources that set the numbers (`NUMBER_SOURCES`: the Warp kernels,
  the simulator, the learner with its C++ first layer and build flags, the runners and the
  curriculum), read from the files this process imports, so an installed copy and a checkout of
  the same commit give the same hash. The study and benchmark code, the commands and the docs are
  left out: they judge and report numbers, they do not make them.
- `commit`, `dirty`, `diff_hash`: from the git checkout the sources live in (`git rev-parse`,
  `git status`, `git diff` with untracked files, outputs such as results/ left out); for a
  non-editable install made by `pip install git+<url>@<commit>`, the commit pip recorded
  (PEP 610 `direct_url.json`), whose tree is clean by construction; else None ("unknown").

`record()` adds what else sets the bits (library versions, the CPU's instruction-set flags, the
C++ compiler): the provenance every run records beside its dtype and threads.

Cross-cutting and pure Python (git and the compiler are run as programs where they are installed).
"""

from __future__ import annotations

import functools
import hashlib
import importlib.metadata
import importlib.util
import json
import os
import subprocess
import tarfile
from pathlib import Path

from warp_het.cpus import cpu_flags

DISTRIBUTION = "warp-het"

NUMBER_SOURCES = ("kernels", "warp_het/sim", "warp_het/rl", "warp_het/training", "warp_het/curriculum",
                  "warp_het/obs_layout.py", "warp_het/cpus.py", "warp_het/validation.py", "warp_het/shm.py")
"""The sources (relative to the folder holding the `kernels` and `warp_het` packages) whose bytes
set a run's numbers; every `.py` and `.cpp` file under a folder counts."""

OUTPUT_PATHS = ("results", "mlruns", "REPRODUCTION.md", "BENCHMARKS.md", "benchmarks")
"""What the commands write into a checkout: changes there do not make a tree dirty."""

_SUFFIXES = (".py", ".cpp")


def source_root() -> Path:
    """The folder that holds the `warp_het` and `kernels` packages this process imports (a checkout,
    or site-packages for a non-editable install); found without importing either."""
    spec = importlib.util.find_spec("warp_het")
    return Path(next(iter(spec.submodule_search_locations))).resolve().parent


def source_files(root: Path) -> list[Path]:
    """The files of `NUMBER_SOURCES` under `root`, sorted by their path relative to `root`."""
    files = []
    for name in NUMBER_SOURCES:
        path = root / name
        if path.is_file():
            files.append(path)
        elif path.is_dir():
            files += [p for p in path.rglob("*") if p.suffix in _SUFFIXES and p.is_file()
                      and "__pycache__" not in p.parts]
    return sorted(files, key=lambda p: p.relative_to(root).as_posix())


def code_hash(root: Path | None = None) -> str:
    """sha256 (hex, first 16 digits) over each number source's relative path and bytes."""
    root = source_root() if root is None else Path(root)
    digest = hashlib.sha256()
    for path in source_files(root):
        digest.update(path.relative_to(root).as_posix().encode() + b"\0" + path.read_bytes() + b"\0")
    return digest.hexdigest()[:16]


def _git(root: Path, *args: str) -> str | None:
    try:
        done = subprocess.run(["git", "-C", str(root), *args], capture_output=True, timeout=30)
    except (OSError, subprocess.SubprocessError):
        return None
    return done.stdout.decode(errors="replace") if done.returncode == 0 else None


def resolve_commit(repo: Path, rev: str) -> str:
    """The full commit id of `rev` in the git repository `repo`; ValueError naming it if there is none
    (or git is missing)."""
    found = None if not rev or rev.startswith("-") else _git(repo, "rev-parse", "--verify", "--quiet",
                                                             f"{rev}^{{commit}}")
    if not found or not found.strip():
        raise ValueError(f"unknown revision {rev!r} in {repo}")
    return found.strip()


def extract_tree(repo: Path, commit: str, dest: Path, paths: tuple[str, ...]) -> Path:
    """`paths` of `commit` (`git archive`) unpacked into the new folder `dest`; returns `dest`.
    RuntimeError with git's message if the archive cannot be made."""
    dest.mkdir(parents=True)
    archive = dest.with_name(dest.name + ".tar")
    try:
        with open(archive, "wb") as handle:
            done = subprocess.run(["git", "-C", str(repo), "archive", "--format=tar", commit, *paths], stdout=handle,
                                  stderr=subprocess.PIPE, timeout=300)
        if done.returncode != 0:
            raise RuntimeError(f"git archive {commit[:12]} failed: {done.stderr.decode(errors='replace').strip()}")
        with tarfile.open(archive) as tar:
            tar.extractall(dest, filter="data")
    finally:
        archive.unlink(missing_ok=True)
    return dest


def _excluded() -> list[str]:
    return [f":(exclude){p}" for p in OUTPUT_PATHS]


def git_state(root: Path) -> dict | None:
    """{"commit", "dirty", "diff_hash"} of the git checkout at `root`, or None where `root` is not the
    top of a checkout (site-packages, a copied tree) or git is missing. `diff_hash` (dirty trees
    only): sha256 of `git diff HEAD` and of every untracked file's name and bytes, outputs
    (`OUTPUT_PATHS`) left out."""
    top = _git(root, "rev-parse", "--show-toplevel")
    if top is None or Path(top.strip()).resolve() != root.resolve():
        return None
    commit = (_git(root, "rev-parse", "HEAD") or "").strip() or None
    status = _git(root, "status", "--porcelain", "--", ".", *_excluded())
    if commit is None or status is None:
        return None
    if not status.strip():
        return {"commit": commit, "dirty": False, "diff_hash": None}
    digest = hashlib.sha256((_git(root, "diff", "HEAD", "--binary", "--", ".", *_excluded()) or "").encode())
    untracked = _git(root, "ls-files", "--others", "--exclude-standard", "-z", "--", ".", *_excluded()) or ""
    for name in sorted(n for n in untracked.split("\0") if n):
        path = root / name
        digest.update(name.encode() + b"\0" + (path.read_bytes() if path.is_file() else b"") + b"\0")
    return {"commit": commit, "dirty": True, "diff_hash": digest.hexdigest()[:16]}


def installed_commit() -> str | None:
    """The commit pip recorded when it installed this distribution from git (PEP 610), else None."""
    try:
        text = importlib.metadata.distribution(DISTRIBUTION).read_text("direct_url.json")
    except importlib.metadata.PackageNotFoundError:
        return None
    try:
        info = json.loads(text or "{}")
    except ValueError:
        return None
    return (info.get("vcs_info") or {}).get("commit_id")


@functools.lru_cache(maxsize=1)
def code_version() -> dict:
    """{"commit", "dirty", "diff_hash", "code_hash", "installed"} of the code this process runs
    (see the module docstring). `installed`: "checkout" (a git checkout, editable or on the path),
    "git" (pip's record of a git install: clean by construction) or "unknown" (commit and tree
    state cannot be told; `code_hash` still says which sources ran). Computed once per process."""
    root = source_root()
    state = git_state(root)
    if state is not None:
        kind = "checkout"
    elif (commit := installed_commit()) is not None:
        state, kind = {"commit": commit, "dirty": False, "diff_hash": None}, "git"
    else:
        state, kind = {"commit": None, "dirty": None, "diff_hash": None}, "unknown"
    return {**state, "code_hash": code_hash(root), "installed": kind}


LIBRARIES = ("torch", "warp-lang", "numpy")
MATMUL_FLAGS = ("avx2", "fma", "avx512f", "avx512_bf16", "avx512_vnni", "amx_tile", "amx_bf16", "amx_int8")
"""The CPU flags that decide which matmul kernels (and which dtype under compute_dtype="auto") run."""


def _version(name: str) -> str | None:
    try:
        return importlib.metadata.version(name)
    except importlib.metadata.PackageNotFoundError:
        return None


def compiler() -> str:
    """The C++ compiler torch.utils.cpp_extension builds the set_cells kernel with (`$CXX`, else
    `c++`) and the first line of its `--version` ("none" where it does not run), e.g.
    "c++: c++ (Debian 12.2.0-14) 12.2.0": recorded with every run and in the kernel's cache key."""
    name = os.environ.get("CXX", "c++")
    try:
        done = subprocess.run([name, "--version"], capture_output=True, timeout=30)
    except (OSError, subprocess.SubprocessError):
        return f"{name}: none"
    lines = done.stdout.decode(errors="replace").splitlines()
    return f"{name}: {lines[0].strip() if done.returncode == 0 and lines else 'none'}"


def record() -> dict:
    """`code_version()` plus the torch, warp and numpy versions, the CPU's matmul flags
    (`MATMUL_FLAGS` it has, space-separated), a hash of all its flags and the C++ compiler."""
    flags = cpu_flags()
    return {**code_version(), **{name.removesuffix("-lang"): _version(name) for name in LIBRARIES},
            "cpu_flags": " ".join(f for f in MATMUL_FLAGS if f in flags),
            "cpu_flags_hash": hashlib.sha256(" ".join(sorted(flags)).encode()).hexdigest()[:16],
            "compiler": compiler()}
