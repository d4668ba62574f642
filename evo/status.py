"""How far the long jobs in a results folder have got (`cli.py status`).

Sweeps and co-optimizations run for hours, across sessions and machines, and are resumed from
what they stored. This reads only their manifests, the names of their stored files and their
checkpoints' generation counters (never the records, never a lock), and says for each job
what is stored, where a rerun continues, whether a live process is writing it, and whether it
is complete, so that a script can wait for a job before the step that needs it.
"""

from __future__ import annotations

import dataclasses
import json
import os
import socket
from pathlib import Path

from evo import store
from evo.coopt import records as coopt_records
from evo.landscape import records as landscape_records
from evo.store import locking


@dataclasses.dataclass(frozen=True)
class JobStatus:
    """One results directory: what it is, how far it has got, and who writes it now.

    Attributes:
        directory: the directory.
        kind: "sweep", "coopt", or a landscape written whole ("import", "update").
        complete: every record the job will write is stored.
        progress: one line on what is stored and where a rerun continues.
        writer: the live process writing it (from its lock record), or None.
    """

    directory: Path
    kind: str
    complete: bool
    progress: str
    writer: str | None = None

    def line(self) -> str:
        state = "complete" if self.complete else "incomplete"
        writing = f"; being written by {self.writer}" if self.writer else ""
        return f"{self.directory}: {state}, {self.progress}{writing}"


def is_job_directory(directory) -> bool:
    """Whether ``directory`` holds the manifest of a landscape or a co-optimization."""
    return (Path(directory) / store.MANIFEST).is_file()


def job_directories(directory) -> list[Path]:
    """``directory`` itself if it is a job's, else its subdirectories that are, by name.

    Raises:
        FileNotFoundError: if ``directory`` does not exist.
        NotADirectoryError: if it is a file.
    """
    directory = Path(directory)
    if not directory.exists():
        raise FileNotFoundError(f"{directory}: no such directory")
    if not directory.is_dir():
        raise NotADirectoryError(f"{directory}: not a directory")
    if is_job_directory(directory):
        return [directory]
    return sorted(d for d in directory.iterdir() if d.is_dir() and is_job_directory(d))


def job_status(directory) -> JobStatus:
    """The status of one landscape or co-optimization directory.

    Raises:
        RecordFileError: if its manifest or a checkpoint is unreadable, or its stored files
            leave a gap (a subclass naming the file).
    """
    directory = Path(directory)
    path = directory / store.MANIFEST
    try:
        kind = json.loads(path.read_text()).get("format")
    except (OSError, ValueError, AttributeError) as e:
        raise store.RecordFileError(f"{path}: not the manifest of a landscape or a "
                                    f"co-optimization ({store.short(e)})") from None
    if kind == coopt_records.FORMAT:
        return _coopt_status(directory)
    if kind == landscape_records.FORMAT:
        return _landscape_status(directory)
    raise store.RecordFileError(f"{path}: format {kind!r}, neither a landscape's "
                                f"({landscape_records.FORMAT!r}) nor a co-optimization's "
                                f"({coopt_records.FORMAT!r})")


def _landscape_status(directory: Path) -> JobStatus:
    manifest = landscape_records.read_manifest(directory)
    total = int(manifest["n_morphologies"])
    stored = sum(hi - lo for lo, hi, _ in landscape_records.chunk_files(directory))
    if manifest["kind"] != "sweep":
        return JobStatus(directory, manifest["kind"], True,
                         f"a landscape of {total:,} morphologies ({manifest['kind']})")
    config = manifest.get("config", {})
    trainer = config.get("trainer") or (manifest.get("trainer") or {}).get("name", "afpo")
    progress = (f"sweep {config.get('grid')} ({trainer}, "
                f"{config.get('generations')} generations a morphology): {stored:,} of {total:,} "
                "morphologies stored")
    running = _sweep_checkpoints(directory)
    if running:
        generations = sorted({g for _, g in running})
        progress += (f"; {sum(n for n, _ in running):,} in progress, checkpointed at generation "
                     f"{', '.join(map(str, generations))}")
    return JobStatus(directory, "sweep", stored == total, progress, _live_writer(directory))


def _sweep_checkpoints(directory: Path) -> list[tuple[int, int]]:
    """(morphologies, generation) of each batch checkpoint of a sweep."""
    found = []
    for _, _, path in landscape_records.batch_checkpoints(directory):
        arrays = store.load_arrays(path, landscape_records.LandscapeFileError,
                                   names=("positions", "state.generation"))
        found.append((len(arrays["positions"]), int(arrays["state.generation"])))
    return found


def _coopt_status(directory: Path) -> JobStatus:
    manifest = coopt_records.read_coopt_manifest(directory)
    config = manifest["config"]
    n_runs, generations = len(manifest["runs"]), int(config["generations"])
    budget = config.get("budget_episodes")
    learning = config.get("learning")
    learns = (f", {learning['inheritance']} learning {learning['method']}:{learning['steps']}"
              if learning else "")
    limit = f"{generations:,} generations" + (f" or {budget:,} episodes" if budget else "")
    progress = (f"coopt {manifest['algorithm']} {config['grid']} ({n_runs} run"
                f"{'s' * (n_runs != 1)} x {limit}{learns}): ")
    stored = coopt_records.stored_generations(directory)
    progress += f"generations 0..{stored - 1} stored" if stored else "no generation stored"
    checkpoint = directory / coopt_records.CHECKPOINT
    if checkpoint.exists():
        spending = ("episodes", "active") if budget or learning else ()   # as the driver keeps
        arrays = store.load_arrays(checkpoint, coopt_records.CooptFileError,
                                   names=("generation", *spending))
        progress += f", checkpoint at generation {int(arrays['generation'])}"
        if manifest.get("complete"):
            progress += " (kept for --extend)"
        if spending:
            progress += (f" ({int(arrays['episodes'].sum()):,} episodes spent, "
                         f"{int(arrays['active'].sum())} of {n_runs} runs going on)")
    return JobStatus(directory, "coopt", bool(manifest.get("complete")), progress,
                     _live_writer(directory))


def _live_writer(directory: Path) -> str | None:
    """Who holds the directory's lock, if its process is alive on this host; a holder on
    another host is reported as such (it cannot be checked from here)."""
    holder = locking.holder(directory)
    try:
        pid, host = int(holder["pid"]), holder.get("host")
    except (ValueError, KeyError, TypeError, AttributeError):
        return None
    if host == socket.gethostname():
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return None          # a stopped run's record; the next run takes the lock over
        except PermissionError:
            pass                 # alive, another user's
        return f"pid {pid} ({holder.get('job', 'a run')} started {holder.get('started')})"
    return f"pid {pid} on host {host!r}, if it still runs ({holder.get('job', 'a run')})"


def statuses(directories) -> list[JobStatus]:
    """The status of every job directory given or directly inside one given."""
    found = [d for directory in directories for d in job_directories(directory)]
    if not found:
        raise FileNotFoundError(f"no landscape or co-optimization directory in "
                                f"{', '.join(map(str, directories))}")
    return [job_status(d) for d in found]


def all_complete(found: list[JobStatus]) -> bool:
    """Whether there are jobs and every one is complete."""
    return bool(found) and all(s.complete for s in found)

