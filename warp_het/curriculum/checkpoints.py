"""Checkpoint sets of a stage: the algorithm's checkpoint with its companion files, written
atomically as one set, checksummed, the last two kept.

A set is a folder `<stage dir>/set-<iteration>/` holding `checkpoint.pt` (`Algorithm.save`),
`history.json` (the training metrics up to that iteration), optionally `evaluation.json` (the
stage's final evaluation table), and `manifest.json` (size and SHA-256 of each file). It is
written in a hidden temporary folder and renamed into place only when complete, so a crash, a
full disk or a signal mid-write never leaves a half-written set under a set's name.

On resume, `latest_intact()` checks the sets newest first; a damaged one (a file missing, cut
short or changed, the manifest unreadable) is reported by name with what is wrong, and the one
before it is used. With no intact set the stage starts again (the caller says so).
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import shutil
from dataclasses import dataclass
from pathlib import Path

MANIFEST = "manifest.json"
FORMAT = "warp-het-checkpoint-set/1"
KEEP = 2
_SET = re.compile(r"^set-(\d{9})$")


class DamagedCheckpoint(ValueError):
    """A checkpoint set or file that does not match its manifest; the message names it."""


def sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for chunk in iter(lambda: handle.read(1 << 20), b""):
            digest.update(chunk)
    return digest.hexdigest()


@dataclass(frozen=True)
class CheckpointSet:
    path: Path
    iteration: int

    @property
    def checkpoint(self) -> Path:
        return self.path / "checkpoint.pt"

    @property
    def history(self) -> Path:
        return self.path / "history.json"

    @property
    def evaluation(self) -> Path:
        return self.path / "evaluation.json"

    def load_history(self) -> list[dict]:
        return json.loads(self.history.read_text())


def verify(path: Path) -> dict:
    """The manifest of the set at `path` after checking every file; raises DamagedCheckpoint."""
    path = Path(path)
    try:
        manifest = json.loads((path / MANIFEST).read_text())
        files = manifest["files"]
        if manifest.get("format") != FORMAT or not isinstance(files, dict):
            raise ValueError(f"format {manifest.get('format')!r}, expected {FORMAT!r}")
    except FileNotFoundError:
        raise DamagedCheckpoint(f"{path / MANIFEST}: missing") from None
    except (ValueError, KeyError, TypeError) as error:
        raise DamagedCheckpoint(f"{path / MANIFEST}: unreadable ({error})") from None
    for name, entry in files.items():
        file = path / name
        if not file.is_file():
            raise DamagedCheckpoint(f"{file}: missing")
        size = file.stat().st_size
        if size != entry["size"]:
            raise DamagedCheckpoint(f"{file}: {size} bytes, the manifest says {entry['size']} (cut short or changed)")
        if sha256(file) != entry["sha256"]:
            raise DamagedCheckpoint(f"{file}: SHA-256 does not match the manifest (changed or corrupted)")
    return manifest


def verify_file(file: str | os.PathLike) -> None:
    """Checks a file of a set against its set's manifest (a file outside any set: only that it
    exists); raises FileNotFoundError or DamagedCheckpoint naming it."""
    file = Path(file)
    if not file.is_file():
        raise FileNotFoundError(f"checkpoint not found: {file}")
    if (file.parent / MANIFEST).exists() or _SET.match(file.parent.name):
        manifest = verify(file.parent)
        if file.name not in manifest["files"]:
            raise DamagedCheckpoint(f"{file}: not listed in {file.parent / MANIFEST}")


class CheckpointStore:
    """The checkpoint sets of one stage in `directory`."""

    def __init__(self, directory: str | os.PathLike, keep: int = KEEP):
        self.directory = Path(directory)
        self.keep = keep

    def sets(self) -> list[CheckpointSet]:
        """Every set by name, newest first (not checked)."""
        if not self.directory.is_dir():
            return []
        found = [CheckpointSet(p, int(m.group(1))) for p in self.directory.iterdir()
                 if (m := _SET.match(p.name)) and p.is_dir()]
        return sorted(found, key=lambda s: s.iteration, reverse=True)

    def latest_intact(self, say=print) -> CheckpointSet | None:
        """The newest set that passes `verify`; each damaged one on the way is reported by `say`."""
        for candidate in self.sets():
            try:
                verify(candidate.path)
                return candidate
            except DamagedCheckpoint as error:
                say(f"checkpoint set {candidate.path} is damaged: {error}; trying the one before it")
        return None

    def save(self, algo, history: list[dict], evaluation_json: str | None = None) -> CheckpointSet:
        """Writes a new set for `algo`'s current iteration (replacing a set of the same
        iteration) and removes all but the newest `keep` sets."""
        self.directory.mkdir(parents=True, exist_ok=True)
        for stale in self.directory.glob(".set-*"):  # what an interrupted save left
            shutil.rmtree(stale, ignore_errors=True)
        iteration = int(getattr(algo, "iteration", 0))
        final = self.directory / f"set-{iteration:09d}"
        tmp = self.directory / f".set-{iteration:09d}.tmp-{os.getpid()}"
        tmp.mkdir()
        try:
            algo.save(str(tmp / "checkpoint.pt"))
            _write(tmp / "history.json", json.dumps(history))
            if evaluation_json is not None:
                _write(tmp / "evaluation.json", evaluation_json)
            files = {p.name: {"size": p.stat().st_size, "sha256": sha256(p)} for p in sorted(tmp.iterdir())}
            manifest = {"format": FORMAT, "iteration": iteration,
                        "agent_steps": int(getattr(algo, "agent_steps", 0)), "files": files}
            _write(tmp / MANIFEST, json.dumps(manifest, indent=1))
            _fsync_dir(tmp)
            if final.exists():
                old = self.directory / f".set-{iteration:09d}.old-{os.getpid()}"
                os.rename(final, old)
                os.rename(tmp, final)
                shutil.rmtree(old, ignore_errors=True)
            else:
                os.rename(tmp, final)
            _fsync_dir(self.directory)
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise
        for old_set in self.sets()[self.keep:]:
            shutil.rmtree(old_set.path, ignore_errors=True)
        return CheckpointSet(final, iteration)


def _write(path: Path, text: str) -> None:
    with open(path, "w") as handle:
        handle.write(text)
        handle.flush()
        os.fsync(handle.fileno())


def _fsync_dir(path: Path) -> None:
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def read_checkpoint(path: str) -> dict:
    """The contents of an `Algorithm.save` checkpoint, checked against its set's manifest
    (FileNotFoundError / DamagedCheckpoint name the file; ValueError: not a warp-het checkpoint)."""
    import torch

    verify_file(path)
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except (RuntimeError, EOFError, OSError) as error:
        raise DamagedCheckpoint(f"{path}: not a readable torch checkpoint ({str(error).splitlines()[0][:200]})") from None
    if not isinstance(state, dict) or "config" not in state or not isinstance(state.get("learner"), dict) \
            or "policy" not in state["learner"]:
        raise ValueError(f"{path} is not a warp-het checkpoint (no config and learner.policy weights)")
    return state


def load_policy_weights(path: str) -> dict:
    """The policy state dict of an `Algorithm.save` checkpoint (see `read_checkpoint`)."""
    return read_checkpoint(path)["learner"]["policy"]


def load_policy(path: str, mode: str | None = None):
    """(ArenaConfig, SharedPolicy) of an `Algorithm.save` checkpoint: the arena the policy was
    trained in (in task mode `mode` if given) and the policy with its weights."""
    from warp_het.rl.policy import PolicyConfig, SharedPolicy
    from warp_het.sim.config import ArenaConfig

    state = read_checkpoint(path)
    config = state["config"]
    skip = {"arena_count", "seed", "obs_dim"}
    arena = ArenaConfig(**{k.split(".", 1)[1]: v for k, v in config.items()
                           if k.startswith("environment.") and k.split(".", 1)[1] not in skip})
    if mode is not None:
        arena = arena.replace(mode=mode)
    policy = SharedPolicy(arena.obs_layout, PolicyConfig(hidden_sizes=tuple(config["training.hidden_sizes"]),
                                                      activation=config["training.activation"],
                                                      action_count=int(config["training.action_count"])))
    policy.load_state_dict(state["learner"]["policy"])
    return arena, policy
