"""Sweep throughput against raw evaluator throughput on the same batch, and the paper-sweep ETA.

Usage::

    python -m benchmarks.bench_sweep --grid 3x3 --batch-size 16 --generations 3

Prints episodes/s of (a) the bare evaluator on one generation-sized batch (batch_size
morphologies x (pop_size + 1) controllers, compiled beforehand), (b) a whole local sweep of
those morphologies (AFPO, tables, Parquet writes), the trainer's overhead, the trainer's own
cost per episode with a free evaluator, and the extrapolated wall time of the paper's full
3x3 sweep (1,305,840 morphologies x (20 + 300 x 21) episodes = 8,252,908,800 episodes).
"""

from __future__ import annotations

import argparse
import dataclasses
import tempfile
import time

import numpy as np

from benchmarks.evaluators import TimedEvaluator, free_evaluator
from evo.landscape.sweep import SweepConfig, estimate_cost, run_sweep
from evo.mlp import init_weights
from voxtaichi.morphology import bodies_from_ids, enumerate_viable


def sweep_seconds(config: SweepConfig, evaluate) -> tuple[float, int]:
    with tempfile.TemporaryDirectory() as out:
        summary = run_sweep(config, out, evaluate=evaluate, progress=False, episodes_per_s=1.0,
                            log=lambda _: None)
    return summary.seconds, summary.cost.episodes


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--grid", default="3x3")
    parser.add_argument("--batch-size", type=int, default=8)
    parser.add_argument("--generations", type=int, default=3)
    parser.add_argument("--pop-size", type=int, default=20)
    parser.add_argument("--precision", default="f64")
    parser.add_argument("--arch", default="cpu")
    parser.add_argument("--repeats", type=int, default=3, help="timed raw evaluator calls")
    args = parser.parse_args(argv)

    import voxtaichi

    viable = enumerate_viable(args.grid)
    ids = viable[np.linspace(0, len(viable) - 1, args.batch_size).astype(int)]
    config = SweepConfig(grid=args.grid, generations=args.generations, pop_size=args.pop_size,
                         batch_size=args.batch_size, chunk_size=args.batch_size,
                         ids=tuple(int(i) for i in ids), precision=args.precision, arch=args.arch,
                         save_controllers=True)
    bodies = bodies_from_ids(config.ids, args.grid)
    rng = np.random.default_rng(0)
    kwargs = dict(precision=args.precision, arch=args.arch)
    start = time.perf_counter()
    for n_cands in (args.pop_size, args.pop_size + 1):   # both batch shapes a sweep uses
        batch = np.repeat(bodies, n_cands, axis=0)
        voxtaichi.evaluate_mlp(batch, init_weights(rng, len(batch), args.grid), **kwargs)
    print(f"warm-up (compilation) {time.perf_counter() - start:.1f} s")

    batch = np.repeat(bodies, args.pop_size + 1, axis=0)
    weights = init_weights(rng, len(batch), args.grid)
    start = time.perf_counter()
    for _ in range(args.repeats):
        voxtaichi.evaluate_mlp(batch, weights, **kwargs)
    raw_rate = args.repeats * len(batch) / (time.perf_counter() - start)

    timed = TimedEvaluator(voxtaichi.evaluate_mlp)
    seconds, episodes = sweep_seconds(config, timed)
    sweep_rate = episodes / seconds
    steady = dataclasses.replace(config, generations=max(config.generations, 50))
    free_seconds, free_episodes = sweep_seconds(steady, free_evaluator)
    trainer_s = free_seconds / free_episodes

    print(f"grid {args.grid}, {args.batch_size} morphologies x {args.pop_size + 1} controllers per "
          f"batch, {args.generations} generations, {args.precision} on {args.arch}")
    print(f"raw evaluator       : {raw_rate:10.2f} episodes/s ({len(batch)} robots per call)")
    print(f"sweep (local)       : {sweep_rate:10.2f} episodes/s "
          f"({episodes} episodes in {seconds:.2f} s)")
    print(f"trainer overhead    : {100 * (1 - sweep_rate / raw_rate):6.2f} % vs raw throughput; "
          f"{100 * (seconds - timed.seconds) / seconds:6.2f} % of sweep time outside the evaluator")
    print(f"trainer cost        : {1e6 * trainer_s:10.2f} us/episode with a free evaluator "
          f"({steady.generations} generations: AFPO, RNG, tables, Parquet); that is "
          f"{100 * trainer_s * raw_rate / (1 + trainer_s * raw_rate):.2f} % at the raw rate; "
          f"10 % is reached at {1 / (9 * trainer_s):,.0f} episodes/s")
    full = estimate_cost(SweepConfig(grid="3x3"))
    print(f"paper sweep (3x3)   : {full.n_morphologies:,} morphologies x "
          f"{full.episodes // full.n_morphologies:,} episodes = {full.episodes:,} episodes, "
          f"<= {full.env_steps:,} env steps, <= {full.substeps:,} substeps")
    eta = full.episodes / sweep_rate
    print(f"extrapolated time   : {eta / 3600:,.0f} h = {eta / 86400 / 365.25:,.2f} years at "
          f"{sweep_rate:.2f} episodes/s on this machine"
          + ("" if args.grid == "3x3" else f" (measured on {args.grid}, not 3x3)"))


if __name__ == "__main__":
    main()
