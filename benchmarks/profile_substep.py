"""Where a substep's time goes: each phase of the forward driver timed on its own.

Robots are driven with random actions; at several points of the episode each phase is run
many times from the recorded state (reloaded before every repetition, the reload's own cost
subtracted), and the cost per robot per substep is printed, averaged over those points. Times
are CPU time on one Taichi thread (other jobs on a shared machine inflate CPU time far less
than wall time), the best of `--repeats` passes.
Run: `python -m benchmarks.profile_substep`.
"""

import argparse
import os
import time

os.environ.setdefault("VOXTAICHI_THREADS", "1")
os.environ.setdefault("TI_OFFLINE_CACHE", "0")   # the phase kernels differ only by a closure value

import numpy as np  # noqa: E402
import taichi as ti  # noqa: E402

from voxtaichi import runtime  # noqa: E402
from voxtaichi.bodies import compile_bodies  # noqa: E402
from voxtaichi.morphology import MAX_BODY_SIDE, parse_grid  # noqa: E402
from voxtaichi.physics import simulator as sim_module  # noqa: E402
from voxtaichi.physics import substep as phases  # noqa: E402
from voxtaichi.physics.cache import thread_cache  # noqa: E402
from voxtaichi.physics.constants import ACTION_HIGH, ACTION_LOW  # noqa: E402
from voxtaichi.throughput import benchmark_bodies  # noqa: E402

PHASES = ("reload", "substep", "collide", "rest lengths + RK4", "clamp_lengths")


def phase_kernel(name: str, sim):
    """A kernel running phase `name` `reps` times per robot, from the state reloaded each time
    ("reload": the reload alone)."""
    @ti.kernel
    def bench(reps: ti.i32, counts: sim_module.nd, spring_i: sim_module.nd,
              spring_f: sim_module.nd, voxel_i: sim_module.nd, rigid: sim_module.nd,
              fixed: sim_module.nd, state: sim_module.nd, spring_state: sim_module.nd,
              t_corners: sim_module.nd, t_surface: sim_module.nd, t_columns: sim_module.nd,
              t_bounds: sim_module.nd, t_owners: sim_module.nd, t_anchors: sim_module.nd):
        terrain = ti.static(phases.TerrainArgs(t_corners, t_surface, t_columns, t_bounds,
                                               t_owners, t_anchors))
        for r in range(counts.shape[0]):
            body = sim.layout.body_type()
            st = sim.layout.state_type()
            tmp = sim.layout.scratch_type()
            sim_module._load_body(r, body, counts, spring_i, spring_f, voxel_i, rigid, fixed)
            for _ in range(reps):
                sim_module._load_state(r, body, st, state, spring_state)
                if ti.static(name == "substep"):
                    phases.substep(body, st, tmp, terrain)
                elif ti.static(name == "collide"):
                    phases.collide(body, st, tmp, None, terrain)
                elif ti.static(name == "rest lengths + RK4"):
                    phases.relax_rest_lengths(body, st, tmp)
                    phases.integrate(body, st, tmp)
                elif ti.static(name == "clamp_lengths"):
                    phases.clamp_lengths(body, st, tmp)
                sim_module._save_state(r, body, st, state, spring_state)
    return bench


def main():
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--robots", type=int, default=256)
    parser.add_argument("--reps", type=int, default=300)
    parser.add_argument("--precision", default="f64")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--grid", default="3x3", help="body grid (beyond 3x3: sampled as EvoGym does)")
    args = parser.parse_args()
    runtime.ensure("cpu", args.precision)
    rng = np.random.default_rng(0)
    grid = parse_grid(args.grid, MAX_BODY_SIDE)
    batch = compile_bodies(benchmark_bodies(grid, args.robots, rng))
    sim = thread_cache().simulator(batch, args.precision)
    n_cells = grid[0] * grid[1]
    snapshots = []
    for k in range(100):
        sim.set_actions(rng.uniform(ACTION_LOW, ACTION_HIGH, (args.robots, n_cells)))
        sim.step(5)
        if k % 20 == 10:
            snapshots.append(sim.get_state())

    kernels = {name: phase_kernel(name, sim) for name in PHASES}
    threads = ti.lang.impl.current_cfg().cpu_max_num_threads
    cost = {name: float("inf") for name in kernels}
    arrays = (sim.counts, sim.spring_i, sim.spring_f, sim.voxel_i, sim.rigid, sim.fixed, sim.state,
              sim.spring_state, *sim.terrain_arrays)
    for bench in kernels.values():
        bench(1, *arrays)
        ti.sync()
    for _ in range(args.repeats):
        for name, bench in kernels.items():
            total = 0.0
            for state in snapshots:
                sim.set_state(state)
                start = time.process_time()
                bench(args.reps, *arrays)
                ti.sync()
                total += time.process_time() - start
            cost[name] = min(cost[name], total / (len(snapshots) * args.robots * args.reps) * 1e6)
    points = batch.n_points.mean()
    for name in PHASES[1:]:
        print(f"{name:>18}: {cost[name] - cost['reload']:6.3f} us per robot-substep, "
              f"{(cost[name] - cost['reload']) / points * 1e3:6.1f} ns per point (CPU time)")
    print(f"{'state reload':>18}: {cost['reload']:6.3f} us (subtracted above); {threads} thread(s), "
          f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")


if __name__ == "__main__":
    main()
