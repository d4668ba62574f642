"""The gradient-against-AFPO experiment: both trainers train the same bodies with the same
simulated env steps, and the gradient's best controllers are re-evaluated by the evaluator AFPO's
fitness comes from (``cli.py grad compare``; ``analysis.grad_summary`` draws and tabulates it).
"""

from __future__ import annotations

import dataclasses
import time
from typing import Callable

import numpy as np

from evo.evaluators import Evaluator, on_task, resolve_evaluator
from voxtaichi.tasks.suite import DEFAULT_TASK
from evo.trainers.afpo import AFPOConfig, train_controllers
from evo.trainers.gradient import GradConfig, open_loop_cell_actions, train_gradient


def compare(bodies: np.ndarray, morphology_ids, *, seed: int, afpo: AFPOConfig = AFPOConfig(pop_size=8, generations=5),
            grad: GradConfig = GradConfig(), max_iterations: int | None = None,
            callback: Callable[[str, dict], None] | None = None,
            evaluate: Evaluator | None = None, task: str = DEFAULT_TASK) -> dict:
    """Gradient training against AFPO on the same bodies with the same simulated env steps.

    Both optimise the fitness of episodes of `grad.horizon` env steps (500: the paper's).
    AFPO runs first (the paper's trainer, `evo.trainers.afpo.train_controllers` with
    `evaluate`, default `voxtaichi.evaluate_mlp`); every episode's env steps are counted per body. Gradient training
    then runs until every body has simulated at least as many env steps (`grad.iterations` is
    ignored), or for `max_iterations` (default: 4 x AFPO's episodes; episodes that end early,
    unstable, make a body's budget take more iterations); each body's curve is cut at its AFPO
    budget. Both
    curves are best-so-far fitness against cumulative env steps. The best gradient controller
    of each body is re-evaluated with `evaluate` (MLP) or `voxtaichi.rollout_open_loop` (open
    loop), the evaluators AFPO's fitness comes from.

    Returns:
        A JSON-serialisable dict: config (grad.iterations: the gradient iterations run; and the
        cap, max_iterations), per body (morphology_id, body, afpo and grad curves
        as {env_steps, best_fitness}, final best fitness of both, the re-evaluated gradient
        fitness, seconds of both).
    """
    import voxtaichi

    evaluate = on_task(resolve_evaluator(evaluate), task)
    bodies = np.asarray(bodies)
    ids = np.asarray(morphology_ids, np.int64).reshape(-1)
    n_bodies = len(ids)
    afpo_steps, afpo_best = [], []

    def counting(batch, weights, **kw):
        out = evaluate(batch, weights, max_env_steps=grad.horizon, **kw)
        afpo_steps.append(np.asarray(out["env_steps"]).reshape(n_bodies, -1).sum(axis=1))
        return out

    def afpo_log(metrics):
        afpo_best.append(metrics["best_fitness"])
        if callback is not None:
            callback("afpo", metrics)

    start = time.perf_counter()
    train_controllers(bodies, ids, counting, seed=seed, config=afpo, precision=grad.precision,
                      callback=afpo_log, task=task)
    afpo_seconds = time.perf_counter() - start
    afpo_steps = np.cumsum(afpo_steps, axis=0)          # (generations, M)
    afpo_best = np.stack(afpo_best)
    budget = afpo_steps[-1]
    cap = max_iterations or 4 * afpo.episodes_per_morphology
    result = train_gradient(bodies, ids, seed=seed, config=dataclasses.replace(grad, iterations=cap),
                            env_step_budget=budget, task=task,
                            callback=None if callback is None else (lambda m: callback("grad", m)))
    grad_steps = np.cumsum(result.env_steps, axis=0)
    grad_best = np.maximum.accumulate(result.fitness, axis=0)
    if grad.open_loop:
        recheck = voxtaichi.rollout_open_loop(bodies, open_loop_cell_actions(bodies, result.best_params, grad.horizon),
                                              max_env_steps=grad.horizon, precision=grad.precision,
                                              task=task)["fitness"]
    else:
        recheck = evaluate(bodies, result.best_params, precision=grad.precision,
                           max_env_steps=grad.horizon)["fitness"]
    rows = []
    for m in range(n_bodies):
        keep = grad_steps[:, m] <= budget[m]
        keep[0] = True
        rows.append(dict(
            morphology_id=int(ids[m]), body=bodies[m].tolist(),
            afpo=dict(env_steps=afpo_steps[:, m].tolist(), best_fitness=afpo_best[:, m].tolist()),
            grad=dict(env_steps=grad_steps[keep, m].tolist(), best_fitness=grad_best[keep, m].tolist(),
                      fitness=result.fitness[keep, m].tolist(), grad_norm=result.grad_norm[keep, m].tolist()),
            afpo_best=float(afpo_best[-1, m]), grad_best=float(grad_best[keep, m][-1]),
            grad_best_reevaluated=float(recheck[m])))
    ran = dataclasses.replace(grad, iterations=len(result.fitness))      # the iterations run
    config = dict(seed=seed, afpo=dataclasses.asdict(afpo), grad=dataclasses.asdict(ran),
                  max_iterations=cap)
    if task != DEFAULT_TASK:                 # reports of Walker-v0 stay as they were
        config["task"] = task
    return dict(config=config,
                afpo_seconds=afpo_seconds, grad_seconds=result.seconds, bodies=rows)
