"""Time and peak memory of the ruggedness analysis on a whole grid (issue 12: 3x3 < 30 s, < 3 GB).

Usage::

    PYTHONPATH=. python benchmarks/bench_ruggedness.py --grid 3x3

Builds the morphology graph from scratch (no disk cache), then computes the local maxima and
the three mean BFS distances for random fitness values (any values cost the same), and the
champions' uphill distances for every body. Prints the seconds of each part and the process's
peak resident memory (ru_maxrss, which includes the interpreter and NumPy).
"""

from __future__ import annotations

import argparse
import resource
import time

import numpy as np

from analysis import graph
from analysis.landscape_stats import ruggedness_numbers


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--grid", default="3x3")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    start = time.perf_counter()
    g = graph.morphology_graph(args.grid)
    built = time.perf_counter()
    fitness = np.random.default_rng(args.seed).normal(size=g.n_nodes)
    numbers, _ = ruggedness_numbers(g, fitness)
    analysed = time.perf_counter()
    graph.uphill_steps(g, fitness)
    uphill = time.perf_counter()
    peak_gb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024 / 1e9  # Linux: kB
    print(f"grid {args.grid}: {g.n_nodes:,} bodies, {g.n_edges:,} directed edges, "
          f"{numbers['n_local_maxima']:,} local maxima (random fitness)")
    print(f"graph build {built - start:.1f} s, ruggedness {analysed - built:.1f} s "
          f"(total {analysed - start:.1f} s); uphill steps of every body {uphill - analysed:.1f} s")
    print(f"peak memory (RSS) {peak_gb:.2f} GB")


if __name__ == "__main__":
    main()
