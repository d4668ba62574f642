"""The landscape sweep: AFPO controller training for every selected morphology, resumable.

``run_sweep`` trains controllers for a selection of viable morphologies (all of a grid,
explicit ids, a seeded sample, or the first ``limit``), ``batch_size`` morphologies per
simulator batch, and stores one row per morphology (``evo.records``) in chunk files of
``chunk_size`` rows, each written atomically once all its rows are done. A row depends only
on its morphology id and the result-defining configuration, never on batch size, chunk
size, executor or worker count, so an interrupted sweep (even by SIGKILL) rerun with the
same arguments recomputes only the missing chunks and ends with exactly the rows of an
uninterrupted run.
"""

from __future__ import annotations

import dataclasses
import json
import time
from pathlib import Path
from typing import Callable

import numpy as np
import pyarrow as pa

from evo import locking, records
from evo.afpo import AFPOConfig, train_controllers
from evo.es import ESConfig
from evo.evaluators import Evaluator, episodes_per_second, evaluator_name, resolve_evaluator
from evo.executors import make_executor
from evo.mlp import grid_name, init_weights
from evo.progress import default_log, format_duration
from evo.records import load_landscape  # re-exported: the sweep's reader
from evo.id_lists import check_viable
from voxtaichi.morphology import bodies_from_ids, count_materials, enumerate_viable
from voxtaichi.physics.constants import SUBSTEPS
from voxtaichi.tasks.walker import MAX_ENV_STEPS

__all__ = ["SweepConfig", "SweepConfigError", "SweepCost", "SweepSummary", "calibrate",
           "estimate_cost", "load_landscape", "run_sweep", "select_ids", "train_batch"]

LAYOUT_FIELDS = ("batch_size", "chunk_size")  # config fields that never change results
TRAINERS = ("afpo-paper", "pgpe")


class SweepConfigError(ValueError):
    """An output directory holds a sweep made with a different configuration."""


@dataclasses.dataclass(frozen=True)
class SweepConfig:
    """Configuration of a landscape sweep.

    Attributes:
        grid: morphology grid, "RxC" (stored canonically, e.g. "3x3").
        trainer: "afpo-paper" (the paper's AFPO, ``evo.afpo``) or "pgpe" (``evo.es``, the
            same network and episode budget).
        generations: trainer generations, the initial population included (the paper's 300:
            6,299 episodes per morphology and a 300-value fitness curve).
        pop_size: AFPO population per morphology.
        sigma: mutation noise standard deviation (PGPE: the initial search deviation).
        n_newcomers: random controllers injected per generation (AFPO only; PGPE evaluates
            its centre instead, one episode per generation too).
        seed: run seed; morphology m's stream is SeedSequence([seed, m]); also seeds ``sample``.
        precision: simulator float precision ("f64" or "f32"), passed to the evaluator.
        arch: simulator backend ("cpu", "cuda", ...), passed to the evaluator.
        batch_size: morphologies trained together in one simulator batch (does not change results).
        chunk_size: morphologies per stored chunk file (does not change results).
        save_controllers: also store each morphology's best weights.
        ids: explicit morphology ids (sorted and deduplicated); None selects all viable ids.
        sample: draw this many ids (seeded by ``seed``) from the selection.
        limit: keep only the first ``limit`` ids (after ``sample``).
    """

    grid: str = "3x3"
    trainer: str = "afpo-paper"
    generations: int = 300
    pop_size: int = 20
    sigma: float = 0.1
    n_newcomers: int = 1
    seed: int = 0
    precision: str = "f64"
    arch: str = "cpu"
    batch_size: int = 64
    chunk_size: int = 1000
    save_controllers: bool = False
    ids: tuple[int, ...] | None = None
    sample: int | None = None
    limit: int | None = None

    def __post_init__(self):
        object.__setattr__(self, "grid", grid_name(self.grid))
        if self.ids is not None:
            unique = np.unique(np.asarray(self.ids, np.int64))
            object.__setattr__(self, "ids", tuple(int(i) for i in unique))
        for name in ("batch_size", "chunk_size"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        for name in ("sample", "limit"):
            if getattr(self, name) is not None and getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
        if self.trainer not in TRAINERS:
            raise ValueError(f"unknown trainer {self.trainer!r}; choose one of {', '.join(TRAINERS)}")
        _ = self.trainer_config  # validates the trainer's fields

    @property
    def trainer_config(self) -> AFPOConfig | ESConfig:
        """The controller trainer's settings for this sweep."""
        if self.trainer == "pgpe":
            return ESConfig(pop_size=self.pop_size, generations=self.generations,
                            stdev_init=self.sigma)
        return AFPOConfig(pop_size=self.pop_size, generations=self.generations, sigma=self.sigma,
                          n_newcomers=self.n_newcomers)

    def to_dict(self) -> dict:
        """JSON-ready fields (ids as a list)."""
        out = dataclasses.asdict(self)
        out["ids"] = None if self.ids is None else list(self.ids)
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
    else:
        ids = enumerate_viable(config.grid)
    if config.sample is not None:
        if config.sample > len(ids):
            raise ValueError(f"sample={config.sample} exceeds the {len(ids)} selected ids")
        ids = np.sort(np.random.default_rng(config.seed).choice(ids, config.sample, replace=False))
    if config.limit is not None:
        ids = ids[:config.limit]
    return ids


@dataclasses.dataclass(frozen=True)
class SweepCost:
    """What a sweep costs.

    Attributes:
        n_morphologies: morphologies to train.
        episodes: episodes, n_morphologies * (pop_size + (generations - 1) * (pop_size + n_newcomers)).
        env_steps: env steps if no episode ends early (500 per episode): an upper bound.
        substeps: physics substeps, 30 per env step (upper bound).
        episodes_per_s: throughput the estimate uses, or None.
        seconds: estimated wall time, or None without a throughput.
    """

    n_morphologies: int
    episodes: int
    env_steps: int
    substeps: int
    episodes_per_s: float | None = None
    seconds: float | None = None

    def describe(self) -> str:
        """One human-readable line."""
        per_morphology = self.episodes // max(self.n_morphologies, 1)
        text = (f"{self.n_morphologies:,} morphologies x {per_morphology:,} "
                f"episodes = {self.episodes:,} episodes, <= {self.env_steps:,} env steps, "
                f"<= {self.substeps:,} substeps")
        if self.seconds is not None:
            text += (f"; estimated {format_duration(self.seconds)} at "
                     f"{self.episodes_per_s:,.1f} episodes/s")
        return text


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
    env_steps = episodes * MAX_ENV_STEPS
    seconds = None if not episodes_per_s else episodes / episodes_per_s
    return SweepCost(n, episodes, env_steps, env_steps * SUBSTEPS,
                     episodes_per_s, seconds)


def calibrate(config: SweepConfig, ids: np.ndarray, evaluate: Evaluator | None = None,
              repeats: int = 2) -> float:
    """Measures evaluator throughput on one generation-sized batch of the sweep's bodies.

    The batch is ``batch_size`` morphologies x (pop_size + n_newcomers) random controllers,
    the shape training uses. It runs ``repeats`` times and the last run is timed, so one-off
    compilation for that shape is excluded (and later reused by training in this process).

    Returns:
        Episodes per second.
    """
    evaluate = resolve_evaluator(evaluate)
    ids = np.asarray(ids, np.int64)[:config.batch_size]
    n_cands = config.pop_size + config.n_newcomers
    bodies = np.repeat(bodies_from_ids(ids, config.grid), n_cands, axis=0)
    weights = init_weights(np.random.default_rng(0), len(bodies), config.grid)
    return episodes_per_second(
        lambda: evaluate(bodies, weights, precision=config.precision, arch=config.arch),
        len(bodies), repeats)


def train_batch(ids: np.ndarray, config: SweepConfig, evaluate: Evaluator | None = None,
                on_generation: Callable[[dict], None] | None = None) -> tuple[pa.Table, int, int]:
    """Trains controllers for a batch of morphologies and returns their landscape rows.

    Args:
        ids: int64 (M,) sorted ids.
        config: the sweep configuration.
        evaluate: the evaluator (None: voxtaichi.evaluate_mlp).
        on_generation: called with each generation's AFPO metrics.

    Returns:
        (table with M rows in ids order, episodes run, env steps run).
    """
    bodies = bodies_from_ids(ids, config.grid)
    result = train_controllers(bodies, ids, resolve_evaluator(evaluate), seed=config.seed,
                               config=config.trainer_config, precision=config.precision, arch=config.arch,
                               callback=on_generation)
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


def _manifest(config: SweepConfig, evaluate, n_total: int) -> dict:
    return {"kind": "sweep", "trainer": config.trainer_config.manifest_entry(),
            "config": config.to_dict(), "evaluator": evaluator_name(evaluate),
            "n_morphologies": n_total}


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
    a.update({k: stored.get(k) for k in ("evaluator", "n_morphologies")})
    b.update({k: wanted[k] for k in ("evaluator", "n_morphologies")})
    ignored = (*LAYOUT_FIELDS, "trainer")  # the trainer is compared by its manifest entry
    names = [k for k in b if k not in ignored] + [k for k in a if k not in b and k not in ignored]
    return [f"{k}: stored {a.get(k)!r}, requested {b.get(k)!r}" for k in names if a.get(k) != b.get(k)]


def _prepare(out_dir: Path, config: SweepConfig, evaluate, ids: np.ndarray) -> list[tuple[int, int]]:
    """Creates or checks the directory; returns the (lo, hi) position ranges already stored."""
    out_dir.mkdir(parents=True, exist_ok=True)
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
        diff = _differences(stored, manifest)
        if diff:
            raise SweepConfigError(
                f"{out_dir} already holds a sweep with a different configuration; differing "
                f"fields: {'; '.join(diff)}. Use a new output directory or the stored settings.")
    records.remove_partial_files(out_dir)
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


def _pieces(n_total: int, done: list[tuple[int, int]], chunk_size: int) -> list[tuple[int, int]]:
    """Missing position ranges, split at multiples of chunk_size: the chunk files to write."""
    pieces, cursor = [], 0
    for lo, hi in [*done, (n_total, n_total)]:
        start = cursor
        while start < lo:
            end = min(lo, (start // chunk_size + 1) * chunk_size)
            pieces.append((start, end))
            start = end
        cursor = max(cursor, hi)
    return pieces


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
              **ray_options) -> SweepSummary:
    """Runs (or resumes) a landscape sweep into ``out_dir``.

    Before training it reports the cost (episodes, env steps, substeps) and an estimated
    time from ``episodes_per_s`` or, if that is None and ``calibrate_first``, from timing one
    generation-sized batch. Chunks are written by this process only, atomically.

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
        **ray_options: passed to ``RayExecutor`` (cpus_per_task, gpus_per_task, ...).

    Returns:
        A SweepSummary.

    Raises:
        SweepConfigError: if out_dir holds a sweep with other result-defining settings
            (the message names each differing field).
        LandscapeFileError: if out_dir holds foreign or corrupt files.
        DirectoryLockedError: if another process is writing out_dir.
    """
    from tqdm import tqdm

    log = log or default_log
    out_dir = Path(out_dir)
    ids = select_ids(config)
    with locking.hold_directory(out_dir, "sweep", log):
        done = _prepare(out_dir, config, evaluate, ids)
        n_done = sum(hi - lo for lo, hi in done)
        pieces = _pieces(len(ids), done, config.chunk_size)
        if not pieces:
            log(f"nothing to do: all {len(ids):,} morphologies of this sweep are already in {out_dir}")
            return SweepSummary(out_dir, len(ids), n_done, 0, 0, None, 0.0, None)
        positions = np.concatenate([np.arange(lo, hi) for lo, hi in pieces])
        if episodes_per_s is None and calibrate_first:
            episodes_per_s = calibrate(config, ids[positions], evaluate)
        cost = estimate_cost(config, len(positions), episodes_per_s)
        resumed = f" ({n_done:,} of {len(ids):,} already done)" if n_done else ""
        log(f"sweep {config.grid} into {out_dir}{resumed}: {cost.describe()}")

        batches = [positions[i:i + config.batch_size] for i in range(0, len(positions), config.batch_size)]
        starts = np.array([lo for lo, _ in pieces])
        buffers: dict[int, list[pa.Table]] = {}
        filled = np.zeros(len(pieces), np.int64)
        best = _stored_best(out_dir, done)
        bar = tqdm(total=len(ids), initial=n_done, unit="morph", disable=not progress,
                   dynamic_ncols=True, desc="sweep")

        def on_generation(metrics):  # local executor only: shows progress inside a long batch
            running = metrics["best_fitness"]
            running = max(best, float(np.nanmax(running))) if np.isfinite(running).any() else best
            bar.set_postfix(best=f"{running:.4f}", gen=f"{metrics['generation'] + 1}/{config.generations}")

        runner = make_executor(executor, address=address, num_cpus=num_cpus, **ray_options)
        local = getattr(runner, "name", None) == "local"
        tasks = [(ids[b], config, evaluate, on_generation if local else None) for b in batches]
        written = n_episodes = 0
        start = time.perf_counter()
        try:
            with runner:
                for index, (table, episodes, _) in runner.map_unordered(train_batch, tasks):
                    n_episodes += episodes
                    owner = np.searchsorted(starts, batches[index], side="right") - 1
                    for piece in np.unique(owner):
                        buffers.setdefault(piece, []).append(table.filter(pa.array(owner == piece)))
                        filled[piece] += int(np.sum(owner == piece))
                        lo, hi = pieces[piece]
                        if filled[piece] == hi - lo:
                            chunk = pa.concat_tables(buffers.pop(piece)).sort_by("morphology_id")
                            records.write_table_atomic(chunk, out_dir / records.chunk_name(lo, hi))
                            written += 1
                    fitness = table["best_fitness"].to_numpy()
                    if np.isfinite(fitness).any():
                        best = max(best, float(np.nanmax(fitness)))
                    bar.set_postfix(best=f"{best:.4f}", refresh=False)
                    bar.update(len(batches[index]))
        finally:
            bar.close()
        seconds = time.perf_counter() - start
        rate = n_episodes / seconds if seconds > 0 else None
        log(f"sweep done: {len(positions):,} morphologies, {written} chunk files, {format_duration(seconds)}"
            + (f", {rate:,.1f} episodes/s" if rate else ""))
        return SweepSummary(out_dir, len(ids), n_done, len(positions), written, cost, seconds, rate)

