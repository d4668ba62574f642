"""The landscape sweep: AFPO controller training for every selected morphology, resumable.

``run_sweep`` trains controllers for a selection of viable morphologies (all of a grid,
explicit ids, a seeded sample, or the first ``limit``), ``batch_size`` morphologies per
simulator batch, and stores one row per morphology (``evo.landscape.records``). Each batch's rows are
written atomically as soon as the batch finishes, as chunk files of at most ``chunk_size``
rows, and while a batch trains its trainer's whole state is saved every
``checkpoint_seconds`` of work (``checkpoint-<lo>-<hi>.npz``, deleted once its rows are
stored). A kill therefore loses at most one checkpoint interval of each running batch. A row
depends only on its morphology id and the result-defining configuration, never on batch
size, chunk size, executor, worker count or where a batch stopped and went on, so an
interrupted sweep (SIGKILL, a full disk) rerun with the same arguments continues from what is
stored and ends with exactly the rows of an uninterrupted run.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from pathlib import Path
from typing import Callable

import numpy as np
import pyarrow as pa

from evo import rundir, store
from evo.evaluators import (Evaluator, check_evaluator_version, check_task, episodes_per_second,
                            evaluator_name, evaluator_version, on_task, resolve_evaluator,
                            task_entry)
from evo.executors import make_executor
from evo.landscape import records
from evo.landscape.id_lists import check_viable
from evo.mlp import grid_name, init_weights
from evo.progress import default_log, format_duration
from evo.rundir import Cost, seconds_at
from evo.trainers import SWEEP_TRAINERS
from evo.trainers.afpo import AFPOConfig, train_controllers
from evo.trainers.es import ESConfig
from voxtaichi.morphology import (bodies_from_ids, count_materials, design_grid, enumerable,
                                  enumerate_viable, sample_viable_ids)
from voxtaichi.physics.constants import SUBSTEPS
from voxtaichi.bodies import check_grid_fits
from voxtaichi.tasks.suite import DEFAULT_TASK, get_task

__all__ = ["SweepConfig", "SweepConfigError", "SweepCost", "SweepSummary", "calibrate",
           "estimate_cost", "run_sweep", "select_ids", "train_batch"]

LAYOUT_FIELDS = ("batch_size", "chunk_size")  # config fields that never change results
CHECKPOINT_SECONDS = 300.0  # default work between a batch's trainer checkpoints


class SweepConfigError(ValueError):
    """An output directory holds a sweep made with a different configuration."""


@dataclasses.dataclass(frozen=True)
class SweepConfig:
    """Configuration of a landscape sweep.

    Attributes:
        grid: morphology grid, "RxC" (stored canonically, e.g. "3x3").
        trainer: "afpo-paper" (the paper's AFPO, ``evo.trainers.afpo``) or "pgpe" (``evo.trainers.es``, the
            same network and episode budget).
        generations: trainer generations, the initial population included (the paper's 300:
            6,299 episodes per morphology and a 300-value fitness curve).
        pop_size: AFPO population per morphology.
        sigma: mutation noise standard deviation (PGPE: the initial search deviation).
        n_newcomers: random controllers injected per generation (AFPO only; PGPE evaluates
            its centre instead, one episode per generation too).
        seed: run seed; morphology m's stream is SeedSequence([seed, m]); also seeds ``sample``.
        task: the task the controllers are trained on (``voxtaichi.tasks.suite``, by name).
        precision: simulator float precision ("f64" or "f32"), passed to the evaluator.
        arch: simulator backend ("cpu", "cuda", ...), passed to the evaluator.
        batch_size: morphologies trained together in one simulator batch (does not change results).
        chunk_size: most morphologies per stored chunk file (does not change results); each
            batch is stored when it finishes, as one file per run of consecutive rows.
        save_controllers: also store each morphology's best weights.
        ids: explicit morphology ids (sorted and deduplicated); None selects all viable ids.
        sample: draw this many ids (seeded by ``seed``) from the selection; on a space too
            large to enumerate (more than 9 cells), this many distinct bodies drawn as EvoGym's
            ``sample_robot`` draws them (``voxtaichi.morphology.sample_viable_ids``).
        limit: keep only the first ``limit`` ids (after ``sample``).
        shard: (i, n): train only the i-th of n contiguous, near-equal blocks of the
            selection (i = 0..n-1), into a directory of its own; ``landscape merge`` joins
            the n directories into the landscape of the whole selection (``evo.landscape.shards``).
    """

    grid: str = "3x3"
    trainer: str = "afpo-paper"
    generations: int = 300
    pop_size: int = 20
    sigma: float = 0.1
    n_newcomers: int = 1
    seed: int = 0
    task: str = DEFAULT_TASK
    precision: str = "f64"
    arch: str = "cpu"
    batch_size: int = 64
    chunk_size: int = 1000
    save_controllers: bool = False
    ids: tuple[int, ...] | None = None
    sample: int | None = None
    limit: int | None = None
    shard: tuple[int, int] | None = None

    def __post_init__(self):
        object.__setattr__(self, "grid", grid_name(design_grid(self.grid)))
        check_grid_fits(design_grid(self.grid), get_task(self.task))   # one line if not
        if self.ids is not None:
            unique = np.unique(np.asarray(self.ids, np.int64))
            object.__setattr__(self, "ids", tuple(int(i) for i in unique))
        for name in ("batch_size", "chunk_size"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        for name in ("sample", "limit"):
            if getattr(self, name) is not None and getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
        if self.shard is not None:
            index, count = (int(v) for v in self.shard)
            if not (count >= 1 and 0 <= index < count):
                raise ValueError(f"--shard I/N needs 0 <= I < N, got {index}/{count}")
            object.__setattr__(self, "shard", (index, count))
        if self.trainer not in SWEEP_TRAINERS:
            raise ValueError(f"unknown trainer {self.trainer!r}; choose one of {', '.join(SWEEP_TRAINERS)}")
        _ = self.trainer_config  # validates the trainer's fields

    @property
    def trainer_config(self) -> AFPOConfig | ESConfig:
        """The controller trainer's settings for this sweep."""
        return SWEEP_TRAINERS[self.trainer].configure(self.pop_size, self.generations,
                                                       sigma=self.sigma, n_newcomers=self.n_newcomers)

    def to_dict(self) -> dict:
        """JSON-ready fields (ids as a list)."""
        out = dataclasses.asdict(self)
        out["ids"] = None if self.ids is None else list(self.ids)
        if self.shard is None:
            del out["shard"]  # a whole sweep's manifest is as it was before shards existed
        else:
            out["shard"] = list(self.shard)
        return out


def select_ids(config: SweepConfig) -> np.ndarray:
    """The sweep's morphology ids, sorted ascending.

    Returns:
        int64 (n,).

    Raises:
        InvalidBodyError: if an explicit id is not a viable body.
        ValueError: if an id is out of range or ``sample`` exceeds the selection.
    """
    if config.ids is not None:
        ids = np.asarray(config.ids, np.int64)
        check_viable(ids, config.grid)
    elif config.sample is not None and not enumerable(config.grid):
        ids = sample_viable_ids(config.grid, config.sample, np.random.default_rng(config.seed))
    else:
        ids = enumerate_viable(config.grid)     # a space too large to enumerate: one line
    if config.sample is not None and (config.ids is not None or enumerable(config.grid)):
        if config.sample > len(ids):
            raise ValueError(f"sample={config.sample} exceeds the {len(ids)} selected ids")
        ids = np.sort(np.random.default_rng(config.seed).choice(ids, config.sample, replace=False))
    if config.limit is not None:
        ids = ids[:config.limit]
    if config.shard is not None:
        index, count = config.shard
        ids = np.array_split(ids, count)[index]
    return ids


@dataclasses.dataclass(frozen=True, kw_only=True)
class SweepCost(Cost):
    """What a sweep costs (``evo.rundir.Cost``: episodes, env steps, the estimate).

    Attributes:
        n_morphologies: morphologies to train.
        substeps: physics substeps, 30 per env step (upper bound).

    ``episodes`` = n_morphologies * (pop_size + (generations - 1) * (pop_size + n_newcomers));
    ``env_steps`` assumes no episode ends early (the task's horizon, Walker-v0's 500, per
    episode): an upper bound.
    """

    n_morphologies: int
    substeps: int

    def describe(self) -> str:
        """One human-readable line."""
        per_morphology = self.episodes // max(self.n_morphologies, 1)
        return (f"{self.n_morphologies:,} morphologies x {per_morphology:,} "
                f"episodes = {self.episodes:,} episodes, <= {self.env_steps:,} env steps, "
                f"<= {self.substeps:,} substeps{self.estimate()}")


def estimate_cost(config: SweepConfig, n_morphologies: int | None = None,
                  episodes_per_s: float | None = None) -> SweepCost:
    """Cost of training ``n_morphologies`` (default: the whole selection) under ``config``.

    Args:
        config: the sweep configuration.
        n_morphologies: morphologies to count; None counts ``select_ids(config)``.
        episodes_per_s: measured throughput for the time estimate, or None.
    """
    n = len(select_ids(config)) if n_morphologies is None else int(n_morphologies)
    episodes = n * config.trainer_config.episodes_per_morphology
    env_steps = episodes * get_task(config.task).horizon
    return SweepCost(episodes=episodes, env_steps=env_steps, n_morphologies=n,
                     substeps=env_steps * SUBSTEPS, episodes_per_s=episodes_per_s,
                     seconds=seconds_at(episodes, episodes_per_s))


def calibrate(config: SweepConfig, ids: np.ndarray, evaluate: Evaluator | None = None,
              repeats: int = 2) -> float:
    """Measures evaluator throughput on one generation-sized batch of the sweep's bodies.

    The batch is ``batch_size`` morphologies x (pop_size + n_newcomers) random controllers,
    the shape training uses. It runs ``repeats`` times and the last run is timed, so one-off
    compilation for that shape is excluded (and later reused by training in this process).

    Returns:
        Episodes per second.
    """
    evaluate = on_task(resolve_evaluator(evaluate), config.task)
    ids = np.asarray(ids, np.int64)[:config.batch_size]
    n_cands = config.pop_size + config.n_newcomers
    bodies = np.repeat(bodies_from_ids(ids, config.grid), n_cands, axis=0)
    weights = init_weights(np.random.default_rng(0), len(bodies), config.grid, task=config.task)
    return episodes_per_second(
        lambda: evaluate(bodies, weights, precision=config.precision, arch=config.arch),
        len(bodies), repeats)


@dataclasses.dataclass(frozen=True)
class BatchCheckpoint:
    """Where a batch saves its trainer's state, and how often; travels with the batch's task.

    Attributes:
        path: ``checkpoint-<lo>-<hi>.npz`` in the landscape directory (lo..hi-1 spans the
            batch's positions).
        positions: int64 (M,), the batch's positions in the sweep's id selection.
        digest: uint8 (32,), sha256 of the sweep's result-defining settings.
        seconds: work between saves (<= 0: after every generation).
    """

    path: Path
    positions: np.ndarray
    digest: np.ndarray
    seconds: float = CHECKPOINT_SECONDS

    def save(self, arrays: dict) -> None:
        """Saves the trainer's arrays atomically, with the batch's positions and settings."""
        store.save_arrays(self.path, {**arrays, "positions": self.positions,
                                      "settings_digest": self.digest})


def train_batch(ids: np.ndarray, config: SweepConfig, evaluate: Evaluator | None = None,
                on_generation: Callable[[dict], None] | None = None,
                checkpoint: BatchCheckpoint | None = None,
                resume: dict | None = None) -> tuple[pa.Table, int, int]:
    """Trains controllers for a batch of morphologies and returns their landscape rows.

    Args:
        ids: int64 (M,) sorted ids.
        config: the sweep configuration.
        evaluate: the evaluator (None: voxtaichi.evaluate_mlp).
        on_generation: called with each generation's AFPO metrics.
        checkpoint: saves the trainer's state every ``checkpoint.seconds`` (None: never).
        resume: a saved checkpoint of this batch to continue from.

    Returns:
        (table with M rows in ids order, episodes run, env steps run).
    """
    bodies = bodies_from_ids(ids, config.grid)
    result = train_controllers(bodies, ids, on_task(resolve_evaluator(evaluate), config.task),
                               seed=config.seed, config=config.trainer_config,
                               precision=config.precision, arch=config.arch, task=config.task,
                               callback=on_generation, resume=resume,
                               checkpoint=checkpoint and checkpoint.save,
                               checkpoint_seconds=checkpoint.seconds if checkpoint else 0.0)
    counts = count_materials(bodies)
    table = records.landscape_table(
        morphology_ids=ids, grid=config.grid, n_active=counts["n_active"],
        n_passive=counts["n_passive"], best_fitness=result.best_fitness,
        fitness_per_generation=result.fitness_per_generation, seed=config.seed,
        best_weights=result.best_weights if config.save_controllers else None)
    return table, result.n_episodes, result.env_steps


@dataclasses.dataclass(frozen=True)
class SweepSummary:
    """What a run_sweep call did.

    Attributes:
        out_dir: the landscape directory.
        n_total: morphologies in the sweep.
        n_done_before: morphologies already stored when the call started.
        n_run: morphologies trained by this call.
        n_chunks_written: chunk files this call wrote.
        cost: the cost of the work this call ran (None when there was nothing to do).
        seconds: wall time of the training.
        episodes_per_s: achieved throughput (None when nothing ran).
    """

    out_dir: Path
    n_total: int
    n_done_before: int
    n_run: int
    n_chunks_written: int
    cost: SweepCost | None
    seconds: float
    episodes_per_s: float | None

    @property
    def complete(self) -> bool:
        return self.n_done_before + self.n_run == self.n_total


def sweep_manifest(config: SweepConfig, evaluator: str, version: int | None, n_total: int) -> dict:
    """The manifest a sweep of ``config`` writes (before ``records.write_manifest`` adds the
    format); ``evo.landscape.shards`` writes a merged landscape's the same way."""
    return {"kind": "sweep", "trainer": config.trainer_config.manifest_entry(),
            "task": task_entry(config.task), "config": config.to_dict(), "evaluator": evaluator,
            "evaluator_version": version, "n_morphologies": n_total}


def _manifest(config: SweepConfig, evaluate, n_total: int) -> dict:
    return sweep_manifest(config, evaluator_name(evaluate), evaluator_version(evaluate), n_total)


def _trainer_mismatch(stored: dict, wanted: dict, out_dir: Path) -> str | None:
    """Why a stored sweep's trainer cannot be resumed by the requested one, or None if it can."""
    trainer = stored.get("trainer") or {"name": "afpo", "version": 1}
    if trainer == wanted:
        return None
    old = (" (version 1 of the project's trainer: a deterministic Pareto-count AFPO, 300 "
           "generations after the initial population, padded-network init)"
           if trainer.get("version") == 1 and trainer.get("name") == "afpo" else "")
    return (f"{out_dir} holds a sweep made by trainer {trainer.get('name')!r} version "
            f"{trainer.get('version')}{old}, but this run trains with {wanted['name']!r} version "
            f"{wanted['version']}; they estimate fitness differently, so their rows must not be "
            "mixed. Sweep into a new --out directory (or keep using the old records as they are).")


def _normalised(value):
    return json.loads(json.dumps(value))


def _differences(stored: dict, wanted: dict) -> list[str]:
    """Result-defining fields on which two manifests differ, as "name: stored X, requested Y"."""
    if stored.get("kind") != "sweep":
        return [f"kind: stored {stored.get('kind')!r} (e.g. imported data), requested 'sweep'"]
    a, b = dict(stored.get("config", {})), _normalised(wanted["config"])
    a.setdefault("task", DEFAULT_TASK)          # records from before tasks were recorded
    a.update({k: stored.get(k) for k in ("evaluator", "n_morphologies")})
    b.update({k: wanted[k] for k in ("evaluator", "n_morphologies")})
    # the trainer is compared by its manifest entry
    return rundir.differences(a, b, ignored=(*LAYOUT_FIELDS, "trainer"))


def _prepare(out_dir: Path, config: SweepConfig, evaluate, ids: np.ndarray) -> list[tuple[int, int]]:
    """Creates or checks the directory; returns the (lo, hi) position ranges already stored."""
    manifest = _manifest(config, evaluate, len(ids))
    stored = records.read_manifest(out_dir)
    if stored is None:
        if records.chunk_files(out_dir):
            raise records.LandscapeFileError(f"{out_dir}: has chunk files but no {records.MANIFEST}")
        records.write_manifest(out_dir, manifest)
    else:
        mismatch = stored.get("kind") == "sweep" and _trainer_mismatch(stored, manifest["trainer"], out_dir)
        if mismatch:
            raise SweepConfigError(mismatch)
        if stored.get("kind") == "sweep":
            check_task(stored, config.task, out_dir)
        if stored.get("kind") == "sweep" and stored.get("evaluator") == manifest["evaluator"]:
            check_evaluator_version(stored, manifest["evaluator_version"], out_dir)
        rundir.refuse_differences(out_dir, "a sweep with a different configuration",
                                  _differences(stored, manifest), SweepConfigError)
    done = []
    for lo, hi, path in records.chunk_files(out_dir):
        if hi > len(ids):
            raise records.LandscapeFileError(f"{path}: rows {lo}..{hi - 1} lie beyond the "
                                             f"sweep's {len(ids)}")
        stored_ids = records.read_chunks([path], records.check_chunk(path).names)["morphology_id"]
        if not np.array_equal(stored_ids.to_numpy(), ids[lo:hi]):
            raise records.LandscapeFileError(f"{path}: its morphology ids are not those of rows "
                                             f"{lo}..{hi - 1} of this sweep")
        done.append((lo, hi))
    return done


def _missing(n_total: int, done: list[tuple[int, int]]) -> np.ndarray:
    """Positions 0..n_total-1 not in any stored (lo, hi) range, ascending (int64)."""
    stored = np.zeros(n_total, bool)
    for lo, hi in done:
        stored[lo:hi] = True
    return np.flatnonzero(~stored).astype(np.int64)


def _file_ranges(positions: np.ndarray, chunk_size: int) -> list[tuple[int, int]]:
    """A finished batch's chunk files: runs of consecutive positions, split at multiples of chunk_size."""
    cuts = np.flatnonzero((np.diff(positions) != 1) | (positions[1:] % chunk_size == 0)) + 1
    return [(int(run[0]), int(run[-1]) + 1) for run in np.split(positions, cuts)]


def _settings_digest(manifest: dict) -> np.ndarray:
    """sha256 of a manifest's result-defining settings, as uint8 (32,): a checkpoint's key."""
    config = {k: v for k, v in manifest["config"].items() if k not in LAYOUT_FIELDS}
    text = json.dumps(_normalised({**manifest, "config": config}), sort_keys=True)
    return np.frombuffer(hashlib.sha256(text.encode()).digest(), np.uint8).copy()


def _why_unusable(arrays: dict, ids: np.ndarray, missing: np.ndarray, digest: np.ndarray) -> str | None:
    """Why a loaded batch checkpoint cannot be continued here, or None if it can."""
    positions = arrays.get("positions")
    if not np.array_equal(arrays.get("settings_digest"), digest):
        return "it was made with other settings"
    if positions is None or positions.ndim != 1 or not len(positions) or np.any(positions < 0) \
            or np.any(positions >= len(ids)) or np.any(np.diff(positions) <= 0):
        return "its positions are not a batch of this sweep"
    if not missing[positions].all():
        return "some of its morphologies are stored or resumed from another checkpoint"
    if not np.array_equal(arrays.get("state.morphology_ids"), ids[positions]):
        return "its morphology ids are not this sweep's"
    return None


def _checkpoint_name(positions: np.ndarray) -> str:
    """The checkpoint file name of the batch whose positions span lo..hi-1."""
    return records.batch_checkpoint_name(positions[0], positions[-1] + 1)


def _resumable(out_dir: Path, ids: np.ndarray, missing_positions: np.ndarray, digest: np.ndarray,
               log) -> list[tuple[np.ndarray, dict]]:
    """The batch checkpoints to continue, as (positions, arrays), by position.

    A checkpoint whose rows are all stored is removed (its batch finished). One that cannot
    be continued (unreadable, other settings or ids) is removed with a notice: its morphologies
    are trained from the start, which gives the same rows, only later.
    """
    missing = np.zeros(len(ids), bool)
    missing[missing_positions] = True
    found = []
    for lo, hi, path in records.batch_checkpoints(out_dir):
        if hi <= len(ids) and not missing[lo:hi].any():
            store.remove_file(path)
            continue
        try:
            arrays = store.load_arrays(path, records.LandscapeFileError)
            why = _why_unusable(arrays, ids, missing, digest)
        except records.LandscapeFileError as e:
            arrays, why = None, str(e)
        if why is not None:
            log(f"ignoring and removing {path}: {why}; its morphologies are trained from the start")
            store.remove_file(path)
            continue
        missing[arrays["positions"]] = False
        found.append((arrays["positions"].astype(np.int64), arrays))
    return found


def _stored_best(out_dir: Path, done) -> float:
    best = -np.inf
    for lo, hi in done:
        column = records.read_column(out_dir / records.chunk_name(lo, hi), "best_fitness")
        if len(column) and np.isfinite(column).any():
            best = max(best, float(np.nanmax(column)))
    return best


def run_sweep(config: SweepConfig, out_dir, executor="local", address: str | None = None,
              evaluate: Evaluator | None = None, progress: bool = True, *,
              num_cpus: int | None = None, episodes_per_s: float | None = None,
              calibrate_first: bool = True, log: Callable[[str], None] | None = None,
              checkpoint_seconds: float = CHECKPOINT_SECONDS, **ray_options) -> SweepSummary:
    """Runs (or resumes) a landscape sweep into ``out_dir``.

    Before training it reports the cost (episodes, env steps, substeps) and an estimated
    time from ``episodes_per_s`` or, if that is None and ``calibrate_first``, from timing one
    generation-sized batch. Chunks are written by this process only, atomically, each batch's
    as soon as it finishes. Every ``checkpoint_seconds`` of a batch's work its trainer state is
    saved (by this process, or by the Ray worker training it when Ray runs locally: a cluster
    given by ``address`` may not see ``out_dir``, so it only stores finished batches), and a
    rerun continues the batch from there.

    Args:
        config: the sweep configuration.
        out_dir: landscape directory (created if missing).
        executor: "local", "ray", or an executor object (``evo.executors``).
        address: Ray cluster address; None starts a local Ray instance for "ray".
        evaluate: the evaluator (None: voxtaichi.evaluate_mlp, imported lazily; its name
            is recorded in the manifest). It must be picklable for "ray".
        progress: show a tqdm bar (morphologies done/total, rate, ETA, best fitness).
        num_cpus: CPUs of a local Ray instance.
        episodes_per_s: known throughput for the time estimate (skips calibration).
        calibrate_first: measure throughput when ``episodes_per_s`` is None.
        log: receives the report lines (default: stderr).
        checkpoint_seconds: work between a batch's trainer checkpoints (0: none); never
            changes a row.
        **ray_options: passed to ``RayExecutor`` (cpus_per_task, gpus_per_task, ...).

    Returns:
        A SweepSummary.

    Raises:
        SweepConfigError: if out_dir holds a sweep with other result-defining settings
            (the message names each differing field).
        LandscapeFileError: if out_dir holds foreign or corrupt files.
        DirectoryLockedError: if another process is writing out_dir.
        RecordWriteError: if a file cannot be written (disk full, read-only); what was
            stored before stays, and a rerun continues from it.
    """
    return _SweepRun(config, Path(out_dir), executor, address, evaluate, progress, num_cpus,
                     episodes_per_s, calibrate_first, log or default_log, checkpoint_seconds,
                     ray_options).run()


class _SweepRun(rundir.LongRun):
    """``run_sweep`` as a ``LongRun``: batches of morphologies, each stored when it finishes."""

    def __init__(self, config, out_dir, executor, address, evaluate, progress, num_cpus,
                 episodes_per_s, calibrate_first, log, checkpoint_seconds, ray_options):
        self.config, self.out_dir, self.evaluate, self.log = config, out_dir, evaluate, log
        self.job, self.show_progress = "sweep", progress
        self.executor_args = dict(executor=executor, address=address, num_cpus=num_cpus,
                                  log=log, **ray_options)
        self.episodes_per_s, self.calibrate_first = episodes_per_s, calibrate_first
        self.checkpoint_seconds = checkpoint_seconds

    def open(self):
        self.ids = select_ids(self.config)
        records.check_output_dir(self.out_dir)

    def prepare(self):
        config, out_dir, ids, log = self.config, self.out_dir, self.ids, self.log
        done = _prepare(out_dir, config, self.evaluate, ids)
        self.n_done = sum(hi - lo for lo, hi in done)
        self.positions = _missing(len(ids), done)
        self.digest = _settings_digest(_manifest(config, self.evaluate, len(ids)))
        resumed = _resumable(out_dir, ids, self.positions, self.digest, log)
        if not len(self.positions):
            log(f"nothing to do: all {len(ids):,} morphologies of this sweep are already in {out_dir}")
            return SweepSummary(out_dir, len(ids), self.n_done, 0, 0, None, 0.0, None)
        episodes_per_s = self.episodes_per_s
        if episodes_per_s is None and self.calibrate_first:
            episodes_per_s = calibrate(config, ids[self.positions], self.evaluate)
        self.cost = estimate_cost(config, len(self.positions), episodes_per_s)
        already = f" ({self.n_done:,} of {len(ids):,} already done)" if self.n_done else ""
        log(f"sweep {config.grid} into {out_dir}{already}: {self.cost.describe()}")
        if resumed:
            generations = sorted({int(a["state.generation"]) for _, a in resumed})
            log(f"continuing {sum(len(b) for b, _ in resumed):,} morphologies from "
                f"{len(resumed)} checkpoint(s) at generation(s) {generations} of {config.generations}")
        fresh = np.setdiff1d(self.positions, np.concatenate([b for b, _ in resumed] or [np.zeros(0, np.int64)]))
        self.batches = [b for b, _ in resumed] + [fresh[i:i + config.batch_size]
                                                  for i in range(0, len(fresh), config.batch_size)]
        self.saved = [a for _, a in resumed] + [None] * (len(self.batches) - len(resumed))
        self.best = _stored_best(out_dir, done)
        self.written = self.n_episodes = 0

    def progress(self):
        return len(self.ids), self.n_done, "morph", "sweep"

    def executor(self):
        return make_executor(**self.executor_args)

    def steps(self, runner, bar):
        config, out_dir, log = self.config, self.out_dir, self.log

        def on_generation(metrics):  # local executor only: shows progress inside a long batch
            running = metrics["best_fitness"]
            running = max(self.best, float(np.nanmax(running))) if np.isfinite(running).any() else self.best
            bar.set_postfix(best=f"{running:.4f}", gen=f"{metrics['generation'] + 1}/{config.generations}")

        local = getattr(runner, "name", None) == "local"
        shared_disk = local or getattr(runner, "address", None) is None
        if self.checkpoint_seconds > 0 and not shared_disk:
            log("trainer checkpoints are off on a Ray cluster (its workers may not see "
                f"{out_dir}); each batch is stored when it finishes")
        checkpoints = [BatchCheckpoint(out_dir / _checkpoint_name(b), b, self.digest, self.checkpoint_seconds)
                       if self.checkpoint_seconds > 0 and shared_disk else None for b in self.batches]
        tasks = [(self.ids[b], config, self.evaluate, on_generation if local else None, c, a)
                 for b, c, a in zip(self.batches, checkpoints, self.saved)]
        for index, (table, episodes, _) in runner.map_unordered(train_batch, tasks):
            self.n_episodes += episodes
            batch, offset = self.batches[index], 0
            for lo, hi in _file_ranges(batch, config.chunk_size):
                records.write_table_atomic(table.slice(offset, hi - lo),
                                           out_dir / records.chunk_name(lo, hi))
                offset += hi - lo
                self.written += 1
            store.remove_file(out_dir / _checkpoint_name(batch))
            fitness = table["best_fitness"].to_numpy()
            if np.isfinite(fitness).any():
                self.best = max(self.best, float(np.nanmax(fitness)))
            yield len(batch), {"best": rundir.best_text(self.best)}

    def stopped(self):
        return (f"{len(records.chunk_files(self.out_dir))} finished chunk file(s) kept in "
                f"{self.out_dir}, with the running batches' checkpoints", "from there")

    def finish(self, seconds):
        rate = self.n_episodes / seconds if seconds > 0 else None
        self.log(f"sweep done: {len(self.positions):,} morphologies, {self.written} chunk files, "
                 f"{format_duration(seconds)}" + (f", {rate:,.1f} episodes/s" if rate else ""))
        return SweepSummary(self.out_dir, len(self.ids), self.n_done, len(self.positions),
                            self.written, self.cost, seconds, rate)
