"""Co-optimization throughput against the simulator's raw throughput on the same batch.

Usage::

    PYTHONPATH=. python benchmarks/bench_coopt.py --runs 100 --generations 3

For each of AFPO, MIP and MAP-Elites on 3x3 with ``--runs`` runs it prints generations/s of
(a) the whole driver (``evo.coopt.driver.run_coopt``: asks, one batched simulator call per
generation, tells, pool records, checkpoints) and (b) the bare simulator (``evaluate_mlp``)
re-running the very batch of the driver's last generation, and the driver's overhead: its
time outside the evaluator over its time inside it (measured in the same run), and the
bookkeeping seconds per generation measured alone with a free evaluator. It then prints the
extrapolated time of the paper's budget (3 algorithms x 100 runs x 10,000 generations) on
this machine and backend (from each driver's episodes/s; for MAP-Elites with a full archive of
28 cells, an upper bound), and the size of the pool records per run and generation (a run
with a cheap stand-in evaluator, so that fitness values are realistic floats).
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from evo.coopt.algorithms import CooptConfig
from evo.coopt.driver import estimate_cost, run_coopt
from evo.mlp import init_weights
from evo.progress import format_duration
from benchmarks.evaluators import TimedEvaluator, free_evaluator, stand_in_evaluator
from voxtaichi.morphology import bodies_from_ids, enumerate_viable

PAPER_GENERATIONS = 10_000  # CooptConfig's defaults are the paper's budget
PAPER_RUNS = 100


def drive(config: CooptConfig, evaluate, out: Path):
    return run_coopt(config, out, evaluate=evaluate, progress=False, episodes_per_s=1.0,
                     log=lambda _: None)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=100)
    parser.add_argument("--generations", type=int, default=4,
                        help="generations, the initial one included (as coopt counts them)")
    parser.add_argument("--grid", default="3x3")
    parser.add_argument("--precision", default="f64")
    parser.add_argument("--arch", default="cpu")
    parser.add_argument("--algorithms", default="afpo,mip,map-elites")
    parser.add_argument("--record-generations", type=int, default=200,
                        help="generations of the record-size run (0: skip it)")
    args = parser.parse_args(argv)

    import voxtaichi

    kwargs = dict(precision=args.precision, arch=args.arch)
    rng = np.random.default_rng(0)
    viable = enumerate_viable(args.grid)
    start = time.perf_counter()
    for n in (args.runs * 20, args.runs * 21):       # the batch shapes of generation 0 and later
        ids = viable[rng.integers(0, len(viable), n)]
        voxtaichi.evaluate_mlp(bodies_from_ids(ids, args.grid), init_weights(rng, n, args.grid),
                               **kwargs)
    print(f"warm-up (compilation) {time.perf_counter() - start:.1f} s; {args.runs} runs, "
          f"{args.generations} generations (the initial one included), {args.grid}, {args.precision}, "
          f"{args.arch}")
    print(f"{'algorithm':<11} {'driver gen/s':>12} {'raw sim gen/s':>13} {'outside eval':>12} "
          f"{'bookkeeping':>12} {'overhead':>9}")
    paper_seconds = 0.0
    for algorithm in args.algorithms.split(","):
        config = CooptConfig(algorithm, grid=args.grid, n_runs=args.runs,
                             generations=args.generations, **kwargs)
        timed = TimedEvaluator(voxtaichi.evaluate_mlp)
        with tempfile.TemporaryDirectory() as out:
            summary = drive(config, timed, Path(out))
        driver_rate = summary.n_generations_run / summary.seconds
        bodies, weights = timed.last
        t0 = time.perf_counter()
        voxtaichi.evaluate_mlp(bodies, weights, **kwargs)
        raw_seconds = time.perf_counter() - t0
        with tempfile.TemporaryDirectory() as out:
            free = drive(config, free_evaluator, Path(out))
        bookkeeping = (free.seconds - free.evaluate_seconds) / free.n_generations_run
        per_generation = summary.evaluate_seconds / summary.n_generations_run
        print(f"{algorithm:<11} {driver_rate:12.4f} {1 / raw_seconds:13.4f} "
              f"{summary.overhead:11.1%} {bookkeeping * 1e3:9.1f} ms "
              f"{bookkeeping / per_generation:8.2%}   ({len(bodies):,} robots in the last batch)")
        paper = estimate_cost(CooptConfig(algorithm, grid=args.grid),
                              episodes_per_s=summary.episodes / summary.seconds)
        paper_seconds += paper.seconds
        print(f"{'':<11} {summary.episodes / summary.seconds:12.1f} episodes/s through the "
              f"driver; the paper's {algorithm}: {'<= ' if paper.upper_bound else ''}"
              f"{paper.episodes:,} episodes, {format_duration(paper.seconds)}")
    print(f"paper budget (3 algorithms x {PAPER_RUNS} runs x {PAPER_GENERATIONS:,} generations) "
          f"at these rates on this machine ({args.arch}): {format_duration(paper_seconds)}")

    if args.record_generations:
        config = CooptConfig("afpo", grid=args.grid, n_runs=args.runs,
                             generations=args.record_generations, **kwargs)
        with tempfile.TemporaryDirectory() as out:
            summary = drive(config, stand_in_evaluator, Path(out))
            pool_bytes = sum(p.stat().st_size for p in Path(out).glob("pool-*.parquet"))
            checkpoint = (Path(out) / "checkpoint.npz").stat().st_size
        rows = args.runs * config.generations
        print(f"records: {pool_bytes / rows:,.0f} bytes of pool table per run and generation "
              f"(AFPO, 41 rows; {pool_bytes / 1e6:.1f} MB for {args.runs} runs x "
              f"{config.generations} generations; paper budget of 3 algorithms: "
              f"~{3 * pool_bytes / rows * PAPER_RUNS * PAPER_GENERATIONS / 1e9:.1f} GB); "
              f"checkpoint {checkpoint / 1e6:.1f} MB")


if __name__ == "__main__":
    main()
