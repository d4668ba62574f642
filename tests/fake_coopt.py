"""Co-optimization records without a simulator, for testing the analyses.

A toy model of fragile co-adaptation: an individual is a body and a controller "quality" q;
its fitness is lo + (T(body) - lo) * q. A body mutation keeps the controller but multiplies q
by 0.6 (the controller fits the new body badly); a brain mutation moves q by N(0, 0.05²)
(clipped to [0, 1.15], so runs can beat the landscape). Selection is the real one
(``evo.selection``), and the records follow issue 11's pool table exactly, in the provisional
directory layout that ``analysis.inputs`` reads.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa

from evo import coopt_records as rec, store
from evo.population import MUTATIONS

from evo.selection import coopt_select, map_elites_select
from voxtaichi.morphology import bodies_from_ids, count_materials, neighbours


class _Run:
    def __init__(self, algorithm, landscape_ids, values, grid, rng, body=None, exact=False):
        self.algorithm, self.ids, self.values, self.grid, self.rng = algorithm, landscape_ids, values, grid, rng
        self.exact = exact or algorithm == "morph-only"
        self.lo = float(np.nanmin(values))
        self.next_uid = 0
        self.rows = []
        self.fixed_body = body
        counts = count_materials(bodies_from_ids(landscape_ids, grid))
        self.cell_of = dict(zip(landscape_ids.tolist(),
                                (counts["n_active"] * 100 + counts["n_passive"]).tolist()))
        keys = sorted(set(self.cell_of.values()))
        self.cell_index = {k: i for i, k in enumerate(keys)}
        self.n_cells = len(keys)

    def fitness(self, body, q):
        t = self.values[np.searchsorted(self.ids, body)]
        return t if self.exact else self.lo + (t - self.lo) * q

    def new(self, body, q, parent, mutation, age):
        uid = self.next_uid
        self.next_uid += 1
        return dict(uid=uid, parent_uid=parent, body_id=int(body), q=float(q), mutation=mutation,
                    age=int(age), fitness=float(self.fitness(body, q)),
                    cell=self.cell_index[self.cell_of[int(body)]] if self.algorithm == "map-elites" else -1)

    def random(self):
        body = self.fixed_body if self.fixed_body is not None else int(self.rng.choice(self.ids))
        return self.new(body, self.rng.uniform(0.3, 0.7), -1, "random", 0)

    def offspring(self, parent):
        kind = {"morph-only": "body", "control-only": "brain"}.get(self.algorithm)
        kind = kind or ("body" if self.rng.random() < 0.5 else "brain")
        if kind == "body":
            offsets, nb = neighbours([parent["body_id"]], self.grid)
            body, q = int(self.rng.choice(nb)), parent["q"] * 0.6
            age = 0 if self.algorithm == "mip" else parent["age"]
        else:
            body, q = parent["body_id"], float(np.clip(parent["q"] + self.rng.normal(0, 0.05), 0, 1.15))
            age = parent["age"]
        return self.new(body, q, parent["uid"], kind, age)

    def record(self, generation, pool, selected):
        for slot, (ind, sel) in enumerate(zip(pool, selected)):
            self.rows.append(dict(algorithm=self.algorithm, generation=generation, slot=slot,
                                  **{k: v for k, v in ind.items() if k != "q"}, selected=bool(sel)))


def fake_run(algorithm: str, landscape_ids, values, grid, generations: int, pop: int, seed: int,
             body: int | None = None, exact: bool = False) -> list[dict]:
    """Pool rows (dicts) of one run of ``algorithm`` on landscape values T (fitness = T(body)
    exactly with ``exact``, as morphology-only evolution always has)."""
    run = _Run(algorithm, np.asarray(landscape_ids), np.asarray(values, float), grid,
               np.random.default_rng(seed), body, exact)
    initial = [run.random() for _ in range(pop)]
    for ind in initial:
        ind["mutation"] = "initial"
    if algorithm == "map-elites":
        occupant = map_elites_select([i["cell"] for i in initial], [i["fitness"] for i in initial], run.n_cells)
        kept = sorted(int(k) for k in occupant if k >= 0)
        run.record(0, initial, [k in kept for k in range(len(initial))])
        population = [initial[k] for k in kept]
    else:
        run.record(0, initial, [True] * pop)
        population = initial
    for g in range(1, generations + 1):
        if algorithm == "map-elites":
            children = [run.offspring(p) for p in population] + [run.random()]
            pool = population + children
            occupant = map_elites_select([i["cell"] for i in pool], [i["fitness"] for i in pool],
                                         run.n_cells, len(population))
            kept = sorted(int(k) for k in occupant if k >= 0)
        else:
            for p in population:
                p["age"] += 1
            pool = population + [run.offspring(p) for p in population] + [run.random()]
            kept = coopt_select([i["fitness"] for i in pool], [i["age"] for i in pool], pop).tolist()
        run.record(g, [dict(i) for i in pool], [k in kept for k in range(len(pool))])
        population = [pool[k] for k in kept]
    return run.rows


def write_fake_records(out_dir, algorithm: str, landscape_ids, values, grid, generations: int = 40,
                       pop: int = 6, runs: int = 3, seed: int = 0, body: int | None = None) -> Path:
    """Writes one provisional coopt records directory (manifest, pool, champions, body_best)."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    frames = []
    for r in range(runs):
        rows = fake_run(algorithm, landscape_ids, values, grid, generations, pop, seed * 1000 + r, body)
        frame = pd.DataFrame(rows)
        frame.insert(1, "run", r)
        frames.append(frame)
    pool = pd.concat(frames, ignore_index=True)
    write_frames(out_dir, algorithm, pool, grid, pop=pop, generations=generations + 1, seed=seed)  # the initial one counts
    return out_dir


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
    """Writes given frames as ``cli.py coopt`` records (``evo.coopt_records``); champions and
    body_best are derived from the pool when None."""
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


def write_fake_landscape(out_dir, grid: str = "2x2", generations: int = 12, seed: int = 0) -> Path:
    """A landscape directory over every viable body of ``grid`` with made-up fitness: a
    body's value is a random walk over generations that ends at its best_fitness."""
    from evo import records
    from voxtaichi.morphology import enumerate_viable

    rng = np.random.default_rng(seed)
    ids = enumerate_viable(grid)
    counts = count_materials(bodies_from_ids(ids, grid))
    best = np.round(-5 + 6 * rng.beta(1.2, 4, len(ids)), 6)
    steps = rng.exponential(1, (len(ids), generations))
    traj = -5 + (best[:, None] + 5) * np.cumsum(steps, 1) / steps.sum(1, keepdims=True)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    records.write_manifest(out_dir, {"kind": "sweep", "grid": grid, "n_morphologies": len(ids)})
    table = records.landscape_table(morphology_ids=ids, grid=grid, n_active=counts["n_active"],
                                    n_passive=counts["n_passive"], best_fitness=best,
                                    fitness_per_generation=traj, seed=seed)
    records.write_table_atomic(table, out_dir / records.chunk_name(0, len(ids)))
    return out_dir


def write_fake_study(root, grid: str = "2x2", generations: int = 40, runs: int = 4, seed: int = 0,
                     control_bodies: int = 2) -> tuple[Path, list[Path]]:
    """A fake landscape and records of the three co-optimizers and the two treatments (on the
    landscape's best bodies): (landscape dir, record dirs)."""
    from evo import records as rec

    root = Path(root)
    land = write_fake_landscape(root / "landscape", grid, seed=seed)
    frame = rec.load_landscape(land, columns=["morphology_id", "best_fitness"])
    ids, values = frame.morphology_id.to_numpy(), frame.best_fitness.to_numpy()
    dirs = [write_fake_records(root / a, a, ids, values, grid, generations, pop=6, runs=runs, seed=seed + k)
            for k, a in enumerate(("afpo", "map-elites", "mip", "morph-only"))]
    top = ids[np.argsort(-values, kind="stable")[:control_bodies]]
    for k, body in enumerate(top):
        dirs.append(write_fake_records(root / f"control-only-{body}", "control-only", ids, values, grid,
                                       generations, pop=4, runs=runs, seed=seed + 10 + k, body=int(body)))
    return land, dirs
