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
from voxtaichi.physics import simulator as sim_module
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
        def bench(reps: ti.i32, counts: sim_module.nd, spring_i: sim_module.nd,
                  spring_f: sim_module.nd, voxel_i: sim_module.nd, rigid: sim_module.nd,
                  state: sim_module.nd, spring_state: sim_module.nd):
            for r in range(counts.shape[0]):
                body = sim.layout.body_type()
                st = sim.layout.state_type()
                tmp = sim.layout.scratch_type()
                sim_module._load_body(r, body, counts, spring_i, spring_f, voxel_i, rigid)
                for _ in range(reps):
                    sim_module._load_state(r, body, st, state, spring_state)
                    if ti.static(name == "substep"):
                        phases.substep(body, st, tmp)
                    elif ti.static(name == "collide"):
                        phases.collide(body, st, tmp, None)
                    elif ti.static(name == "integrate"):
                        phases.integrate(body, st, tmp)
                    elif ti.static(name == "clamp_lengths"):
                        phases.clamp_lengths(body, st, tmp)
                    sim_module._save_state(r, body, st, state, spring_state)
        kernels[name] = bench

    threads = ti.lang.impl.current_cfg().cpu_max_num_threads
    cost = {}
    arrays = (sim.counts, sim.spring_i, sim.spring_f, sim.voxel_i, sim.rigid, sim.state,
              sim.spring_state)
    for name, bench in kernels.items():
        bench(1, *arrays)
        ti.sync()
        total = 0.0
        for state in snapshots:
            sim.set_state(state)
            start = time.process_time()
            bench(args.reps, *arrays)
            ti.sync()
            total += time.process_time() - start
        cost[name] = total / (len(snapshots) * args.robots * args.reps) * 1e6
    for name in PHASES[1:]:
        print(f"{name:>14}: {cost[name] - cost['reload']:6.3f} us per robot-substep (core time)")
    print(f"{'state reload':>14}: {cost['reload']:6.3f} us (subtracted above)")


if __name__ == "__main__":
    main()
