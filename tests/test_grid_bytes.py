"""The grid-bytes comparison of git revisions (`warp_het.bench.grid_bytes`)."""

from __future__ import annotations

import shutil
import subprocess

import numpy as np
import pytest

from warp_het.bench import grid_bytes
from warp_het.sim import presets


def _repo():
    """The checkout holding the module, or skip when git or the checkout is missing."""
    if shutil.which("git") is None:
        pytest.skip("git is not installed")
    repo = grid_bytes.default_repo()
    done = subprocess.run(["git", "-C", str(repo), "rev-parse", "--verify", "HEAD^{commit}"], capture_output=True)
    if done.returncode != 0:
        pytest.skip(f"{repo} is not a git checkout with a HEAD commit")
    return repo


def test_head_against_head_gives_the_same_bytes(tmp_path):
    """HEAD's tree run twice through the real child process (two extractions, two processes):
    every cell code agrees, and the codes are real grid observations (walls, robots, tasks set)."""
    repo = _repo()
    commit = grid_bytes.resolve(repo, "HEAD")
    scenarios = (grid_bytes.SCENARIOS[0], grid_bytes.SCENARIOS[-1])  # 2-type het, 3-type col
    runs = [grid_bytes.collect(repo, commit, tmp_path, label, scenarios, arenas=2, steps=3) for label in ("a", "b")]
    for name, types, _ in scenarios:
        codes = runs[0][name]
        assert codes.shape == (4, 2 * 12, 40 * 40) and codes.dtype == np.uint8
        assert 0 < np.count_nonzero(codes) < codes.size
        assert codes.max() <= presets.paper_scale(types).obs_layout.tags  # 0 empty, 1 + tag t
    rows = grid_bytes.compare(*runs, pair="HEAD:HEAD")
    assert [row.scenario for row in rows] == [name for name, _, _ in scenarios]
    assert all(row.compared == 4 * 24 * 1600 and row.differing == 0 for row in rows)
    assert "total" in grid_bytes.table(rows)


def test_compare_counts_flipped_cells():
    rng = np.random.default_rng(0)
    a = {"x": rng.integers(0, 5, size=(3, 4, 50), dtype=np.uint8), "y": np.zeros((2, 2, 10), np.uint8)}
    b = {name: codes.copy() for name, codes in a.items()}
    flat = b["x"].reshape(-1)
    flipped = rng.choice(flat.size, size=7, replace=False)
    flat[flipped] = (flat[flipped] + 1 + rng.integers(0, 4, size=7)) % 5  # a different code, never the same
    rows = grid_bytes.compare(a, b, "A:B")
    assert [(r.scenario, r.compared, r.differing) for r in rows] == [("x", 600, 7), ("y", 40, 0)]
    assert grid_bytes.compare(a, a)[0].differing == 0
    with pytest.raises(ValueError, match="shapes differ"):
        grid_bytes.compare(a, {"x": a["x"][:1], "y": a["y"]})
    with pytest.raises(ValueError, match="scenarios differ"):
        grid_bytes.compare(a, {"x": a["x"]})
    text = grid_bytes.table(rows)
    assert text.splitlines()[-1].split() == ["A:B", "total", "640", "7"]


def test_unknown_revision_exits_2_naming_it(tmp_path, capsys):
    _repo()
    assert grid_bytes.main(["HEAD", "no-such-revision-xyz", "--keep", str(tmp_path / "work")]) == 2
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and "no-such-revision-xyz" in lines[0] and "Traceback" not in captured.err
    assert captured.out == ""
    assert not any((tmp_path / "work").iterdir())  # nothing was extracted: revisions resolve first


def test_bad_pairs_and_too_few_revisions_exit_2(capsys):
    assert grid_bytes.main(["HEAD"]) == 2
    assert grid_bytes.main(["--pairs", "HEAD"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and "at least two" in err[0] and "REV_A:REV_B" in err[1]


def test_a_changed_kernel_is_seen(tmp_path):
    """The check has teeth: HEAD's tree with the discs' radius in kernels/grid.py 2% larger gives
    differing cells against HEAD's tree (a kernel of its own: one short compile, then cached)."""
    repo = _repo()
    commit = grid_bytes.resolve(repo, "HEAD")
    scenarios = grid_bytes.SCENARIOS[:1]
    base = grid_bytes.collect(repo, commit, tmp_path, "base", scenarios, arenas=2, steps=3)
    tree = grid_bytes.extract(repo, commit, tmp_path / "mutant")
    source = tree / "kernels" / "grid.py"
    text = source.read_text()
    if text.count("            q = th[2]\n") != 1:
        pytest.fail("kernels/grid.py no longer reads a disc's radius as `q = th[2]`: update the mutation")
    source.write_text(text.replace("            q = th[2]\n", "            q = th[2] * 1.02\n"))
    mutant = grid_bytes.run_tree(tree, tmp_path / "mutant.npz", "mutant", scenarios, arenas=2, steps=3)
    (row,) = grid_bytes.compare(base, mutant)
    assert 0 < row.differing < row.compared


def test_check_exits_1_only_when_a_pair_differs(monkeypatch, capsys):
    def fake_run(pairs, repo, workdir, progress=None):
        return ({"A": "a" * 40, "B": "b" * 40}, [grid_bytes.Row("A:B", "x", 10, 3), grid_bytes.Row("B:A", "x", 10, 0)])

    monkeypatch.setattr(grid_bytes, "run", fake_run)
    assert grid_bytes.main(["A", "B"]) == 0
    assert grid_bytes.main(["A", "B", "--check"]) == 1
    assert "pairs differing: A:B" in capsys.readouterr().out
