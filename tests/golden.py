"""The golden closed-loop episodes: a fixed set of bodies and controllers whose fitness is
committed (tests/data/golden_closed_loop.json) and must come out to the bit on every machine;
and a short co-optimization with PGPE learning (evotorch, in torch), whose rows are committed
from the learning pilot (tests/data/golden_es_learning.json).

Run as a script it evaluates them and prints JSON (`python tests/golden.py`), so a test can run
the same evaluation in a fresh process, e.g. with NumPy's and torch's optional CPU features
switched off. `python tests/golden.py --write` rewrites the committed closed-loop values (only
when the evaluator's version changes).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

GOLDEN = Path(__file__).parent / "data" / "golden_closed_loop.json"
GOLDEN_LEARNING = Path(__file__).parent / "data" / "golden_es_learning.json"
GRIDS = ("2x2", "2x3", "3x3")
PER_GRID = 16                 # 48 closed-loop f64 episodes in all
SCALES = (1.0, 4.0, 16.0)     # controller weights times the init bound: still, twitching, wild


def golden_inputs(grid: str) -> tuple[np.ndarray, np.ndarray]:
    """(bodies int [PER_GRID, R, C], weights float64 [PER_GRID, W]) drawn from a fixed seed."""
    from evo.mlp import init_weights
    from voxtaichi.morphology import bodies_from_ids, enumerate_viable

    rng = np.random.default_rng([2026, *map(int, grid.split("x"))])
    viable = enumerate_viable(grid)
    bodies = bodies_from_ids(viable[rng.choice(len(viable), PER_GRID, replace=False)], grid)
    scale = np.array(SCALES)[np.arange(PER_GRID) % len(SCALES)][:, None]
    return bodies, init_weights(rng, PER_GRID, grid) * scale


def dispatched_features() -> list[str]:
    """The optional CPU features NumPy dispatches to on this machine (none: baseline only)."""
    try:
        from numpy._core import _multiarray_umath as umath
    except ImportError:                                # NumPy 1.x
        from numpy.core import _multiarray_umath as umath
    return [f for f in umath.__cpu_dispatch__ if umath.__cpu_features__.get(f)]


def hexes(values) -> list[str]:
    """Floats as exact hex strings ('nan' for NaN)."""
    return [float(v).hex() for v in np.asarray(values, np.float64).ravel()]


def es_learning() -> dict:
    """Run 0 of the learning pilot's es:3 arm (`studies/learning-pilot/afpo-es-3`: AFPO on
    2x2, Lamarckian PGPE learning, 3 inner generations of 10 samples, seed 0) up to 1,100
    episodes, i.e. generations 0 and 1: each pool row's fitness before and after learning, as
    hex. The inner loop runs evotorch's PGPE in torch, whose kernels torch picks per CPU."""
    import tempfile

    from evo.coopt.algorithms import CooptConfig
    from evo.coopt.driver import run_coopt
    from evo.coopt.learning import Learning
    from evo.coopt.records import load_pool

    config = CooptConfig("afpo", grid="2x2", run_ids=(0,), generations=2000, seed=0,
                         checkpoint_every=10, budget_episodes=1100,
                         learning=Learning("es", 3, pop_size=10))
    with tempfile.TemporaryDirectory() as out:
        run_coopt(config, out, progress=False, calibrate_first=False, log=lambda _: None)
        pool = load_pool(out)
    return {"generations": sorted(set(pool["generation"].tolist())),
            "fitness": hexes(pool["fitness"]),
            "fitness_before_learning": hexes(pool["fitness_before_learning"])}


def evaluate_all() -> dict:
    """Every portable evaluation path on the golden inputs, as exact hex floats.

    ``closed_f64``: evaluate_mlp per grid (the committed golden values); ``closed_f32``: the
    3x3 batch in f32; ``open_loop``: the default gait on the 3x3 bodies; ``gym``: 20 env steps
    of a WalkerVectorEnv on two 3x3 bodies, actions from the portable controller;
    ``es_learning``: `es_learning()`.
    """
    import voxtaichi
    from voxtaichi.portable import torch_capability
    from voxtaichi.gaits import travelling_wave
    from voxtaichi.gym import WalkerVectorEnv
    from voxtaichi.mlp import mlp_forward
    from voxtaichi.physics.constants import ACTION_LOW

    out = {"closed_f64": {}}
    for grid in GRIDS:
        bodies, weights = golden_inputs(grid)
        out["closed_f64"][grid] = hexes(voxtaichi.evaluate_mlp(bodies, weights)["fitness"])
    bodies, weights = golden_inputs("3x3")
    out["closed_f32"] = hexes(voxtaichi.evaluate_mlp(bodies, weights, precision="f32")["fitness"])
    gait = np.broadcast_to(travelling_wave((3, 3), 100), (len(bodies), 100, 9))
    out["open_loop"] = hexes(voxtaichi.rollout_open_loop(bodies, gait)["fitness"])
    env = WalkerVectorEnv(list(bodies[:2]))
    obs, _ = env.reset(seed=0)
    total = np.zeros(2)
    for _ in range(20):
        actions = ACTION_LOW + mlp_forward(weights[:2], obs, "3x3")   # obs: padded to 34
        obs, reward, *_ = env.step(actions[:, :env.single_action_space.shape[0]])
        total += reward
    out["gym"] = hexes(np.concatenate([total, obs.ravel()]))
    out["es_learning"] = es_learning()
    out["numpy_features"] = dispatched_features()
    out["torch_capability"] = torch_capability()
    return out


if __name__ == "__main__":
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    result = evaluate_all()
    if "--write" in sys.argv:
        GOLDEN.write_text(json.dumps(result["closed_f64"], indent=1) + "\n")
    print(json.dumps(result))          # the last line of stdout (Taichi prints a banner first)
