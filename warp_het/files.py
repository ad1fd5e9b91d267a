"""Atomic file writes: a file is either its complete new content or untouched, never half-written.

Everything warp-het writes for a user (checkpoints, summaries, reports, plots, GIFs, the page
generated from the benchmark log, hold markers) goes through `atomic_path`: the content is
written to a hidden temporary file in the same directory and renamed over the target
(`os.replace` is atomic on one file system); on any error, Ctrl-C included, the temporary file
is removed.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path

__all__ = ["atomic_path", "atomic_write_bytes", "atomic_write_text"]


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike):
    """Yields a temporary path next to `path` to write to; renames it to `path` on success.

    The temporary name is hidden and ends in `.tmp` (no reader globbing `*.json` or `*.png`
    picks it up), so writers that guess the format from the name must be told it (e.g.
    `savefig(tmp, format="png")`). The new file gets a normal file's mode.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    try:
        yield Path(tmp)
        with open(tmp, "rb+") as handle:  # on disk before the rename makes it the file
            os.fsync(handle.fileno())
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes 0600
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def atomic_write_text(path: str | os.PathLike, text: str) -> Path:
    """Writes `text` (UTF-8) to `path` atomically; returns the path."""
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")
    return Path(path)


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> Path:
    """Writes `data` to `path` atomically; returns the path."""
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)
    return Path(path)
