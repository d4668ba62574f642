"""The batched evaluator boundary: which callable runs the robots, and its recorded name.

An evaluator is ``evaluate(bodies, weights, precision="f64", arch="cpu") -> dict`` with
``bodies`` int (N, R, C) on one grid, ``weights`` float64 (N, W) flat MLP controllers
(``evo.mlp`` layout), returning at least ``fitness`` float64 (N,) where row i answers row i,
and optionally ``env_steps`` int (N,). Each row's result must depend only on that row and be
deterministic; the trainers' batch-invariance guarantees rest on it.
"""

from __future__ import annotations

import functools
import time
from typing import Callable

import numpy as np

Evaluator = Callable[..., dict]
DEFAULT_EVALUATOR = "voxtaichi.evaluate_mlp"
# What each version of the default evaluator's arithmetic was (voxtaichi.rollout.EVALUATOR_VERSION).
# Records written before versions were recorded name the default evaluator without one: 1.
EVALUATOR_VERSIONS = {
    1: "NumPy einsum and exp in the controller, whose last bit depends on the CPU",
    2: "the portable controller: the same bits on every CPU",
}


class EvaluatorVersionError(ValueError):
    """Stored records were computed by another version of the evaluator than this checkout's."""


def _voxtaichi():
    import voxtaichi

    return voxtaichi


def default_evaluator() -> Evaluator:
    """voxtaichi.evaluate_mlp, looked up when first needed (a clear error if it is missing)."""
    evaluate = getattr(_voxtaichi(), "evaluate_mlp", None)
    if evaluate is None:
        raise RuntimeError("voxtaichi.evaluate_mlp is not available in this checkout; "
                           "pass an evaluator explicitly (evaluate=...)")
    return evaluate


def resolve_evaluator(evaluate: Evaluator | None) -> Evaluator:
    """``evaluate`` itself, or the default simulator evaluator when None."""
    return default_evaluator() if evaluate is None else evaluate


def on_task(evaluate: Evaluator, task: str) -> Evaluator:
    """``evaluate`` running ``task``: given ``task=`` on every call, except on the default task
    (Walker-v0), where it is returned as it is (so evaluators written for Walker-v0 alone keep
    working there). An evaluator for other tasks takes a ``task`` keyword (a task name)."""
    from voxtaichi.tasks.suite import DEFAULT_TASK

    return evaluate if task == DEFAULT_TASK else functools.partial(evaluate, task=task)


def task_entry(task: str) -> dict:
    """How a manifest names the task its records ran: {"name": ..., "version": ...}."""
    from voxtaichi.tasks.suite import get_task

    return {"name": task, "version": get_task(task).version}


def stored_task(manifest: dict) -> dict:
    """The task a manifest's records ran (records from before tasks were recorded ran
    Walker-v0, version 1)."""
    from voxtaichi.tasks.suite import DEFAULT_TASK

    return manifest.get("task") or {"name": DEFAULT_TASK, "version": 1}


class TaskMismatchError(ValueError):
    """Stored records ran another task (or another version of its definition)."""


def check_task(manifest: dict, task: str, directory) -> None:
    """Refuses, in one line, to add records of ``task`` to a directory of another task's.

    Raises:
        TaskMismatchError: naming both tasks.
    """
    stored, wanted = stored_task(manifest), task_entry(task)
    if stored != wanted:
        raise TaskMismatchError(
            f"{directory}: holds records of task {stored['name']} (definition version "
            f"{stored['version']}), not {wanted['name']} (version {wanted['version']}); their "
            "fitness values measure different things, so they must not be mixed: use another --out")


def answers(out: dict, n: int) -> tuple[np.ndarray, np.ndarray]:
    """An evaluator's output for ``n`` candidates, checked once for every caller.

    Returns:
        (fitness float64 (n,), env_steps int64 (n,), zeros when the evaluator gives none).

    Raises:
        ValueError: if the fitness does not have one value per candidate.
    """
    fitness = np.asarray(out["fitness"], np.float64)
    if fitness.shape != (n,):
        raise ValueError(f"evaluator returned fitness of shape {fitness.shape} for {n} candidates")
    return fitness, np.asarray(out.get("env_steps", np.zeros(n)), np.int64)


def evaluator_name(evaluate: Evaluator | None) -> str:
    """A stable name for records, e.g. "voxtaichi.evaluate_mlp" (None means the default)."""
    if evaluate is None or evaluate is getattr(_voxtaichi(), "evaluate_mlp", None):
        return DEFAULT_EVALUATOR
    if isinstance(evaluate, functools.partial):
        return f"partial({evaluator_name(evaluate.func)})"
    module = getattr(evaluate, "__module__", None) or type(evaluate).__module__
    name = getattr(evaluate, "__qualname__", None) or type(evaluate).__qualname__
    return f"{module}.{name}"


def evaluator_version(evaluate: Evaluator | None) -> int | None:
    """The arithmetic version of an evaluator: ``voxtaichi.rollout.EVALUATOR_VERSION`` for the
    default one, else the callable's ``version`` attribute (None when it has none)."""
    if evaluate is None or evaluate is getattr(_voxtaichi(), "evaluate_mlp", None):
        from voxtaichi.rollout import EVALUATOR_VERSION

        return EVALUATOR_VERSION
    return getattr(evaluate, "version", None)


def stored_evaluator_version(manifest: dict) -> int | None:
    """The evaluator version a manifest's records were computed with (1 for the default
    evaluator's records from before versions were recorded)."""
    if "evaluator_version" in manifest:
        return manifest["evaluator_version"]
    return 1 if manifest.get("evaluator") == DEFAULT_EVALUATOR else None


def check_evaluator_version(manifest: dict, version: int | None, directory) -> None:
    """Refuses, in one line, records of another evaluator version than ``version``.

    Their values are not wrong, but this checkout cannot reproduce them bit for bit, so
    resuming would mix two evaluators in one record set and verifying would report chaos as
    mismatches.

    Raises:
        EvaluatorVersionError: naming both versions and what to do.
    """
    stored = stored_evaluator_version(manifest)
    if stored == version:
        return
    what = EVALUATOR_VERSIONS.get(stored, "unknown")
    raise EvaluatorVersionError(
        f"{directory}: computed by evaluator version {stored} ({what}); this checkout evaluates "
        f"with version {version}, which gives other closed-loop fitness values: rerun into a new "
        f"directory, or use a checkout of evaluator version {stored} to resume or verify it")


def episodes_per_second(run_batch: Callable[[], object], n_episodes: int, repeats: int = 2) -> float:
    """Throughput of a batch of ``n_episodes``: ``run_batch()`` runs ``repeats`` times and the
    last run is timed, so one-off compilation for the batch's shape is excluded."""
    for _ in range(max(1, repeats)):
        start = time.perf_counter()
        run_batch()
        seconds = time.perf_counter() - start
    return n_episodes / max(seconds, 1e-9)
