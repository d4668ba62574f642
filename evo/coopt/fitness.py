"""Where a co-optimization's fitness comes from: closed-loop episodes in the simulator, or a
landscape looked up (morph-only), and a generation's batch split over an executor's workers."""

from __future__ import annotations

import dataclasses
import hashlib
from pathlib import Path

import numpy as np

from evo.coopt.algorithms import LANDSCAPE, CooptConfig, CooptConfigError
from evo.evaluators import (Evaluator, answers, check_task, evaluator_name, evaluator_version,
                            on_task, resolve_evaluator)
from voxtaichi.tasks.suite import DEFAULT_TASK
from voxtaichi.morphology import bodies_from_ids, enumerate_viable


@dataclasses.dataclass(frozen=True)
class SimulatorFitness:
    """Fitness from closed-loop episodes: the evaluator runs body ids with controllers.

    Attributes:
        grid: the body grid.
        evaluate: the evaluator (``evo.evaluators``; None: voxtaichi.evaluate_mlp, looked up
            where the call runs, so a Ray worker imports it itself).
        precision, arch: passed to the evaluator.
        task: the task's name (``evo.evaluators.on_task``).
    """

    grid: str
    evaluate: Evaluator | None = None
    precision: str = "f64"
    arch: str = "cpu"
    task: str = DEFAULT_TASK
    simulates = True

    def __call__(self, body_ids: np.ndarray, weights: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(fitness float64 (n,), env_steps int64 (n,)); row i answers body_ids[i], weights[i]."""
        bodies = bodies_from_ids(body_ids, self.grid)
        out = on_task(resolve_evaluator(self.evaluate), self.task)(
            bodies, weights, precision=self.precision, arch=self.arch)
        return answers(out, len(body_ids))

    def name(self) -> str:
        return evaluator_name(self.evaluate)

    def version(self) -> int | None:
        return evaluator_version(self.evaluate)


@dataclasses.dataclass(frozen=True, eq=False)
class LandscapeFitness:
    """Fitness looked up in a landscape (morph-only): no simulation.

    Attributes:
        ids: int64 (n,) sorted morphology ids.
        fitness: float64 (n,), the fitness of each.
        source: description for the manifest (directory, column, digest).
    """

    ids: np.ndarray
    fitness: np.ndarray
    source: dict
    simulates = False

    @classmethod
    def load(cls, directory, grid: str, updated: bool = False,
             task: str = DEFAULT_TASK) -> "LandscapeFitness":
        """Reads a landscape directory (``evo.landscape.records``) covering every viable body of ``grid``.

        Raises:
            LandscapeFileError: if the directory is not a readable landscape.
            CooptConfigError: if it is of another grid or task, lacks bodies or updated values.
        """
        from evo.landscape import records

        try:
            check_task(records.read_manifest(directory) or {}, task, directory)
        except ValueError as e:
            raise CooptConfigError(str(e)) from None

        column = records.UPDATED if updated else "best_fitness"
        available = records.load_landscape(directory, columns=["morphology_id", "grid"])
        if len(available) and set(available["grid"]) != {grid}:
            raise CooptConfigError(f"{directory}: a landscape of grid(s) "
                                   f"{sorted(set(available['grid']))}, not {grid}")
        try:
            frame = records.load_landscape(directory, columns=["morphology_id", column])
        except records.LandscapeFileError as e:
            if updated:
                raise CooptConfigError(f"{directory}: no updated fitness values (--updated needs "
                                       f"a landscape with an {records.UPDATED} column)") from None
            raise e
        ids = frame["morphology_id"].to_numpy(np.int64)
        fitness = frame[column].to_numpy(np.float64)
        missing = np.setdiff1d(enumerate_viable(grid), ids)
        if len(missing):
            raise CooptConfigError(
                f"{directory}: the landscape lacks {len(missing):,} viable {grid} bodies (e.g. "
                f"{missing[:5].tolist()}); morph-only can reach every body, so it needs a sweep "
                "of all of them")
        digest = hashlib.sha256(ids.tobytes() + fitness.tobytes()).hexdigest()
        return cls(ids, fitness, {"path": str(Path(directory).resolve()), "column": column,
                                  "n_bodies": int(len(ids)), "sha256": digest})

    def __call__(self, body_ids: np.ndarray, weights: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(fitness float64 (n,), zeros int64 (n,)) of the bodies; weights are ignored."""
        index = np.searchsorted(self.ids, body_ids)
        index = np.minimum(index, len(self.ids) - 1)
        if not np.array_equal(self.ids[index], body_ids):
            raise ValueError(f"bodies not in the landscape: {body_ids[self.ids[index] != body_ids][:5]}")
        return self.fitness[index], np.zeros(len(body_ids), np.int64)

    def name(self) -> str:
        return f"landscape:{self.source['column']}"

    def version(self) -> None:
        """No evaluator runs: the landscape's data (its sha256) pins the values."""
        return None


def fitness_source(config: CooptConfig, evaluate: Evaluator | None = None):
    """The fitness of ``config``: a landscape lookup (morph-only) or the simulator."""
    if config.spec.fitness == LANDSCAPE:
        return LandscapeFitness.load(config.landscape, config.grid, config.updated, config.task)
    return SimulatorFitness(config.grid, evaluate, config.precision, config.arch, config.task)


def _evaluate_shard(source, body_ids: np.ndarray, weights: np.ndarray):
    return source(body_ids, weights)


def evaluate_in_shards(runner, source, n_shards: int, body_ids: np.ndarray, weights: np.ndarray):
    """Evaluates a batch in ``n_shards`` contiguous shards; results in input order."""
    if not source.simulates or n_shards <= 1:
        return source(body_ids, weights)
    bounds = np.linspace(0, len(body_ids), min(n_shards, len(body_ids)) + 1).astype(int)
    tasks = [(source, body_ids[a:b], weights[a:b]) for a, b in zip(bounds[:-1], bounds[1:])]
    parts: list = [None] * len(tasks)
    for index, result in runner.map_unordered(_evaluate_shard, tasks):
        parts[index] = result
    return np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts])
