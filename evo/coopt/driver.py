"""The co-optimization driver: all runs of an invocation in lockstep, one batched evaluation per
generation, every selection recorded, checkpointed and resumable.

``run_coopt(config, out_dir)`` steps every run of ``config`` one generation at a time: it asks
each run's optimizer (``evo.coopt.algorithms``), evaluates all runs' candidates in one batched evaluator
call (100 runs x 21 = 2,100 robots with the paper's AFPO settings; with Ray the batch is
split into one contiguous shard per worker), tells each run its slice, and appends the
generation's pools to the pool table (``evo.coopt.records``). Every ``checkpoint_every``
generations, and also once ``checkpoint_seconds`` of work have passed since the last time, it
writes the generations not yet stored as one chunk file and then a checkpoint of every run's
full state, both atomically, so a kill loses at most that much work. A rerun of the same
command resumes from the checkpoint and ends with exactly the records of an uninterrupted run
(with the same files when no time-based checkpoint fell in between: those only add chunk
boundaries). A run's records depend only on
(algorithm, configuration, seed, run index): the evaluator answers each row from that row
alone, so neither the other runs in the batch, nor ``run_ids``, the executor or the number of
workers change them. Only this process writes.
"""

from __future__ import annotations

import dataclasses
import os
import time
from pathlib import Path
from typing import Callable

import numpy as np
import pyarrow as pa

from evo import rundir, store
from evo.coopt import records as rec
from evo.coopt.algorithms import (LAYOUT_FIELDS, SIMULATED, CooptConfig, CooptConfigError, CooptState,
                                  body_choices, make_optimizer, random_individuals)
from evo.coopt.fitness import LandscapeFitness, evaluate_in_shards, fitness_source
from evo.coopt.learning import learn
from evo.evaluators import Evaluator, check_evaluator_version, check_task, episodes_per_second, task_entry
from evo.executors import make_executor
from evo.optimizer import Candidates
from evo.population import MUTATIONS
from evo.progress import default_log, format_duration
from evo.rng import PACKED_LEN
from evo.rundir import Cost, seconds_at
from evo.store import locking
from voxtaichi.portable import torch_capability
from voxtaichi.tasks.suite import get_task

EXECUTORS = ("local", "ray")

__all__ = ["CooptCost", "CooptSummary", "calibrate", "estimate_cost", "run_coopt"]


# --- cost ---------------------------------------------------------------------------------------

@dataclasses.dataclass(frozen=True, kw_only=True)
class CooptCost(Cost):
    """What (the rest of) an invocation costs (``evo.rundir.Cost``: episodes, env steps at
    most 500 per episode or 0 without simulation, the estimate).

    Attributes:
        n_runs: runs.
        n_generations: generations to run (the initial one counts as one).
        upper_bound: whether ``episodes`` is an upper bound (MAP-Elites: a full archive).
    """

    n_runs: int
    n_generations: int
    upper_bound: bool = False

    def describe(self) -> str:
        """One human-readable line."""
        text = (f"{self.n_runs:,} runs x {self.n_generations:,} generations: "
                f"{'<= ' if self.upper_bound else ''}{self.episodes:,} episodes")
        text += (f", <= {self.env_steps:,} env steps" if self.env_steps else
                 " (looked up, no simulation)")
        return text + self.estimate()


def estimate_cost(config: CooptConfig, first_generation: int = 0,
                  episodes_per_s: float | None = None) -> CooptCost:
    """Cost of generations ``first_generation..generations - 1`` of every run of ``config``.

    Per run: pop_size initial episodes, then pop_size + random_injection per generation
    (MAP-Elites: at most n_cells + random_injection); with learning at most that many times
    1 + episodes_per_learner, and at most ``budget_episodes``.
    """
    n_runs = len(config.runs)
    n_generations = config.generations - first_generation
    later = n_generations - (1 if first_generation == 0 else 0)
    per_run = (config.pop_size if first_generation == 0 else 0) + later * config.episodes_per_generation
    upper_bound = config.spec.archive
    if config.learning is not None:  # at most: every new individual learns
        per_run *= 1 + config.learning.episodes_per_learner
        upper_bound = True
    if config.budget_episodes is not None and config.budget_episodes < per_run:
        per_run, upper_bound = config.budget_episodes, True
    episodes = n_runs * per_run
    env_steps = episodes * get_task(config.task).horizon if config.spec.fitness == SIMULATED else 0
    return CooptCost(episodes=episodes, env_steps=env_steps, episodes_per_s=episodes_per_s,
                     seconds=seconds_at(episodes, episodes_per_s), n_runs=n_runs,
                     n_generations=n_generations, upper_bound=upper_bound)


def calibrate(config: CooptConfig, source, repeats: int = 2) -> float:
    """Episodes/s of ``source`` on one generation-sized batch of random bodies and controllers."""
    n = len(config.runs) * config.episodes_per_generation
    batch = random_individuals(n, np.random.default_rng(0), body_choices=body_choices(config),
                               grid=config.grid, n_params=config.n_params, first_uid=0,
                               task=config.task)
    return episodes_per_second(lambda: source(batch.body_id, batch.weights), n, repeats)


# --- directory ----------------------------------------------------------------------------------

def _manifest(config: CooptConfig, source, out_dir=None) -> dict:
    manifest = {"kind": rec.KIND, "algorithm": config.algorithm, "config": config.to_dict(),
                "task": task_entry(config.task), "runs": list(config.runs), "evaluator": source.name(),
                "evaluator_version": source.version(),
                "n_params": config.n_params, "n_cells": config.n_cells}
    manifest.update(pool_columns=list(rec.pool_columns(manifest)), complete=False)
    if config.learning is not None and config.learning.spec.gradient:
        manifest["torch_capability"] = torch_capability()
    if isinstance(source, LandscapeFitness):
        # relative to the records, so that a committed study names no machine's paths
        path = source.source["path"] if out_dir is None else os.path.relpath(
            source.source["path"], Path(out_dir).resolve())
        manifest["landscape"] = {**source.source, "path": path}
    return manifest


def _check_torch_kernels(stored: dict, wanted: dict, out_dir: Path) -> None:
    """Refuses, in one line, to resume gradient learning on another set of torch's CPU kernels:
    they round differently, so the records would mix two machines' results."""
    kernels, here = stored.get("torch_capability"), wanted.get("torch_capability")
    if kernels is not None and kernels != here:
        raise CooptConfigError(
            f"{out_dir}: its gradient learning ran on torch's {kernels} CPU kernels and this "
            f"machine's are {here}, which round differently (docs/landscape.md): finish these "
            f"runs on a machine with {kernels} kernels, or rerun into a new directory")


def _differences(stored: dict, wanted: dict) -> list[str]:
    """Fields that make a stored invocation another one, as "name: stored X, requested Y"."""
    a = {k: v for k, v in stored.get("config", {}).items() if k not in LAYOUT_FIELDS}
    b = {k: v for k, v in wanted["config"].items() if k not in LAYOUT_FIELDS}
    for key in ("algorithm", "runs", "evaluator"):
        a[key], b[key] = stored.get(key), wanted[key]
    a["landscape data"] = (stored.get("landscape") or {}).get("sha256")
    b["landscape data"] = (wanted.get("landscape") or {}).get("sha256")
    a.pop("landscape", None), b.pop("landscape", None)  # the path may move; the data must not
    return rundir.differences(a, b)


def _extension(stored: dict, generations: int, out_dir: Path) -> dict:
    """The stored manifest lengthened to ``generations`` (the length it had appended to
    ``extended_from``), or ``stored`` itself when it has that length; refuses to shorten. A
    run's generations never depend on how many follow, so the records are those of an
    invocation of the longer length from the start."""
    before = stored.get("config", {}).get("generations")
    if not isinstance(before, int) or before == generations:
        return stored
    if generations < before:
        raise CooptConfigError(f"{out_dir} holds {before:,} generations; --extend only lengthens "
                               f"runs, not to {generations:,}: use a new --out directory")
    return {**stored, "config": {**stored["config"], "generations": generations},
            "complete": False, "extended_from": [*stored.get("extended_from", []), before]}


def _intact(out_dir: Path, manifest: dict, config: CooptConfig) -> bool:
    """Whether a finished invocation still has every chunk and final table (one moved aside is
    recomputed by a rerun)."""
    try:
        stored = rec.stored_generations(out_dir)
    except rec.CooptFileError:
        return False
    return stored == manifest.get("generations_run", config.generations) and all(
        (out_dir / name).exists() for name in (rec.CHAMPIONS, rec.BODY_BEST))


def _check_out_dir(out_dir: Path) -> dict | None:
    """The stored manifest (None for a new or empty directory); refuses files and foreign dirs."""
    if not store.check_output_dir(out_dir, "co-optimization", rec.CooptFileError, locking.FILES):
        return None
    try:
        return rec.read_coopt_manifest(out_dir)
    except rec.CooptFileError as e:
        raise rec.CooptFileError(f"{e}; use a new --out directory") from None


@dataclasses.dataclass
class _Spending:
    """The episodes each run has spent and whether it goes on: a run with ``budget_episodes``
    stops before the generation that would exceed it, so runs may end at different
    generations. Checkpointed only when the config learns or has a budget, so other runs'
    checkpoints are as they always were."""

    episodes: np.ndarray
    active: np.ndarray
    tracked: bool

    @classmethod
    def fresh(cls, config: CooptConfig) -> "_Spending":
        n = len(config.runs)
        return cls(np.zeros(n, np.int64), np.ones(n, bool),
                   config.learning is not None or config.budget_episodes is not None)

    def arrays(self) -> dict[str, np.ndarray]:
        return {"episodes": self.episodes.copy(), "active": self.active.copy()} if self.tracked else {}


def _save_checkpoint(out_dir: Path, states: list[CooptState], generation: int,
                     spending: _Spending) -> None:
    arrays = {"generation": np.int64(generation),
              "runs": np.array([s.run for s in states], np.int64), **spending.arrays()}
    for s in states:
        arrays.update({f"run{s.run}.{k}": v for k, v in s.to_arrays().items()})
    store.save_arrays(out_dir / rec.CHECKPOINT, arrays)


CHECKPOINT_HINT = ("move it aside and rerun the same command: the run restarts at generation 0 "
                   "and checks every stored chunk against its recomputation")


def _load_checkpoint(out_dir: Path, optimizer, runs: tuple[int, ...], spending: _Spending
                     ) -> tuple[list[CooptState], int] | None:
    """(states, generation) of a checkpoint, each array's dtype and shape checked against a
    fresh state's; ``spending`` (fresh) is set to the checkpoint's."""
    path = out_dir / rec.CHECKPOINT
    if not path.exists():
        return None
    arrays = store.load_arrays(path, rec.CooptFileError, CHECKPOINT_HINT)
    expected = {"generation": np.int64(0), "runs": np.zeros(len(runs), np.int64),
                **spending.arrays()}
    for r in runs:
        expected.update({f"run{r}.{k}": np.asarray(v) for k, v in
                         optimizer.init(r).to_arrays().items()})
    expected = {k: np.asarray(v) for k, v in expected.items()}
    if "runs" in arrays and arrays["runs"].tolist() != list(runs):
        raise rec.CooptFileError(f"{path}: holds runs {arrays['runs'].tolist()[:5]}, the manifest "
                                 f"{list(runs)[:5]}; {CHECKPOINT_HINT}")
    store.check_arrays(path, arrays, expected, rec.CooptFileError, CHECKPOINT_HINT)
    try:
        states = []
        for r in runs:
            prefix = f"run{r}."
            states.append(optimizer.init(r).restored({k[len(prefix):]: v for k, v in arrays.items()
                                                      if k.startswith(prefix)}))
    except (KeyError, ValueError, TypeError) as e:
        raise rec.CooptFileError(f"{path}: not a checkpoint of these runs ({e}); "
                                 f"{CHECKPOINT_HINT}") from None
    generation = int(arrays["generation"])
    if spending.tracked:
        spending.episodes[:], spending.active[:] = arrays["episodes"], arrays["active"]
    for r, s, active in zip(runs, states, spending.active):
        codes = s.population.mutation
        problem = next((text for bad, text in [
            (s.run != r, f"holds run {s.run} under run {r}"),
            (not (s.generation == generation or not active and 0 <= s.generation < generation)
             or generation < 0, f"is at generation {s.generation}, the checkpoint's is {generation}"),
            (s.rng_state.shape != (PACKED_LEN,), f"has a random state of shape {s.rng_state.shape}"),
            (len(codes) and not 0 <= codes.min() <= codes.max() < len(MUTATIONS),
             "has mutation codes outside evo.population.MUTATIONS"),
            (not np.isfinite(s.population.weights).all(), "has controller weights that are not finite"),
        ] if bad), None)
        if problem:
            raise rec.CooptFileError(f"{path}: the state of run {r} {problem}; {CHECKPOINT_HINT}")
    return states, generation


class _ChunkEdges:
    """Where a run from ``first`` ends its pool chunks: every ``checkpoint_every`` generations,
    at the end, or when a time-based checkpoint is due; but a run that recomputes stored chunks
    (no checkpoint) ends its chunks exactly where the stored ones end and begin, whatever wrote
    them, so that each recomputed chunk can be compared with the stored one."""

    def __init__(self, config: CooptConfig, stored: list[tuple[int, int]]):
        self.every, self.total = config.checkpoint_every, config.generations
        self.stored = stored
        self.edges = {edge for span in stored for edge in span}

    def due(self, generation: int, overdue: bool) -> bool:
        if generation in self.edges:
            return True
        if any(lo < generation < hi for lo, hi in self.stored):
            return False
        return generation % self.every == 0 or generation == self.total or overdue


def _resume_point(out_dir: Path, states: list[CooptState] | None, generation: int) -> int:
    """Where the run resumes: the checkpoint's ``generation`` (chunks beyond it are dropped,
    to be recomputed), or 0 without a checkpoint (stored chunks are kept, to be checked against
    the recomputation); checks the values of every chunk kept."""
    manifest = rec.read_coopt_manifest(out_dir)
    if states is not None:
        refill = (f"move {rec.CHECKPOINT} aside and rerun the same command: the run restarts at "
                  "generation 0, rewrites the missing chunks and checks the stored ones against "
                  "their recomputation")
        try:
            stored = rec.stored_generations(out_dir)
        except rec.CooptFileError as e:
            raise rec.CooptFileError(f"{e}; {refill}") from None
        if stored < generation:
            raise rec.CooptFileError(f"{out_dir}: the checkpoint is at generation {generation} but "
                                     f"the pool chunks stop at {stored}; {refill}")
    for lo, hi, path in rec.pool_chunks(out_dir):
        if lo < generation < hi:
            raise rec.CooptFileError(f"{path}: spans the checkpoint's generation {generation}; "
                                     "not written by this driver")
        if states is not None and lo >= generation:
            path.unlink()
    rec.read_pool_chunks(out_dir, manifest, ["run"])
    return generation


# --- one generation -----------------------------------------------------------------------------

def _asks(config: CooptConfig, optimizer, states: list[CooptState], spending: _Spending
          ) -> list[tuple[int, Candidates]]:
    """(run position, candidates) of every run that goes on, its state advanced to the ask;
    a run whose generation would take its episodes past ``budget_episodes`` stops instead
    (its state stays as it was: an ask changes nothing until told)."""
    asks = []
    for i, s in enumerate(states):
        if not spending.active[i]:
            continue
        cands, asked = optimizer.ask(s)
        cost = len(cands) if config.learning is None else int(
            config.learning.episodes(cands.individuals.mutation).sum())
        if config.budget_episodes is not None and spending.episodes[i] + cost > config.budget_episodes:
            spending.active[i] = False
            continue
        states[i] = asked
        asks.append((i, cands))
    return asks


def _learn(config: CooptConfig, optimizer, states: list[CooptState], asks, fitness: np.ndarray,
           evaluate) -> tuple[np.ndarray, np.ndarray, list, int]:
    """Lifetime learning of a generation's learners, all runs in one set of searches
    (``evo.coopt.learning.learn``).

    Returns:
        (fitness after learning (n,), episodes per candidate (n,): 1 + the learning's, the
        asks: with Lamarckian inheritance revised to the learned controllers, env steps
        simulated outside ``evaluate``).
    """
    learning = config.learning
    individuals = [c.individuals for _, c in asks]
    mutation = np.concatenate([p.mutation for p in individuals])
    learns = learning.learns(mutation)
    run = np.concatenate([np.full(len(p), states[i].run) for (i, _), p in zip(asks, individuals)])
    uid = np.concatenate([p.uid for p in individuals])
    body_id = np.concatenate([p.body_id for p in individuals])
    weights = np.concatenate([p.weights for p in individuals])
    learned = learn(learning, config.grid, config.seed, np.stack([run, uid], 1)[learns],
                    body_id[learns], weights[learns], fitness[learns], evaluate, config.precision,
                    task=config.task)
    after = fitness.copy()
    after[learns] = learned.fitness
    if learning.inheritance == "lamarckian":
        weights[learns] = learned.weights
        revised, lo = [], 0
        for i, cands in asks:
            cands, states[i] = optimizer.inherit(states[i], cands, weights[lo:lo + len(cands)])
            revised.append((i, cands))
            lo += len(cands)
        asks = revised
    return after, learning.episodes(mutation), asks, learned.env_steps


# --- the run ------------------------------------------------------------------------------------

@dataclasses.dataclass(frozen=True)
class CooptSummary:
    """What a run_coopt call did.

    Attributes:
        out_dir: the records directory.
        n_runs: runs of the invocation.
        first_generation: where this call started (> 0 when it resumed).
        n_generations_run: generations this call ran.
        cost: the cost estimate of that work (None if there was nothing to do).
        seconds: wall time of the generation loop.
        evaluate_seconds: of which in the evaluator (the rest: asks, tells, records).
        episodes: episodes run (learning's included).
        env_steps: env steps run.
        best_fitness: float64 (n_runs,) each run's champion fitness at the end of the call.
    """

    out_dir: Path
    n_runs: int
    first_generation: int
    n_generations_run: int
    cost: CooptCost | None
    seconds: float
    evaluate_seconds: float
    episodes: int
    env_steps: int
    best_fitness: np.ndarray

    @property
    def overhead(self) -> float:
        """Time outside the evaluator relative to time inside it."""
        return (self.seconds - self.evaluate_seconds) / max(self.evaluate_seconds, 1e-12)


def _generation_table(algorithm: str, metrics: list[dict]) -> pa.Table:
    """The pool rows of one generation of every run (run order, then slot); with the learning
    columns when the metrics carry ``learned`` (uid, fitness before learning, episodes of the
    generation's new individuals)."""
    pools = [m["pool"] for m in metrics]
    sizes = [len(p) for p in pools]
    cat = lambda name: np.concatenate([getattr(p, name) for p in pools])  # noqa: E731
    learning = {}
    if "learned" in metrics[0]:
        before, episodes = [], []
        for m, pool in zip(metrics, pools):
            uid, fitness_before, spent = m["learned"]
            order = np.argsort(uid, kind="stable")
            at = order[np.minimum(np.searchsorted(uid, pool.uid, sorter=order), len(uid) - 1)]
            new = uid[at] == pool.uid  # born this generation (the others survived from before)
            before.append(np.where(new, fitness_before[at], np.nan))
            episodes.append(np.where(new, spent[at], 0))
        learning = {"fitness_before_learning": np.concatenate(before),
                    "episodes": np.concatenate(episodes)}
    return rec.pool_table(**learning,
        algorithm=algorithm, run=np.repeat([m["run"] for m in metrics], sizes),
        generation=np.full(sum(sizes), metrics[0]["generation"]),
        slot=np.concatenate([np.arange(n) for n in sizes]), uid=cat("uid"),
        parent_uid=cat("parent_uid"), body_id=cat("body_id"), mutation=cat("mutation"),
        fitness=cat("fitness"), age=cat("age"), cell=cat("cell"),
        selected=np.concatenate([m["selected"] for m in metrics]))


def _write_pool_chunk(out_dir: Path, tables: list[pa.Table], lo: int, hi: int,
                      manifest: dict) -> None:
    """Writes the chunk of generations lo..hi-1, or, if one is stored, checks that it holds
    exactly these rows (a rerun without checkpoint recomputes what is stored)."""
    table = pa.concat_tables(tables)
    order = np.lexsort((table["slot"].to_numpy(), table["generation"].to_numpy(),
                        table["run"].to_numpy()))
    table, path = table.take(pa.array(order)), out_dir / rec.pool_chunk_name(lo, hi)
    if not path.exists():
        store.write_table_atomic(table, path)
        return
    stored = store.read_tables([path], None, rec.CooptFileError, hint=rec.POOL_HINT, check=lambda
                               p, t: rec.check_pool_rows(p, t, lo, hi, manifest))
    if not store.same_table(stored, table):
        raise rec.CooptFileError(f"{path}: differs from its recomputation; the directory mixes "
                                 "records of different runs: use a new --out directory")


def _finish(out_dir: Path, config: CooptConfig, optimizer, states, manifest: dict,
            generation: int, spending: _Spending) -> None:
    """Champions, per-body bests, and the manifest marked complete (with each run's episodes
    and generations when they are tracked: learning or a budget)."""
    champions = [optimizer.champion(s) for s in states]
    store.write_table_atomic(rec.champions_table(
        algorithm=config.algorithm, run=[s.run for s in states],
        uid=[c.uid[0] for c in champions], body_id=[c.body_id[0] for c in champions],
        fitness=[c.fitness[0] for c in champions],
        weights=np.concatenate([c.weights for c in champions])), out_dir / rec.CHAMPIONS)
    best = None
    for _, _, path in rec.pool_chunks(out_dir):  # streaming: one chunk at a time
        part = rec.body_best_table(store.read_tables([path], ["run", "body_id", "fitness"],
                                                     rec.CooptFileError))
        if best is not None:
            part = rec.body_best_table(pa.concat_tables([best, part]).rename_columns(
                ["run", "body_id", "fitness"]))
        best = part
    store.write_table_atomic(best, out_dir / rec.BODY_BEST)
    if spending.tracked:
        manifest = {**manifest, "generations_run": generation,
                    "run_generations": [int(s.generation) for s in states],
                    "run_episodes": [int(e) for e in spending.episodes]}
    store.write_manifest(out_dir, {**manifest, "complete": True}, format=rec.FORMAT,
                         version=rec.FORMAT_VERSION)


def run_coopt(config: CooptConfig, out_dir, *, executor="local", address: str | None = None,
              evaluate: Evaluator | None = None, progress: bool = True,
              num_cpus: int | None = None, workers: int | None = None,
              episodes_per_s: float | None = None, calibrate_first: bool = True,
              log: Callable[[str], None] | None = None, checkpoint_seconds: float = 300.0,
              extend: bool = False, **ray_options) -> CooptSummary:
    """Runs (or resumes) every run of a co-optimization into ``out_dir``.

    Before starting it reports the cost (episodes, env steps) and an estimated time from
    ``episodes_per_s`` or, if that is None and ``calibrate_first``, from timing one
    generation-sized batch; a tqdm bar shows the generation, the best fitness so far and the ETA.

    Args:
        config: the invocation (algorithm, settings, runs).
        out_dir: records directory (created if missing; resumed if it holds this invocation).
        executor: "local", "ray" or an executor object (``evo.executors``); Ray splits each
            generation's batch over its workers. morph-only always looks fitness up here.
        address: Ray cluster address (None starts a local Ray instance).
        evaluate: the evaluator (None: voxtaichi.evaluate_mlp); picklable for Ray.
        progress: show the progress bar.
        num_cpus: CPUs of a local Ray instance.
        workers: shards per generation with Ray (default: the cluster's task slots).
        episodes_per_s: known throughput for the estimate (skips the calibration).
        calibrate_first: time one batch when ``episodes_per_s`` is None.
        log: receives the report lines (default: stderr).
        checkpoint_seconds: work after which a chunk and a checkpoint are also written
            between the ``checkpoint_every`` ones (0: only those); never changes a record.
        extend: if ``out_dir`` holds this invocation with fewer generations, run its runs on
            to ``config.generations`` (the records equal a run of that length from the start;
            the stored files gain a chunk boundary where the shorter run ended).
        **ray_options: passed to ``RayExecutor`` (cpus_per_task, gpus_per_task, ...).

    Returns:
        A CooptSummary.

    Raises:
        CooptConfigError: if ``out_dir`` holds another invocation (naming each differing
            field) or an option is invalid.
        CooptFileError: if ``out_dir`` holds foreign or corrupt files.
        DirectoryLockedError: if another process is writing ``out_dir``.
        RecordWriteError: if a file cannot be written (disk full, read-only); the chunks and
            the checkpoint written before stay, and a rerun continues from them.
    """
    return _CooptRun(config, Path(out_dir), executor, address, evaluate, progress, num_cpus,
                     workers, episodes_per_s, calibrate_first, log or default_log,
                     checkpoint_seconds, extend, ray_options).run()


class _CooptRun(rundir.LongRun):
    """``run_coopt`` as a ``LongRun``: every run steps one generation at a time, in one batch;
    pool chunks and checkpoints are stored at the chunk edges."""

    def __init__(self, config, out_dir, executor, address, evaluate, progress, num_cpus, workers,
                 episodes_per_s, calibrate_first, log, checkpoint_seconds, extend, ray_options):
        self.config, self.out_dir, self.evaluate, self.log = config, out_dir, evaluate, log
        self.job, self.show_progress = f"coopt {config.algorithm}", progress
        self.executor_name, self.workers = executor, workers
        self.executor_args = dict(address=address, num_cpus=num_cpus, log=log, **ray_options)
        self.episodes_per_s, self.calibrate_first = episodes_per_s, calibrate_first
        self.checkpoint_seconds, self.extend = checkpoint_seconds, extend

    def open(self):
        config, out_dir, log = self.config, self.out_dir, self.log
        stored = _check_out_dir(out_dir)
        self.source = source = fitness_source(config, self.evaluate)
        self.manifest = manifest = _manifest(config, source, out_dir)
        on_disk = stored
        if stored is not None:
            stored = _extension(stored, config.generations, out_dir) if self.extend else stored
            if "extended_from" in stored:
                manifest["extended_from"] = stored["extended_from"]
            check_task(stored, config.task, out_dir)
            if stored.get("evaluator") == manifest["evaluator"] and source.simulates:
                check_evaluator_version(stored, manifest["evaluator_version"], out_dir)
            _check_torch_kernels(stored, manifest, out_dir)
            diff = _differences(stored, manifest)
            hint = (" (or --extend, to run the stored runs on to the requested generations)"
                    if [d.split(":")[0] for d in diff] == ["generations"] else "")
            rundir.refuse_differences(out_dir, "another co-optimization", diff, CooptConfigError, hint)
            if stored.get("complete") and _intact(out_dir, stored, config):
                log(f"nothing to do: all {len(config.runs)} runs of this {config.algorithm} "
                    f"co-optimization are complete in {out_dir}")
                return CooptSummary(out_dir, len(config.runs), config.generations, 0, None, 0.0,
                                    0.0, 0, 0, rec.load_champions(out_dir)["fitness"].to_numpy())
        self.write_manifest = stored is None or stored is not on_disk  # new, or lengthened by --extend
        self.optimizer = make_optimizer(config)
        if isinstance(self.executor_name, str) and self.executor_name not in EXECUTORS:
            raise CooptConfigError(f"--executor must be one of {', '.join(EXECUTORS)}, "
                                   f"got {self.executor_name!r}")
        if self.episodes_per_s is None and self.calibrate_first and source.simulates:
            # before any file is written, so that e.g. an unavailable --arch leaves nothing behind
            log(f"timing one generation's batch of the evaluator ({config.precision}, "
                f"{config.arch}) for the estimate...")
            self.episodes_per_s = calibrate(config, source)

    def prepare(self):
        config, out_dir, optimizer = self.config, self.out_dir, self.optimizer
        if self.write_manifest:
            store.write_manifest(out_dir, self.manifest, format=rec.FORMAT, version=rec.FORMAT_VERSION)
        self.spending = _Spending.fresh(config)
        loaded = _load_checkpoint(out_dir, optimizer, config.runs, self.spending)
        states, first = loaded if loaded is not None else (None, 0)
        first = _resume_point(out_dir, states, first)
        self.states = states if states is not None else [optimizer.init(r) for r in config.runs]
        self.first = self.generation = self.chunk_lo = first
        self.edges = _ChunkEdges(config, [(lo, hi) for lo, hi, _ in rec.pool_chunks(out_dir)])
        self.cost = estimate_cost(config, first, self.episodes_per_s)
        resumed = f", resuming at generation {first}" if first else ""
        self.log(f"coopt {config.algorithm} {config.grid} into {out_dir}{resumed}: {self.cost.describe()}")
        self.env_steps, self.evaluate_seconds = 0, 0.0
        self.spent_before = int(self.spending.episodes.sum())
        self.best = np.array([np.nan] * len(self.states)) if first == 0 else np.array(
            [optimizer.champion(s).fitness[0] for s in self.states])

    def executor(self):
        return make_executor(self.executor_name, **self.executor_args)

    def progress(self):
        config = self.config
        if config.budget_episodes is None:
            return config.generations, self.first, "gen", config.algorithm
        # runs end by their budget: count episodes, so that the ETA means something
        return (len(self.states) * config.budget_episodes, int(self.spending.episodes.sum()), "ep",
                config.algorithm)

    def _evaluate_batch(self, runner, n_shards, body_ids, weights):
        t0 = time.perf_counter()
        fitness, steps = evaluate_in_shards(runner, self.source, n_shards, body_ids, weights)
        self.evaluate_seconds += time.perf_counter() - t0
        self.env_steps += int(steps.sum())
        return fitness, steps

    def _store(self, tables) -> None:
        """A pool chunk of the generations since the last one, and a checkpoint after it."""
        _write_pool_chunk(self.out_dir, tables, self.chunk_lo, self.generation, self.manifest)
        _save_checkpoint(self.out_dir, self.states, self.generation, self.spending)
        self.chunk_lo = self.generation

    def steps(self, runner, bar):
        config, optimizer, states, spending = self.config, self.optimizer, self.states, self.spending
        n_shards = 1 if not self.source.simulates else (self.workers or runner.n_slots())

        def evaluate_batch(body_ids, weights):
            return self._evaluate_batch(runner, n_shards, body_ids, weights)

        tables: list[pa.Table] = []
        last_checkpoint = time.perf_counter()
        while self.generation < config.generations and spending.active.any():
            asks = _asks(config, optimizer, states, spending)
            if not asks:
                break
            body_ids = np.concatenate([c.individuals.body_id for _, c in asks])
            weights = np.concatenate([c.individuals.weights for _, c in asks])
            before = fitness = evaluate_batch(body_ids, weights)[0]
            spent = np.ones(len(fitness), np.int64)
            if config.learning is not None:
                fitness, spent, asks, elsewhere = _learn(config, optimizer, states, asks,
                                                         fitness, evaluate_batch)
                self.env_steps += elsewhere
            metrics, lo = [], 0
            for i, cands in asks:
                rows = slice(lo, lo + len(cands))
                states[i], m = optimizer.tell(states[i], cands, fitness[rows])
                if config.learning is not None:
                    m["learned"] = (cands.individuals.uid, np.where(
                        spent[rows] > 1, before[rows], np.nan), spent[rows])
                spending.episodes[i] += int(spent[rows].sum())
                lo += len(cands)
                m["run"] = states[i].run
                self.best[i] = m["best_fitness"]
                metrics.append(m)
            tables.append(_generation_table(config.algorithm, metrics))
            self.generation += 1
            overdue = 0 < self.checkpoint_seconds <= time.perf_counter() - last_checkpoint
            if self.edges.due(self.generation, overdue):
                self._store(tables)
                tables = []
                last_checkpoint = time.perf_counter()
            yield (1 if config.budget_episodes is None else int(spent.sum()),
                   {"best": rundir.best_text(self.best),
                    **({} if config.budget_episodes is None else {"gen": self.generation})})
        if tables:  # every run stopped at its budget before the last generation
            self._store(tables)
        _finish(self.out_dir, config, optimizer, states, self.manifest, self.generation, spending)

    def stopped(self):
        chunk_lo, generation, out_dir = self.chunk_lo, self.generation, self.out_dir
        kept = (f"generations 0..{chunk_lo - 1} of every run stored in {out_dir} with a "
                "checkpoint" if chunk_lo else f"no generation stored yet in {out_dir}")
        lost = ("" if generation == chunk_lo else
                f", its generations {chunk_lo}..{generation - 1} since then are not")
        return f"{kept}{lost}; generation {generation} was running", f"from generation {chunk_lo}"

    def finish(self, seconds):
        config, spending = self.config, self.spending
        budget = ("" if config.budget_episodes is None else
                  f", each run to its budget of {config.budget_episodes:,} episodes (spent "
                  f"{int(spending.episodes.min()):,}..{int(spending.episodes.max()):,})")
        self.log(f"coopt done: {len(self.states)} runs, generations {self.first}..{self.generation - 1}"
                 f"{budget} in {format_duration(seconds)} ({format_duration(self.evaluate_seconds)} "
                 f"evaluating); best fitness {np.nanmax(self.best):.4f}; records in {self.out_dir}")
        return CooptSummary(self.out_dir, len(self.states), self.first, self.generation - self.first,
                            self.cost, seconds, self.evaluate_seconds,
                            int(spending.episodes.sum()) - self.spent_before, self.env_steps,
                            self.best.copy())
