"""`status`: how far the long jobs in results folders have got."""

from __future__ import annotations

from pathlib import Path

import typer

from commands.common import fail, user_errors


def status(directories: list[Path] = typer.Argument(
               ..., metavar="DIR...", help="landscape or co-optimization directories, or folders "
               "holding them (a study folder)"),
           require_complete: bool = typer.Option(
               False, "--require-complete",
               help="exit with status 1 unless every job found is complete (for scripts that "
                    "wait for a step's inputs)")):
    """How far each sweep and co-optimization has got: what is stored, where a rerun goes on,
    whether a live process writes it, and whether it is complete.

    Reads manifests, file names and checkpoints only; never takes a lock, so it may run beside
    the jobs.
    """
    from evo.status import all_complete, statuses
    try:
        found = statuses(directories)
    except user_errors() as err:
        fail(str(err))
    for job in found:
        typer.echo(job.line())
    if require_complete and not all_complete(found):
        raise typer.Exit(1)
