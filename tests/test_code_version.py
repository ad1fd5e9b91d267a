"""What traces a run to its code (`warp_het.code_version`): the code hash of the number sources, the
commit and tree state of a git checkout, pip's record of a git install, and where they are logged."""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import pytest

from warp_het import code_version
from warp_het.code_version import NUMBER_SOURCES

ROOT = Path(__file__).resolve().parents[1]

pytestmark = pytest.mark.skipif(shutil.which("git") is None, reason="needs git")


def git(root: Path, *args: str) -> str:
    return subprocess.run(["git", "-C", str(root), *args], check=True, capture_output=True, text=True).stdout


def make_checkout(tmp_path: Path) -> Path:
    """A git checkout holding this repository's number sources, one README and a results/ folder,
    committed."""
    root = tmp_path / "repo"
    root.mkdir()
    for name in NUMBER_SOURCES:
        source = ROOT / name
        if source.is_dir():
            shutil.copytree(source, root / name, ignore=shutil.ignore_patterns("__pycache__"))
        else:
            (root / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy(source, root / name)
    (root / "README.md").write_text("readme\n")
    (root / "results").mkdir()
    (root / "results" / "a.json").write_text("{}\n")
    git(root, "init", "-q")
    git(root, "-c", "user.name=t", "-c", "user.email=t@t", "add", "-A")
    git(root, "-c", "user.name=t", "-c", "user.email=t@t", "commit", "-qm", "start")
    return root


def test_code_hash_follows_the_number_sources_only(tmp_path):
    root = make_checkout(tmp_path)
    first = code_version.code_hash(root)
    assert first == code_version.code_hash(ROOT)  # the same sources hash alike wherever they lie
    assert len(first) == 16 and int(first, 16) >= 0
    (root / "README.md").write_text("other\n")
    (root / "warp_het" / "rl" / "notes.txt").write_text("not a source\n")
    assert code_version.code_hash(root) == first
    cpp = root / "warp_het" / "rl" / "grid_sparse.cpp"
    cpp.write_bytes(cpp.read_bytes() + b"\n")
    assert code_version.code_hash(root) != first  # the C++ first layer counts
    cpp.write_bytes(cpp.read_bytes()[:-1])
    assert code_version.code_hash(root) == first
    flags = root / "warp_het" / "rl" / "grid_sparse.py"
    flags.write_text(flags.read_text().replace('"-O3"', '"-O2"'))
    assert code_version.code_hash(root) != first  # and its build flags
    flags.write_text(flags.read_text().replace('"-O2"', '"-O3"'))
    (root / "kernels" / "extra.py").write_text("x = 1\n")
    assert code_version.code_hash(root) != first  # a new kernel file counts


def test_git_state_of_clean_dirty_and_untracked_trees(tmp_path):
    root = make_checkout(tmp_path)
    head = git(root, "rev-parse", "HEAD").strip()
    assert code_version.git_state(root) == {"commit": head, "dirty": False, "diff_hash": None}
    (root / "results" / "a.json").write_text('{"new": 1}\n')  # outputs leave the tree clean
    (root / "results" / "b.json").write_text("{}\n")
    assert code_version.git_state(root)["dirty"] is False
    motion = root / "kernels" / "motion.py"
    motion.write_text(motion.read_text() + "# changed\n")
    dirty = code_version.git_state(root)
    assert dirty["commit"] == head and dirty["dirty"] is True and len(dirty["diff_hash"]) == 16
    motion.write_text(motion.read_text() + "# changed again\n")
    assert code_version.git_state(root)["diff_hash"] != dirty["diff_hash"]  # the hash is of the diff
    git(root, "checkout", "-q", "--", "kernels/motion.py")
    (root / "kernels" / "new.py").write_text("y = 2\n")  # an untracked source makes it dirty too
    untracked = code_version.git_state(root)
    assert untracked["dirty"] is True
    (root / "kernels" / "new.py").write_text("y = 3\n")
    assert code_version.git_state(root)["diff_hash"] != untracked["diff_hash"]


def test_git_state_is_none_outside_the_top_of_a_checkout(tmp_path):
    root = make_checkout(tmp_path)
    assert code_version.git_state(root / "kernels") is None  # inside a checkout, not its top
    plain = tmp_path / "plain"
    plain.mkdir()
    assert code_version.git_state(plain) is None


def test_installed_commit_reads_pips_record(monkeypatch):
    class Dist:
        def __init__(self, text):
            self.text = text

        def read_text(self, name):
            assert name == "direct_url.json"
            return self.text

    record = {"url": "file:///src/warp-het", "vcs_info": {"vcs": "git", "commit_id": "a" * 40}}
    monkeypatch.setattr(code_version.importlib.metadata, "distribution", lambda name: Dist(json.dumps(record)))
    assert code_version.installed_commit() == "a" * 40
    editable = {"url": "file:///src/warp-het", "dir_info": {"editable": True}}
    monkeypatch.setattr(code_version.importlib.metadata, "distribution", lambda name: Dist(json.dumps(editable)))
    assert code_version.installed_commit() is None


def test_code_version_of_this_process():
    found = code_version.code_version()
    assert found["code_hash"] == code_version.code_hash(ROOT)
    assert found["installed"] in ("checkout", "git", "unknown")
    if found["installed"] == "checkout":
        assert found["commit"] == git(ROOT, "rev-parse", "HEAD").strip()
        assert isinstance(found["dirty"], bool) and (found["diff_hash"] is None) == (not found["dirty"])
    record = code_version.record()
    assert set(record) >= {"commit", "dirty", "diff_hash", "code_hash", "torch", "warp", "numpy", "cpu_flags",
                           "cpu_flags_hash", "compiler"}
    assert set(record["cpu_flags"].split()) <= set(code_version.MATMUL_FLAGS)
