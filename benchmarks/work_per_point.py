"""The simulator's work per point simulated, counted in machine instructions, per body grid.

Wall-clock throughput on a shared machine moves by 30% between runs minutes apart, too much to
settle whether 5x5 bodies cost as much per point as 3x3 ones. Instructions executed do not
move: valgrind counts them, whatever else the machine runs. Each grid runs twice under
valgrind (`--tool=cachegrind --cache-sim=no`), one process with a short and one with a long
open-loop episode of the same bodies (one Taichi thread, f64, the kernels loaded from a
private offline cache warmed first); the difference of the two counts, over the difference
of points simulated (robot-env-steps x points), is the work per point with start-up and
compilation cancelled out.

    python -m benchmarks.work_per_point [--grids 3x3,5x5] [--bodies 128] [--control-steps 2,22]

Prints instructions per point-step per grid and each grid's points per instruction as a share
of the first grid's (the per-point speed a quiet core would show, up to memory effects). Each
valgrind run takes one to two minutes on one core.
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import tempfile

import numpy as np

_COUNT = re.compile(r"I\s+refs:\s+([\d,]+)")


def episode(grid: str, n_bodies: int, n_control_steps: int) -> int:
    """Runs one open-loop episode of `n_bodies` random bodies (`voxtaichi.throughput`'s
    benchmark bodies, seed 0); returns the points simulated."""
    import voxtaichi
    from voxtaichi.morphology import parse_grid
    from voxtaichi.physics.constants import ACTION_HIGH, ACTION_LOW
    from voxtaichi.throughput import benchmark_bodies, points_simulated

    shape = parse_grid(grid, 10)
    rng = np.random.default_rng(0)
    bodies = benchmark_bodies(shape, n_bodies, rng)
    actions = rng.uniform(ACTION_LOW, ACTION_HIGH, (n_bodies, n_control_steps, shape[0] * shape[1]))
    return points_simulated(voxtaichi.rollout_open_loop(bodies, actions, precision="f64"))


def _child(args: list[str], env: dict, valgrind: bool) -> tuple[int, int | None]:
    """(points simulated, instructions or None) of `episode(*args)` in a fresh process."""
    command = [sys.executable, "-m", "benchmarks.work_per_point", "--child", *args]
    if valgrind:
        command = ["valgrind", "--tool=cachegrind", "--cache-sim=no",
                   "--cachegrind-out-file=/dev/null", *command]
    done = subprocess.run(command, env=env, capture_output=True, text=True, check=True)
    points = int(re.search(r"points (\d+)", done.stdout).group(1))
    count = _COUNT.search(done.stderr)
    return points, int(count.group(1).replace(",", "")) if count else None


def measure(grids, n_bodies: int, control_steps: tuple[int, int], log=print) -> dict:
    """{grid: instructions per point-step} for each grid (see the module docstring)."""
    cache = tempfile.mkdtemp(prefix="voxtaichi-work-per-point-")
    env = dict(os.environ, VOXTAICHI_THREADS="1", PYTHONHASHSEED="0",
               TI_OFFLINE_CACHE_FILE_PATH=cache)
    per_point = {}
    for grid in grids:
        _child([grid, str(n_bodies), str(control_steps[0])], env, valgrind=False)  # compiles
        (p0, i0), (p1, i1) = (_child([grid, str(n_bodies), str(k)], env, valgrind=True)
                              for k in control_steps)
        per_point[grid] = (i1 - i0) / (p1 - p0)
        log(f"{grid}: {i1 - i0:,} instructions for {p1 - p0:,} more point-steps "
            f"({control_steps[1]} against {control_steps[0]} control steps, {n_bodies} bodies): "
            f"{per_point[grid]:,.0f} instructions per point-step")
    first = grids[0]
    for grid in grids[1:]:
        log(f"{grid} points per instruction: {per_point[first] / per_point[grid]:.1%} of {first}'s")
    return per_point


def main():
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--grids", default="3x3,5x5")
    parser.add_argument("--bodies", type=int, default=128)
    parser.add_argument("--control-steps", default="2,22")
    parser.add_argument("--child", nargs=3, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        grid, n, k = args.child
        print(f"points {episode(grid, int(n), int(k))}", flush=True)
        return
    short, long = (int(k) for k in args.control_steps.split(","))
    measure(args.grids.split(","), args.bodies, (short, long))


if __name__ == "__main__":
    main()
