"""Where a substep's time goes: each phase of the forward driver timed on its own.

Robots are driven with random actions; at several points of the episode each phase is run
many times from the recorded state (reloaded before every repetition, the reload's own cost
subtracted), and the cost per robot per substep is printed, averaged over those points.
Run: `python benchmarks/profile_substep.py`.
"""

import argparse
import time

import numpy as np
import taichi as ti

from voxtaichi import runtime
from voxtaichi.bodies import compile_bodies
from voxtaichi.morphology import bodies_from_ids, enumerate_viable
from voxtaichi.physics import substep as phases
from voxtaichi.rollout import simulator_for

PHASES = ("reload", "substep", "collide", "integrate", "clamp_lengths")


def main():
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--robots", type=int, default=256)
    parser.add_argument("--reps", type=int, default=300)
    parser.add_argument("--precision", default="f64")
    args = parser.parse_args()
    runtime.ensure("cpu", args.precision)
    rng = np.random.default_rng(0)
    batch = compile_bodies(bodies_from_ids(rng.choice(enumerate_viable((3, 3)), args.robots),
                                           (3, 3)))
    sim = simulator_for(batch, args.precision)
    snapshots = []
    for k in range(100):
        sim.set_actions(rng.uniform(0.6, 1.6, (args.robots, 9)))
        sim.step(5)
        if k % 20 == 10:
            snapshots.append(sim.get_state())

    kernels = {}
    for name in PHASES:
        @ti.kernel
        def bench(reps: ti.i32):
            for r in range(sim.n):
                body = sim.layout.body_type()
                st = sim.layout.state_type()
                tmp = sim.layout.scratch_type()
                sim._load_body(r, body)
                for _ in range(reps):
                    sim._load_state(r, body.n_points, body.n_springs, st)
                    if ti.static(name == "substep"):
                        phases.substep(body, st, tmp)
                    elif ti.static(name == "collide"):
                        phases.collide(body, st, tmp)
                    elif ti.static(name == "integrate"):
                        phases.integrate(body, st, tmp)
                    elif ti.static(name == "clamp_lengths"):
                        phases.clamp_lengths(body, st, tmp)
                    sim._save_state(r, body.n_points, body.n_springs, st)
        kernels[name] = bench

    threads = ti.lang.impl.current_cfg().cpu_max_num_threads
    cost = {}
    for name, bench in kernels.items():
        bench(1)
        ti.sync()
        total = 0.0
        for state in snapshots:
            sim.set_state(state)
            start = time.perf_counter()
            bench(args.reps)
            ti.sync()
            total += time.perf_counter() - start
        cost[name] = total / (len(snapshots) * args.robots * args.reps) * 1e6 * threads
    for name in PHASES[1:]:
        print(f"{name:>14}: {cost[name] - cost['reload']:6.3f} us per robot-substep (core time)")
    print(f"{'state reload':>14}: {cost['reload']:6.3f} us (subtracted above)")


if __name__ == "__main__":
    main()
