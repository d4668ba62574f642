"""What every command module shares: typer settings, the precision and arch choices, the
options several commands take, and the way a command reports a user error or a stop."""

from __future__ import annotations

import contextlib
import enum
import shlex
import sys
from pathlib import Path
from typing import Optional

import typer

from voxtaichi.runtime import ARCH_NAMES, PRECISION_NAMES

# Plain help: paragraphs re-wrapped to the terminal, no type placeholders such as <bool>.
try:  # the click that typer runs on: its own copy since typer 0.2x, click itself before
    from typer._click import exceptions as click_errors
except ImportError:  # pragma: no cover - older typer
    from click import exceptions as click_errors

TYPER = dict(no_args_is_help=True, rich_markup_mode=None)

Precision = enum.Enum("Precision", {name: name for name in PRECISION_NAMES}, type=str)
Arch = enum.Enum("Arch", {name: name for name in ARCH_NAMES}, type=str)


def precision_option():
    return typer.Option(Precision.f64.value, help="float precision (f64: EvoGym parity)")


def arch_option():
    return typer.Option(Arch.cpu.value, help="Taichi backend")


def fail(message: str):
    typer.secho(f"error: {message}", fg=typer.colors.RED, err=True)
    raise typer.Exit(2)


def note(message: str):
    """Progress on stderr (stdout carries the results)."""
    typer.echo(message, err=True)


def user_errors():
    """Exceptions that are the user's input, reported as one line instead of a traceback."""
    from evo.landscape.records import LandscapeFileError
    from evo.landscape.sweep import SweepConfigError
    from evo.store import RecordFileError, RecordWriteError
    from evo.store.locking import DirectoryLockedError
    from voxtaichi.morphology import InvalidBodyError
    return (InvalidBodyError, SweepConfigError, LandscapeFileError, RecordFileError,
            RecordWriteError, DirectoryLockedError, ValueError, FileNotFoundError,
            FileExistsError, NotADirectoryError)


@contextlib.contextmanager
def long_run():
    """Around a sweep or co-optimization: a user error is one line; a stop (Ctrl-C), after the
    run's own line on what it kept, shows the command that resumes it and exits 130."""
    try:
        yield
    except user_errors() as err:
        fail(str(err))
    except KeyboardInterrupt:
        note(f"Resume with the same command:\n  {shlex.join(['python', *sys.argv])}")
        raise typer.Exit(130)


def checkpoint_seconds_option():
    return typer.Option(300.0, min=0, help="seconds of work between checkpoints, so that a kill "
                        "loses at most that much (0: no time-based checkpoints)")


RAY_NOTE = ("a Ray instance started here listens and connects on 127.0.0.1 only; see "
            "docs/cluster.md before exposing a cluster")


def task_option():
    return typer.Option("Walker-v0", help="the task, by EvoGym's name (the 19 tasks of fixed "
                        "worlds: docs/tasks.md), e.g. UpStepper-v0")


def checked_task(name: str) -> str:
    """The task's name, or the one-line error that lists the tasks."""
    from voxtaichi.tasks.suite import get_task
    try:
        return get_task(name).name
    except ValueError as err:
        fail(str(err))


def records_task(landscape=None, coopt=None) -> str | None:
    """The task the records a command reads ran (a landscape, else a co-optimization
    directory; None when it reads neither)."""
    from evo.evaluators import stored_task
    if landscape is not None:
        from evo.landscape.records import read_manifest
        return stored_task(read_manifest(landscape) or {})["name"]
    if coopt is not None:
        from evo.coopt.records import read_coopt_manifest
        return stored_task(read_coopt_manifest(coopt))["name"]
    return None


def grid_option():
    return typer.Option("3x3", help="body grid RxC, R and C from 1 to 3 with at least 3 cells (the "
                        "paper's 3x3; 2x2 or 2x3 for runs of minutes to hours)")


def address_option():
    return typer.Option(None, help="address of a running Ray cluster (HEAD:PORT); one on loopback "
                        "is joined on loopback only")


def ids_from_file(path: Optional[Path], grid: str):
    """Morphology ids from a text or .npy file (None: no file)."""
    from evo.landscape.id_lists import read_ids
    return None if path is None else read_ids(path, grid)

