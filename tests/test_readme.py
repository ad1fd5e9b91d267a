"""The README as a newcomer reads it: short, no dated measurements, every block runs as written
(tests/readme_blocks.py; .ci/run runs the same in a fresh venv with only the first install)."""

from __future__ import annotations

import re

import pytest
import readme_blocks

README_LINES = 200


def test_the_readme_is_a_first_read():
    text = readme_blocks.README.read_text()
    assert len(text.splitlines()) <= README_LINES
    assert not re.search(r"20\d\d-\d\d-\d\d", text), "a dated measurement belongs in BENCHMARKS.md or REPRODUCTION.md"
    assert "if __name__ == \"__main__\":" in text  # the training snippet's guard (runners start by spawn)
    for page in re.findall(r"\]\(([^)#]+)\)", text):
        assert (readme_blocks.ROOT / page).exists(), page


def test_the_blocks_the_readme_runs_and_exempts():
    found = readme_blocks.runnable()
    assert sum(1 for language, _, _ in found if language == "python") >= 4
    assert any("--preset smoke" in code for _, code, _ in found)  # the quick start is run, not exempt
    assert all("train_steps(50_000)" in code for _, code, _ in found if "train_steps" in code)
    shell = [code for language, code, _ in readme_blocks.blocks() if language == "bash"]
    assert any("pip install" in code for code in shell)  # the set-up commands, exempt
    overridden = readme_blocks.runnable("```python\nalgo.train_steps(20_000_000)\n```\n")
    assert overridden == [("python", "algo.train_steps(50_000)\n", 1)]


def _blocks():
    """The runnable blocks as test parameters: the shell ones (the quick start trains a smoke curriculum)
    in the slow tier, which .ci/run runs beside the same blocks in a fresh venv (tests/readme_blocks.py)."""
    return [pytest.param(language, code, line, id=f"{language}-line{line}",
                         marks=[pytest.mark.slow] if language == "bash" else [])
            for language, code, line in readme_blocks.runnable()]


@pytest.mark.parametrize("language, code, line", _blocks())
def test_a_readme_block_runs_as_written(language, code, line, tmp_path):
    done = readme_blocks.run_block(language, code, tmp_path)
    assert done.returncode == 0, f"README.md:{line}\n{(done.stdout + done.stderr)[-3000:]}"


def test_every_public_module_imports():
    assert readme_blocks.import_all() == []
