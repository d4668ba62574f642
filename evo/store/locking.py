"""One writer per output directory: an OS file lock held for a whole run.

Two sweeps (or co-optimizations) writing one directory would each run the whole job and race
on its files. ``hold_directory`` takes an exclusive ``filelock`` lock on ``DIR/.lock`` and
records who holds it in ``DIR/lock.json`` (pid, host, start time). The operating system
releases the lock when its process dies, however it dies, so a run killed with SIGKILL never
blocks the next one: the next run takes the lock over and says so. Machines that share one
job should use the Ray executor, whose driver alone writes, not two processes on one directory.
"""

from __future__ import annotations

import contextlib
import datetime
import json
import os
import socket
from pathlib import Path
from typing import Callable, Iterator

import filelock

LOCK = ".lock"
HOLDER = "lock.json"
FILES = (LOCK, HOLDER)  # what the lock leaves in a directory: not records


class DirectoryLockedError(RuntimeError):
    """Another process is writing the directory."""


def holder(directory) -> dict | None:
    """The lock record of ``directory`` (pid, host, job, started), or None without a readable one.
    It outlives a killed run, so it names the writer only while the lock is held."""
    try:
        return json.loads((Path(directory) / HOLDER).read_text())
    except (OSError, ValueError):
        return None


def _describe(record: dict | None) -> str:
    if not record:
        return "another process"
    return (f"pid {record.get('pid')} on host {record.get('host')!r} "
            f"(a {record.get('job', 'run')} started {record.get('started')})")


@contextlib.contextmanager
def hold_directory(directory, job: str, log: Callable[[str], None] | None = None) -> Iterator[None]:
    """Holds ``directory`` for one writer for the duration of the ``with`` block.

    Args:
        directory: the output directory (created if missing).
        job: what the run is ("sweep", "coopt afpo", ...), recorded for others to read.
        log: receives the one-line notice when a dead run's lock is taken over.

    Raises:
        DirectoryLockedError: at once, naming the holder, if another live process holds it.
    """
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    lock = filelock.FileLock(directory / LOCK)
    try:
        lock.acquire(timeout=0)
    except filelock.Timeout:
        raise DirectoryLockedError(
            f"{directory} is being written by {_describe(holder(directory))}; wait for it to "
            "finish or use another --out. To share one job among machines, run it once with "
            "--executor ray (its driver alone writes).") from None
    try:
        stale = holder(directory)
        if stale and log is not None:
            log(f"taking over {directory} from {_describe(stale)}, which stopped without releasing it")
        record = {"pid": os.getpid(), "host": socket.gethostname(), "job": job,
                  "started": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")}
        (directory / HOLDER).write_text(json.dumps(record))
        yield
    finally:
        with contextlib.suppress(OSError):
            (directory / HOLDER).unlink()
        lock.release()
