"""The command-line options the CLIs of `pipelines/` share, each flag with its default defined once.

Defaults come from where the library defines them: `PipelineSettings` (runners, backend,
checkpoints, evaluation arenas, restarts), `warp_het.curriculum.tracking` (the tracking URI and
experiment), `warp_het.sim.config` (encodings, modes), `warp_het.sim.presets` (worlds). This
module imports nothing heavy, so `--help` stays fast; the pipeline's defaults are read when a
parser that needs them is built.
"""

from __future__ import annotations

import argparse
import re
from collections.abc import Callable
from typing import TypeVar

from warp_het.cli import EXIT_CODES_HELP
from warp_het.curriculum.tracking import DEFAULT_EXPERIMENT, DEFAULT_TRACKING_URI
from warp_het.sim.config import ENCODINGS, MODES
from warp_het.sim.presets import DEFAULT_WORLD, WORLDS

__all__ = ["ENCODINGS", "MODES", "WORLDS", "HelpFormatter", "new_parser", "add_tracking_uri", "add_experiment",
           "add_world", "add_runner_args", "add_checkpoint_args", "add_fault_args", "add_run_tail", "require_minimum",
           "parse_or_exit", "flag_message"]

T = TypeVar("T")


class HelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """Shows defaults, except "(default: None)" where the help already says what None means
    and "(default: False)" of on/off flags."""

    def _get_help_string(self, action):
        if action.default is None and "default" in (action.help or ""):
            return action.help
        if action.default is False and action.nargs == 0:
            return action.help
        return super()._get_help_string(action)


def new_parser(prog: str, description: str) -> argparse.ArgumentParser:
    """A parser for `python -m <prog>` with the shared help formatter."""
    return argparse.ArgumentParser(prog=f"python -m {prog}", description=description, formatter_class=HelpFormatter)


def add_tracking_uri(p: argparse.ArgumentParser, what: str = "MLflow tracking URI") -> None:
    p.add_argument("--tracking-uri", default=None,
                   help=f"{what} (default: $MLFLOW_TRACKING_URI or {DEFAULT_TRACKING_URI})")


def add_experiment(p: argparse.ArgumentParser, help: str = "MLflow experiment name",
                   default: str | None = DEFAULT_EXPERIMENT) -> None:
    p.add_argument("--experiment", default=default, help=help)


def add_world(p: argparse.ArgumentParser) -> None:
    """--world: the world every arena is built in (`warp_het.sim.presets.WORLDS`)."""
    p.add_argument("--world", default=DEFAULT_WORLD, choices=tuple(WORLDS),
                   help="default: 16 rays, dt 0.1 s, a decision every step, 1000-step episodes; paper_scale: our "
                        "reading of the paper's Unity set-up, the 40x40x5 grid sensor (8,010 inputs for 3 types), "
                        "dt 0.02 s, a decision every 5 physics steps, episodes of 5000 physics steps = 1000 "
                        "decisions (docs/paper_scale.md)")


def add_runner_args(p: argparse.ArgumentParser, runners_help: str) -> None:
    """--runners and --backend, with the pipeline's defaults."""
    from warp_het.curriculum.settings import PipelineSettings
    from warp_het.training.config import BACKENDS

    p.add_argument("--runners", type=int, default=PipelineSettings.runners, help=runners_help)
    p.add_argument("--backend", default=PipelineSettings.backend, choices=BACKENDS, help="where EnvRunners run")


def add_checkpoint_args(p: argparse.ArgumentParser) -> None:
    from warp_het.curriculum.settings import PipelineSettings

    p.add_argument("--checkpoint-dir", default=PipelineSettings.checkpoint_dir, help="where stage checkpoints are kept")
    p.add_argument("--checkpoint-every", type=float, default=PipelineSettings.checkpoint_every_s, metavar="SECONDS",
                   help="save a checkpoint during a stage at most this often")


def add_fault_args(p: argparse.ArgumentParser) -> None:
    """The fault-handling options every training command line takes."""
    from warp_het.curriculum.settings import PipelineSettings

    p.add_argument("--max-runner-restarts", type=int, default=PipelineSettings.max_runner_restarts, metavar="N",
                   help="restarts allowed per env runner that dies or hangs (fresh arenas, latest weights); "
                        "0: a runner failure stops the run")


def add_run_tail(p: argparse.ArgumentParser) -> None:
    """What every training command line ends with: checkpoints, fault options, --no-progress, exit codes."""
    add_checkpoint_args(p)
    add_fault_args(p)
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.epilog = EXIT_CODES_HELP


def require_minimum(parser: argparse.ArgumentParser, args: argparse.Namespace, **minimums: int) -> None:
    """`parser.error` (exit 2) for the first `--name` below its minimum, e.g. `arenas=1, seed=0`."""
    for name, minimum in minimums.items():
        value = getattr(args, name)
        if value < minimum:
            parser.error(f"--{name.replace('_', '-')} must be >= {minimum}, got {value}")


def parse_or_exit(parser: argparse.ArgumentParser, build: Callable[[], T]) -> T:
    """`build()`, or its ValueError as a one-line usage error (exit 2), naming the flag where the
    library named a field: "runners must be an int >= 1" is "--runners must be ..." here."""
    try:
        return build()
    except ValueError as error:
        parser.error(flag_message(parser, str(error)))


# A library field whose flag is not its name with dashes.
_FIELD_DESTS = {"checkpoint_every_s": "checkpoint_every"}


def flag_message(parser: argparse.ArgumentParser, message: str) -> str:
    """`message` with the library's field names replaced by their flags in `parser`: the leading
    one (`max_runner_restarts must ...`, `stages: ...`) becomes `--max-runner-restarts must ...`,
    `--stages: ...`; a field with an underscore anywhere else (`pass another tracking_uri`) its
    flag too (a single word such as "stage" in the middle of a sentence is left as prose).
    Unchanged where no flag of `parser` sets the field."""
    flags = {action.dest: action.option_strings[-1] for action in parser._actions if action.option_strings}

    def flag(field: str) -> str | None:
        return flags.get(_FIELD_DESTS.get(field, field))

    field, space, rest = message.partition(" ")
    name, colon = (field[:-1], ":") if field.endswith(":") else (field, "")
    if rest and flag(name):
        message = f"{flag(name)}{colon}{space}{rest}"
    return re.sub(r"(?<![\w./:-])[a-z]+(?:_[a-z0-9]+)+(?![\w/-])", lambda m: flag(m.group(0)) or m.group(0), message)
