"""Co-optimization records without a simulator, for testing the analyses.

The records are written by the real driver (``evo.coopt.driver.run_coopt``) running the real
co-optimizers (``evo.coopt.algorithms``: variation, selection, ages, archive, records); only the
evaluator is a toy (``ToyEvaluator``) standing in for the simulator. morph-only looks its
fitness up in a landscape directory, as it always does.

The toy is a model of fragile co-adaptation. Each body b has a fixed random unit direction
d_b in controller space; a controller w fits b by its projection w . d_b, and the fitness is

    lo + (T(b) - lo) * q,   q = 0.575 * (1 + tanh(w . d_b / 0.5))   (q in (0, 1.15))

with T the landscape values and lo their minimum. A fresh controller has q near 0.575; brain
mutations (N(0, 0.1^2) on every weight) move w . d_b by N(0, 0.1^2), so selection climbs q
on a body; a body mutation keeps the controller, whose projection on the new body's direction
is no better than chance, so q falls back (the controller fits the new body badly). q can
exceed 1, so runs can beat the landscape (the landscape update has something to raise).
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa

from evo import store
from evo.coopt import records as rec
from evo.population import MUTATIONS
from voxtaichi.morphology import bodies_from_ids, count_materials, morphology_ids

POOL_ROW_KEYS = ("algorithm", "generation", "slot", "uid", "parent_uid", "body_id", "mutation", "age",
                 "fitness", "cell", "selected")
Q_MAX = 1.15
PROJECTION_SCALE = 0.5


class ToyEvaluator:
    """``evaluate(bodies, weights, precision, arch) -> {"fitness", "env_steps"}`` (the
    ``evo.evaluators`` contract: row i answers row i alone, deterministically).

    Args:
        ids: the landscape's morphology ids.
        values: T, the landscape's fitness of each.
        exact: fitness is T(body) itself, whatever the controller.
        seed: draws the bodies' directions (one toy world for every algorithm by default).
    """

    version = 1

    def __init__(self, ids, values, exact: bool = False, seed: int = 0):
        order = np.argsort(np.asarray(ids, np.int64), kind="stable")
        self.ids = np.asarray(ids, np.int64)[order]
        self.values = np.asarray(values, np.float64)[order]
        self.lo = float(np.nanmin(self.values))
        self.exact, self.seed = exact, seed
        self._directions: dict[tuple[int, int], np.ndarray] = {}

    def landscape_value(self, body_ids) -> np.ndarray:
        """T of each body."""
        body_ids = np.asarray(body_ids, np.int64)
        index = np.minimum(np.searchsorted(self.ids, body_ids), len(self.ids) - 1)
        if not np.array_equal(self.ids[index], body_ids):
            raise ValueError(f"bodies not in the toy landscape: {body_ids[self.ids[index] != body_ids][:5]}")
        return self.values[index]

    def direction(self, body_id: int, n_weights: int) -> np.ndarray:
        key = (int(body_id), n_weights)
        if key not in self._directions:
            d = np.random.default_rng([self.seed, int(body_id)]).standard_normal(n_weights)
            self._directions[key] = d / np.linalg.norm(d)
        return self._directions[key]

    def quality(self, body_ids, weights) -> np.ndarray:
        """q of each (body, controller) row."""
        weights = np.asarray(weights, np.float64)
        directions = np.array([self.direction(b, weights.shape[1]) for b in body_ids]).reshape(weights.shape)
        projection = np.einsum("ij,ij->i", weights, directions)
        return 0.5 * Q_MAX * (1 + np.tanh(projection / PROJECTION_SCALE))

    def __call__(self, bodies, weights, precision="f64", arch="cpu") -> dict:
        body_ids = morphology_ids(bodies)
        t = self.landscape_value(body_ids)
        fitness = t.copy() if self.exact else self.lo + (t - self.lo) * self.quality(body_ids, weights)
        return {"fitness": fitness, "env_steps": np.full(len(body_ids), 500, np.int64)}


def _quiet_coopt(config, out_dir, evaluate) -> Path:
    from evo.coopt.driver import run_coopt

    run_coopt(config, out_dir, evaluate=evaluate, episodes_per_s=1.0, progress=False, log=lambda _: None)
    return Path(out_dir)


def _config(algorithm, grid, generations, pop, runs, seed, body, landscape):
    from evo.coopt.algorithms import CooptConfig

    return CooptConfig(algorithm, grid=grid, pop_size=pop, generations=generations, n_runs=runs, seed=seed,
                       morphology=None if body is None else int(body),
                       landscape=None if landscape is None else str(landscape))


def fake_run(algorithm: str, landscape_ids, values, grid, generations: int, pop: int, seed: int,
             body: int | None = None, exact: bool = False) -> list[dict]:
    """Pool rows (dicts, the keys of ``POOL_ROW_KEYS``) of run 0 of ``algorithm`` with
    ``generations`` generations, the initial one included (generations 0..generations-1), on
    landscape values T: the real co-optimizer, the toy evaluator (fitness = T(body) exactly
    with ``exact``; morph-only looks T up, as it always does)."""
    with tempfile.TemporaryDirectory(prefix="fake-coopt-") as tmp:
        tmp = Path(tmp)
        landscape = (_write_landscape(tmp / "landscape", grid, landscape_ids, values)
                     if algorithm == "morph-only" else None)
        out = _quiet_coopt(_config(algorithm, grid, generations, pop, 1, seed, body, landscape), tmp / "records",
                           ToyEvaluator(landscape_ids, values, exact=exact))
        pool = rec.load_pool(out)
    return pool[list(POOL_ROW_KEYS)].to_dict("records")


def write_fake_records(out_dir, algorithm: str, landscape_ids, values, grid, generations: int = 40,
                       pop: int = 6, runs: int = 3, seed: int = 0, body: int | None = None,
                       landscape=None) -> Path:
    """Runs ``cli.py coopt``'s driver into ``out_dir``: ``runs`` runs of ``generations``
    generations (the initial one included, as coopt counts them) with the toy evaluator on T =
    ``values``. morph-only reads ``landscape`` (a landscape directory of these values; None
    writes one beside ``out_dir``)."""
    out_dir = Path(out_dir)
    if algorithm == "morph-only" and landscape is None:
        landscape = _write_landscape(out_dir.with_name(out_dir.name + "-landscape"), grid, landscape_ids, values)
    config = _config(algorithm, grid, generations, pop, runs, seed, body,
                     landscape if algorithm == "morph-only" else None)
    return _quiet_coopt(config, out_dir, ToyEvaluator(landscape_ids, values))


def champions_of(pool: pd.DataFrame) -> pd.DataFrame:
    """Per run the fittest member of the last generation's survivors."""
    last = pool[pool.generation == pool.groupby("run").generation.transform("max")]
    last = last[last.selected].sort_values(["run", "fitness"], ascending=[True, False], kind="stable")
    return last.drop_duplicates("run")[["run", "uid", "body_id", "fitness"]].reset_index(drop=True)


def body_best_of(pool: pd.DataFrame) -> pd.DataFrame:
    """Per run and body the best fitness observed."""
    return pool.groupby(["run", "body_id"], as_index=False).fitness.max().rename(
        columns={"fitness": "best_fitness"})


def _fake_controllers(algorithm: str, n: int, grid: str) -> np.ndarray:
    """Champions' controllers: real MLP weights (so analyses that re-simulate them run), none
    for morph-only, which has no controller."""
    from evo.mlp import init_weights

    if algorithm == "morph-only":
        return np.zeros((n, 0))
    return init_weights(np.random.default_rng(n), n, grid) * 4.0


def write_frames(out_dir, algorithm, pool, grid, champions=None, body_best=None, **config) -> Path:
    """Writes given (hand-made) frames as ``cli.py coopt`` records (``evo.coopt.records``);
    champions and body_best are derived from the pool when None."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    champions = champions_of(pool) if champions is None else champions
    body_best = body_best_of(pool) if body_best is None else body_best
    pool = pool.sort_values(["run", "generation", "slot"], kind="stable")  # as the driver writes
    columns = {c: pool[c].to_numpy() for c in rec.POOL_COLUMNS if c != "algorithm"}
    columns["mutation"] = np.array([MUTATIONS.index(m) for m in pool["mutation"]])
    n_gen = int(pool["generation"].max()) + 1 if len(pool) else 0
    store.write_table_atomic(rec.pool_table(algorithm=algorithm, **columns),
                             out_dir / rec.pool_chunk_name(0, n_gen))
    store.write_table_atomic(rec.champions_table(
        algorithm=algorithm, run=champions["run"].to_numpy(), uid=champions["uid"].to_numpy(),
        body_id=champions["body_id"].to_numpy(), fitness=champions["fitness"].to_numpy(),
        weights=_fake_controllers(algorithm, len(champions), grid)), out_dir / rec.CHAMPIONS)
    store.write_table_atomic(pa.Table.from_pandas(body_best[list(rec.BODY_BEST_COLUMNS)],
                                                  schema=pa.schema(rec.BODY_BEST_COLUMNS.items()),
                                                  preserve_index=False), out_dir / rec.BODY_BEST)
    manifest = {"kind": rec.KIND, "algorithm": algorithm, "complete": True,
                "runs": sorted(int(r) for r in pool["run"].unique()),
                "config": {"algorithm": algorithm, "grid": grid, **config}}
    store.write_manifest(out_dir, manifest, format=rec.FORMAT, version=rec.FORMAT_VERSION)
    return out_dir


def _write_landscape(out_dir, grid: str, ids, best, trajectories=None, seed: int = 0) -> Path:
    """A landscape directory (``evo.landscape.records``) of the given bodies and best_fitness; the
    trajectories default to one generation at the best value."""
    from evo.landscape import records

    ids, best = np.asarray(ids, np.int64), np.asarray(best, np.float64)
    order = np.argsort(ids, kind="stable")
    ids, best = ids[order], best[order]
    trajectories = best[:, None] if trajectories is None else np.asarray(trajectories)[order]
    counts = count_materials(bodies_from_ids(ids, grid))
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    records.write_manifest(out_dir, {"kind": "sweep", "grid": grid, "n_morphologies": len(ids)})
    table = records.landscape_table(morphology_ids=ids, grid=grid, n_active=counts["n_active"],
                                    n_passive=counts["n_passive"], best_fitness=best,
                                    fitness_per_generation=trajectories, seed=seed)
    records.write_table_atomic(table, out_dir / records.chunk_name(0, len(ids)))
    return out_dir


def write_fake_landscape(out_dir, grid: str = "2x2", generations: int = 12, seed: int = 0,
                         spread: float = 6.0) -> Path:
    """A landscape directory over every viable body of ``grid`` with made-up fitness: a
    body's value is a random walk over generations that ends at its best_fitness, in
    [-5, -5 + spread) (a small spread: bodies that hardly move, as after a short sweep)."""
    from voxtaichi.morphology import enumerate_viable

    rng = np.random.default_rng(seed)
    ids = enumerate_viable(grid)
    best = np.round(-5 + spread * rng.beta(1.2, 4, len(ids)), 6)
    steps = rng.exponential(1, (len(ids), generations))
    traj = -5 + (best[:, None] + 5) * np.cumsum(steps, 1) / steps.sum(1, keepdims=True)
    return _write_landscape(out_dir, grid, ids, best, traj, seed)


def write_fake_study(root, grid: str = "2x2", generations: int = 40, runs: int = 4, seed: int = 0,
                     control_bodies: int = 2, spread: float = 6.0) -> tuple[Path, list[Path]]:
    """A fake landscape and records of the three co-optimizers, morph-only on that landscape
    and control-only on its ``control_bodies`` best bodies, each of ``generations``
    generations (the initial one included): (landscape dir, record dirs)."""
    from evo.landscape import records as rec

    root = Path(root)
    land = write_fake_landscape(root / "landscape", grid, seed=seed, spread=spread)
    frame = rec.load_landscape(land, columns=["morphology_id", "best_fitness"])
    ids, values = frame.morphology_id.to_numpy(), frame.best_fitness.to_numpy()
    dirs = [write_fake_records(root / a, a, ids, values, grid, generations, pop=6, runs=runs, seed=seed + k,
                               landscape=land)
            for k, a in enumerate(("afpo", "map-elites", "mip", "morph-only"))]
    top = ids[np.argsort(-values, kind="stable")[:control_bodies]]
    for k, body in enumerate(top):
        dirs.append(write_fake_records(root / f"control-only-{body}", "control-only", ids, values, grid,
                                       generations, pop=4, runs=runs, seed=seed + 10 + k, body=int(body)))
    return land, dirs
