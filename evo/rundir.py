"""The life of a long run's output directory, shared by the sweep and the co-optimizers.

A run (``evo.landscape.sweep.run_sweep``, ``evo.coopt.driver.run_coopt``) goes through the same steps:
refuse an output path that cannot hold its records, compare a stored manifest with the one it
would write and refuse on any result-defining difference, print its cost with an estimate
from a measured throughput, hold the directory for one writer while it works, show progress,
and, when stopped, say in one line what is kept and how to go on. ``LongRun`` is that sequence
(open, prepare, step, finish); a job subclasses it with only what is its own (what its manifest
says, what a step computes and stores), and the helpers below are its parts.
"""

from __future__ import annotations

import contextlib
import dataclasses
import time
from pathlib import Path
from typing import Callable, Iterable, Iterator, Mapping

import numpy as np

from evo import store
from evo.progress import format_duration
from evo.store import locking


@dataclasses.dataclass(frozen=True)
class Cost:
    """What (the rest of) a run costs, in episodes, and the time that takes at a throughput.

    Attributes:
        episodes: evaluations (an upper bound where a run says so).
        env_steps: env steps if no episode ends early (0 without simulation).
        episodes_per_s: throughput of the estimate, or None.
        seconds: estimated wall time, or None without a throughput.
    """

    episodes: int
    env_steps: int
    episodes_per_s: float | None = None
    seconds: float | None = None

    def estimate(self) -> str:
        """"; estimated 4.5 min at 21.5 episodes/s", or "" without a throughput."""
        if self.seconds is None:
            return ""
        return f"; estimated {format_duration(self.seconds)} at {self.episodes_per_s:,.1f} episodes/s"


def seconds_at(episodes: int, episodes_per_s: float | None) -> float | None:
    """Wall time of ``episodes`` at a measured throughput (None without one)."""
    return None if not episodes_per_s else episodes / episodes_per_s


def differences(stored: Mapping, wanted: Mapping, ignored: Iterable[str] = ()) -> list[str]:
    """Fields on which a stored manifest's settings differ from the requested ones, as
    "name: stored X, requested Y" (requested fields first, then those only stored)."""
    ignored = set(ignored)
    names = [k for k in wanted if k not in ignored] + [
        k for k in stored if k not in wanted and k not in ignored]
    return [f"{k}: stored {stored.get(k)!r}, requested {wanted.get(k)!r}"
            for k in names if stored.get(k) != wanted.get(k)]


def refuse_differences(out_dir: Path, what: str, diff: list[str], error: type[Exception],
                       hint: str = "") -> None:
    """Raises ``error`` naming every differing field, if there is any: records of two
    settings never share a directory.

    Args:
        what: what the directory holds, e.g. "another co-optimization".
        hint: appended to the advice, e.g. " (or --extend, ...)".
    """
    if diff:
        raise error(f"{out_dir} already holds {what}; differing fields: {'; '.join(diff)}. "
                    f"Use a new --out directory or the stored settings{hint}.")


@contextlib.contextmanager
def writing(out_dir: Path, job: str, log: Callable[[str], None]) -> Iterator[None]:
    """Holds ``out_dir`` for this run's writes (one writer, ``evo.store.locking``), with no partial
    file of an interrupted write left in it. A directory this call created that holds no
    record when the run fails or is stopped is removed, so a run that never started leaves
    nothing behind."""
    out_dir = Path(out_dir)
    created = not out_dir.exists()
    try:
        with locking.hold_directory(out_dir, job, log):
            store.remove_partial_files(out_dir)
            yield
    except BaseException:
        if created:
            with contextlib.suppress(OSError):  # e.g. a directory that turned read-only
                _remove_if_no_records(out_dir)
        raise


def _remove_if_no_records(out_dir: Path) -> None:
    bookkeeping = {store.MANIFEST, *locking.FILES}
    if out_dir.is_dir():
        store.remove_partial_files(out_dir)
    if out_dir.is_dir() and all(p.name in bookkeeping for p in out_dir.iterdir()):
        for p in out_dir.iterdir():
            p.unlink()
        out_dir.rmdir()


def progress_bar(total: int, initial: int, unit: str, desc: str, enabled: bool):
    """The tqdm bar of a run (count done, rate, ETA; ``best_text`` in its postfix)."""
    from tqdm import tqdm

    return tqdm(total=total, initial=initial, unit=unit, disable=not enabled,
                dynamic_ncols=True, desc=desc)


def best_text(values) -> str:
    """The best finite value as "%.4f" ("nan" when none is finite yet)."""
    values = np.asarray(values, np.float64)
    return f"{np.nanmax(values):.4f}" if np.isfinite(values).any() else "nan"


def say_stopped(log: Callable[[str], None], job: str, kept: str, resumes: str = "from there") -> None:
    """The one line a stopped run leaves: what it kept and where the same command resumes."""
    log(f"{job} stopped: {kept}; rerun the same command to resume {resumes} (identical records)")


class LongRun:
    """A long job in its output directory, run by ``run``: every job's sequence, once.

    ``run`` calls ``open`` (checks before anything is written; a result returned ends the run
    there, e.g. "nothing to do"), then, holding the directory for one writer (``writing``),
    ``prepare`` (the manifest, the resume point, the cost line; a result returned ends it
    too), then iterates ``steps`` under the job's executor and a progress bar, and returns
    ``finish(seconds)``. A stop (Ctrl-C) leaves the one line of ``say_stopped`` with what
    ``stopped`` says is kept and where a rerun resumes.

    Subclasses set ``out_dir``, ``job`` (its name in messages), ``log`` and ``show_progress``,
    and define ``progress`` ((total, done, unit, description) of the bar) and ``executor``.
    """

    out_dir: Path
    job: str
    log: Callable[[str], None]
    show_progress: bool = True

    def open(self):
        """Checks before the directory is held; a return value other than None is the run's
        result (the directory is not touched)."""
        return None

    def prepare(self):
        """Inside the held directory, before the first step; a return value other than None is
        the run's result."""
        return None

    def progress(self) -> tuple[int, int, str, str]:
        raise NotImplementedError

    def executor(self):
        raise NotImplementedError

    def steps(self, runner, bar) -> Iterator[tuple[int, dict]]:
        """Does the work, storing as it goes; yields (units done, the bar's postfix) after each
        step."""
        raise NotImplementedError

    def stopped(self) -> tuple[str, str]:
        """(what is kept, where a rerun resumes) when the run is stopped."""
        raise NotImplementedError

    def finish(self, seconds: float):
        """The run's result, after its last step (its closing line logged)."""
        raise NotImplementedError

    def run(self):
        result = self.open()
        if result is not None:
            return result
        with writing(self.out_dir, self.job, self.log):
            result = self.prepare()
            if result is not None:
                return result
            runner = self.executor()
            bar = progress_bar(*self.progress(), self.show_progress)
            start = time.perf_counter()
            try:
                with runner:
                    for advance, postfix in self.steps(runner, bar):
                        bar.set_postfix(refresh=False, **postfix)
                        bar.update(advance)
            except KeyboardInterrupt:
                say_stopped(self.log, self.job, *self.stopped())
                raise
            finally:
                bar.close()
            return self.finish(time.perf_counter() - start)
