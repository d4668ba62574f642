"""Parity with EvoGym's recordings, as distributions rather than pass/fail.

Prints, for f64 and f32: max position error after 1/10/50/100/500 env steps over the 48
open-loop bodies (median and max over bodies), open-loop and closed-loop fitness error
quantiles with Spearman correlations, and the closed loop's first-steps observation/action
errors. Run: `python -m benchmarks.parity_report` (from the repository root).
"""

from pathlib import Path

import numpy as np
from scipy.stats import spearmanr

import voxtaichi

DATA = Path(__file__).resolve().parents[1] / "tests" / "data"


def _quantiles(err):
    q = np.quantile(err, [0.5, 0.9, 1.0])
    return f"median {q[0]:.1e}, 90% {q[1]:.1e}, max {q[2]:.1e}"


def open_loop_recordings():
    """EvoGym's open-loop recordings: (the npz, bodies int [48, 3, 3], actions [48, 100, 9] in
    row-major cell order)."""
    d = np.load(DATA / "evogym_walker_openloop.npz")
    n = int(d["n"])
    bodies = np.stack([d[f"b{j}_body"] for j in range(n)])
    actions = np.zeros((n, 100, 9))
    for j in range(n):
        actions[j][:, np.flatnonzero(bodies[j].reshape(-1) >= 3)] = d[f"b{j}_actions"]
    return d, bodies, actions


def open_loop(precision):
    d, bodies, actions = open_loop_recordings()
    n = len(bodies)
    out = voxtaichi.rollout_open_loop(bodies, actions, precision=precision)
    print(f"[{precision}] open loop, 48 bodies: max |position error| after env step")
    for t in (0, 1, 10, 50, 100, 500):
        err = [np.abs(out["positions"][j, t, :d[f"b{j}_positions"].shape[2]]
                      - d[f"b{j}_positions"][t].T).max() for j in range(n)]
        print(f"    {t:>3}: median {np.median(err):.1e}, max {np.max(err):.1e}")
    ref = np.array([float(d[f"b{j}_fitness"]) for j in range(n)])
    err = np.abs(out["fitness"] - ref)
    print(f"    fitness |error|: {_quantiles(err)}; Spearman "
          f"{spearmanr(out['fitness'], ref).statistic:.4f}")


def closed_loop(precision):
    d = np.load(DATA / "evogym_walker_closedloop.npz")
    out = voxtaichi.evaluate_mlp(d["bodies"], d["weights"], precision=precision,
                                 return_first_steps=3)
    print(f"[{precision}] closed loop, 144 controllers:")
    print(f"    first 3 observations max |error| {np.abs(out['first_obs'] - d['first_obs']).max():.1e}, "
          f"actions {np.abs(out['first_actions'] - d['first_actions']).max():.1e}")
    err = np.abs(out["fitness"] - d["fitness"])
    print(f"    fitness |error|: {_quantiles(err)}; Spearman "
          f"{spearmanr(out['fitness'], d['fitness']).statistic:.4f}; episode lengths equal: "
          f"{bool(np.array_equal(out['env_steps'], d['env_steps']))}")


if __name__ == "__main__":
    for precision in ("f64", "f32"):
        open_loop(precision)
        closed_loop(precision)
