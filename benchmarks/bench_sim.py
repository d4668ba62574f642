"""Simulator throughput: full open-loop Walker episodes of random viable 3x3 bodies.

Prints robot-env-steps per second for each batch size and precision, the Taichi CPU threads
used and the process's peak memory. Compile time is excluded (a one-control-step warm-up run
compiles first). Run: `python benchmarks/bench_sim.py` or `python cli.py bench`.
"""

from __future__ import annotations

import argparse
import os
import resource
import time

import numpy as np


def peak_memory_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def run(sizes=(1, 64, 1024, 8192), precisions=("f64", "f32"), n_control_steps=100, seed=0,
        arch="cpu") -> list[dict]:
    import taichi as ti

    import voxtaichi
    from voxtaichi.morphology import bodies_from_ids, enumerate_viable

    rng = np.random.default_rng(seed)
    viable = enumerate_viable((3, 3))
    rows = []
    for precision in precisions:
        for n in sizes:
            bodies = bodies_from_ids(rng.choice(viable, n), (3, 3))
            actions = rng.uniform(ACTION_LOW, ACTION_HIGH, (n, n_control_steps, 9))
            voxtaichi.rollout_open_loop(bodies, actions[:, :1], precision=precision, arch=arch)
            start = time.perf_counter()
            out = voxtaichi.rollout_open_loop(bodies, actions, precision=precision, arch=arch)
            seconds = time.perf_counter() - start
            steps = int(out["env_steps"].sum())
            threads = ti.lang.impl.current_cfg().cpu_max_num_threads if arch == "cpu" else None
            row = dict(precision=precision, n=n, seconds=seconds, env_steps=steps,
                       steps_per_s=steps / seconds, threads=threads, peak_mb=peak_memory_mb())
            rows.append(row)
            print(f"{precision}  N={n:>5}  {row['steps_per_s']:>10,.0f} robot-env-steps/s  "
                  f"({steps:,} steps in {seconds:.2f} s, threads={threads}, "
                  f"peak RSS {row['peak_mb']:,.0f} MB)", flush=True)
    return rows


def main():
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--sizes", default="1,64,1024,8192")
    parser.add_argument("--precisions", default="f64,f32")
    parser.add_argument("--control-steps", type=int, default=100)
    parser.add_argument("--arch", default="cpu")
    args = parser.parse_args()
    print(f"CPU cores: {os.cpu_count()}")
    run(tuple(int(s) for s in args.sizes.split(",")), tuple(args.precisions.split(",")),
        args.control_steps, arch=args.arch)


if __name__ == "__main__":
    main()
