"""Evaluators the benchmarks wrap or stand in for the simulator with (``evo.evaluators``' call
shape): a timing wrapper, and two that cost almost nothing, to isolate a driver's own work."""

from __future__ import annotations

import time

import numpy as np


class TimedEvaluator:
    """Wraps an evaluator: accumulates its seconds and keeps the last batch it ran."""

    def __init__(self, evaluate):
        self.evaluate, self.seconds, self.last = evaluate, 0.0, None

    def __call__(self, bodies, weights, precision="f64", arch="cpu"):
        self.last = (bodies.copy(), weights.copy())
        start = time.perf_counter()
        out = self.evaluate(bodies, weights, precision=precision, arch=arch)
        self.seconds += time.perf_counter() - start
        return out


def free_evaluator(bodies, weights, precision="f64", arch="cpu"):
    """Costs (almost) nothing: a fitness read off the first weight, 500 env steps an episode."""
    return {"fitness": weights[:, 0].copy(), "env_steps": np.full(len(weights), 500)}


def stand_in_evaluator(bodies, weights, precision="f64", arch="cpu"):
    """Cheap, deterministic, body- and controller-dependent fitness (for record sizes)."""
    code = bodies.reshape(len(bodies), -1).astype(np.float64) @ (np.arange(bodies[0].size) + 1.0)
    fitness = np.tanh(weights @ np.cos(np.arange(weights.shape[1]) * 0.1) / 10.0) - 0.001 * code
    return {"fitness": fitness, "env_steps": np.full(len(weights), 500)}
