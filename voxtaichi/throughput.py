"""Simulator throughput: full open-loop Walker episodes of random viable 3x3 bodies.

Prints robot-env-steps per second (wall) and per CPU second (all threads' CPU time: the per-core
figure, which other jobs on a shared machine inflate far less than wall time) for each batch
size and precision, the Taichi CPU threads used, the first call's time (compilation, or loading
Taichi's offline cache) and the process's peak memory; then the per-core ratio to EvoGym's
recorded 540-720 env steps/s on one core (`benchmarks/bench_evogym.py` measures EvoGym itself
where it installs). Compile time is excluded from the throughput (a one-control-step warm-up
run compiles first). Run: `python cli.py bench` or `python -m benchmarks.bench_sim [--threads 1]`.
"""

from __future__ import annotations

import argparse
import os
import resource
import time
from typing import Callable

import numpy as np

from voxtaichi.morphology import MAX_BODY_SIDE, parse_grid

EVOGYM_STEPS_PER_S = (540.0, 720.0)    # EvoGym Walker-v0 on one core (benchmarks/bench_evogym.py)


def peak_memory_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def check(sizes, precisions, n_control_steps: int, arch: str) -> None:
    """Refuse settings `run` cannot use, before any work.

    Raises:
        ValueError: a batch size or control-step count below 1, an unknown precision or arch.
    """
    from voxtaichi import runtime

    if not sizes or any(int(n) < 1 for n in sizes):
        raise ValueError(f"batch sizes must be positive integers, got {list(sizes)}")
    if n_control_steps < 1:
        raise ValueError(f"control steps must be >= 1, got {n_control_steps}")
    if not precisions:
        raise ValueError("no precision given")
    for precision in precisions:
        runtime.check_names(arch, precision)


def benchmark_bodies(grid, n: int, rng: np.random.Generator) -> np.ndarray:
    """``n`` random viable bodies: 3x3 ones drawn from the paper's space (the figures every
    session compares), others as EvoGym's ``sample_robot`` draws them."""
    from voxtaichi.morphology import bodies_from_ids, enumerate_viable, sample_bodies

    if tuple(grid) == (3, 3):
        return bodies_from_ids(rng.choice(enumerate_viable((3, 3)), n), (3, 3))
    return sample_bodies(grid, n, rng)


def points_simulated(out: dict, n_points=None) -> int:
    """Robot-env-steps x each robot's points of a ``rollout_open_loop`` result (default: every
    point it returned, NaN past a robot's points; `n_points` [N]: count these instead, e.g. a
    scene's robot points, `robot_points`)."""
    if n_points is None:
        n_points = (~np.isnan(out["positions"][:, 0, :, 0])).sum(axis=1)
    return int((out["env_steps"] * np.asarray(n_points)).sum())


def robot_points(bodies, task) -> np.ndarray:
    """int [N]: the robots' own points on `task` (its scene's passive bodies left out)."""
    from voxtaichi.scene import compile_for_task
    from voxtaichi.tasks.suite import get_task

    return compile_for_task(bodies, get_task(task)).robot_points


def run(sizes=(1, 64, 1024, 8192), precisions=("f64", "f32"), n_control_steps=100, seed=0,
        arch="cpu", log: Callable[[str], None] = print, grid=(3, 3), task="Walker-v0") -> list[dict]:
    """Times one full open-loop episode per batch size and precision; `log` gets each line.

    Bodies: random viable 3x3 ones (the paper's space), or on another grid drawn as EvoGym's
    `sample_robot` draws them (`voxtaichi.morphology.sample_bodies`). Each row also counts
    points simulated per CPU second (robot-env-steps x the robots' own points: a scene's passive
    bodies are simulated, not counted), the work that grows with the body.

    Raises:
        ValueError: as `check`, before anything runs.
    """
    check(sizes, precisions, n_control_steps, arch)
    import taichi as ti

    import voxtaichi
    from voxtaichi import runtime
    from voxtaichi.physics.constants import ACTION_HIGH, ACTION_LOW
    from voxtaichi.tasks.walker import ACTION_REPEAT

    rng = np.random.default_rng(seed)
    grid = tuple(int(s) for s in grid)
    rows = []
    for precision in precisions:
        for n in sizes:
            bodies = benchmark_bodies(grid, n, rng)
            actions = rng.uniform(ACTION_LOW, ACTION_HIGH, (n, n_control_steps, grid[0] * grid[1]))
            if n == sizes[0]:                   # once per precision: later sizes reuse its kernels
                log(f"{precision}  warming up (each precision: {runtime.compile_note()}) ...")
            start = time.perf_counter()
            voxtaichi.rollout_open_loop(bodies, actions[:, :1], precision=precision, arch=arch,
                                        task=task)
            first_call = time.perf_counter() - start
            start, cpu_start = time.perf_counter(), time.process_time()
            out = voxtaichi.rollout_open_loop(bodies, actions, precision=precision, arch=arch,
                                              task=task)
            seconds, cpu_seconds = time.perf_counter() - start, time.process_time() - cpu_start
            steps = int(out["env_steps"].sum())
            point_steps = points_simulated(out, robot_points(bodies, task))
            ended = int((out["done_at"] >= 0).sum())   # unstable, or past the goal, before the end
            threads = ti.lang.impl.current_cfg().cpu_max_num_threads if arch == "cpu" else None
            row = dict(precision=precision, n=n, grid=f"{grid[0]}x{grid[1]}", seconds=seconds,
                       cpu_seconds=cpu_seconds, points_per_cpu_s=point_steps / cpu_seconds,
                       env_steps=steps, steps_per_s=steps / seconds,
                       steps_per_cpu_s=steps / cpu_seconds, threads=threads,
                       first_call_s=first_call, peak_mb=peak_memory_mb(), ended_early=ended)
            rows.append(row)
            early = (f"; {ended} of {n} episodes ended early, so {steps:,} of "
                     f"{n * n_control_steps * ACTION_REPEAT:,} env steps ran" if ended else "")
            log(f"{precision}  N={n:>5}  {row['steps_per_s']:>10,.0f} robot-env-steps/s, "
                f"{row['steps_per_cpu_s']:>8,.0f} per CPU-s, {row['points_per_cpu_s']:,.0f} "
                f"points per CPU-s  ({steps:,} steps in {seconds:.2f} s{early}, "
                f"threads={threads}, first call {first_call:.1f} s, "
                f"peak RSS {row['peak_mb']:,.0f} MB)")
    return rows


def main():
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--sizes", default="1,64,1024,8192")
    parser.add_argument("--precisions", default="f64,f32")
    parser.add_argument("--control-steps", type=int, default=100)
    parser.add_argument("--arch", default="cpu")
    parser.add_argument("--grid", default="3x3", help="body grid RxC (beyond 3x3: sampled as EvoGym does)")
    parser.add_argument("--threads", type=int, default=0, help="Taichi CPU threads (0: all)")
    args = parser.parse_args()
    if args.threads:
        os.environ["VOXTAICHI_THREADS"] = str(args.threads)
    print(f"CPU cores: {os.cpu_count()}, load average {os.getloadavg()[0]:.1f}")
    rows = run(tuple(int(s) for s in args.sizes.split(",")), tuple(args.precisions.split(",")),
               args.control_steps, arch=args.arch, log=lambda line: print(line, flush=True),
               grid=parse_grid(args.grid, MAX_BODY_SIDE))
    print_evogym_ratio(rows)


def print_evogym_ratio(rows, log: Callable[[str], None] = print) -> None:
    """Per-core ratio of the best f64 per-CPU-second figure to EvoGym's recorded speed."""
    f64 = [r for r in rows if r["precision"] == "f64" and r["n"] >= 64]
    if f64:
        best = max(f64, key=lambda r: r["steps_per_cpu_s"])
        lo, hi = EVOGYM_STEPS_PER_S
        log(f"per core (f64, N={best['n']}): {best['steps_per_cpu_s']:,.0f} robot-env-steps per "
            f"CPU-s = {best['steps_per_cpu_s'] / hi:.0f}x-{best['steps_per_cpu_s'] / lo:.0f}x "
            f"EvoGym's {lo:.0f}-{hi:.0f} env steps/s on one core")


if __name__ == "__main__":
    main()
