"""The simulator on a GPU: parity with EvoGym's recordings, then throughput, in one short run.

1. Parity on `--arch` (default cuda), f64: the 48 recorded open-loop bodies over 500 env steps
   (max |position error| after 1/10/50/100/500 env steps, which must stay <= 1e-9 over the first
   100; fitness Spearman >= 0.99) and the 144 closed-loop MLP controllers (first observations
   and actions <= 1e-9, fitness Spearman >= 0.99). A GPU's tanh may differ from the CPU's by an
   ulp, so GPU trajectories need not be bit-identical to the CPU's; these are the bars the CPU
   meets against EvoGym.
2. Throughput: robot-env-steps/s of open-loop episodes of random viable 3x3 bodies for
   N = 1,024 ... 65,536 (f64, then f32), compile time excluded; `--block-dims` also times other
   robots-per-block settings at the largest N.

Exits non-zero if a parity bar fails. Run: `python benchmarks/gpu_check.py` (about two minutes
on one GPU plus compilation); `--arch cpu --sizes 64 --control-steps 10` dry-runs it here.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))          # this tree's voxtaichi

import numpy as np  # noqa: E402
from scipy.stats import spearmanr  # noqa: E402

DATA = ROOT / "tests" / "data"


def parity(arch: str) -> bool:
    import voxtaichi
    from benchmarks.parity_report import open_loop_recordings

    ok = True
    d, bodies, actions = open_loop_recordings()
    n = len(bodies)
    out = voxtaichi.rollout_open_loop(bodies, actions, precision="f64", arch=arch)
    print(f"[{arch} f64] open loop, {n} bodies: max |position error| after env step")
    for t in (1, 10, 50, 100, 500):
        err = [np.abs(out["positions"][j, t, :d[f"b{j}_positions"].shape[2]]
                      - d[f"b{j}_positions"][t].T).max() for j in range(n)]
        print(f"    {t:>3}: median {np.median(err):.1e}, max {np.max(err):.1e}")
        if t <= 100 and np.max(err) > 1e-9:
            ok = False
    ref = np.array([float(d[f"b{j}_fitness"]) for j in range(n)])
    rho = spearmanr(out["fitness"], ref).statistic
    print(f"    fitness max |error| {np.abs(out['fitness'] - ref).max():.1e}, Spearman {rho:.4f}")
    ok &= rho >= 0.99
    c = np.load(DATA / "evogym_walker_closedloop.npz")
    out = voxtaichi.evaluate_mlp(c["bodies"], c["weights"], precision="f64", arch=arch,
                                 return_first_steps=3)
    first = max(np.abs(out["first_obs"] - c["first_obs"]).max(),
                np.abs(out["first_actions"] - c["first_actions"]).max())
    rho = spearmanr(out["fitness"], c["fitness"]).statistic
    print(f"[{arch} f64] closed loop, {len(c['fitness'])} controllers: first observations and "
          f"actions max |error| {first:.1e}; fitness Spearman {rho:.4f}")
    ok &= first <= 1e-9 and rho >= 0.99
    print(f"parity: {'PASS' if ok else 'FAIL'}", flush=True)
    return ok


def throughput(arch: str, sizes, precisions, n_control_steps: int, block_dims, seed: int = 0):
    import taichi as ti

    from voxtaichi import runtime
    from voxtaichi.bodies import compile_bodies
    from voxtaichi.morphology import bodies_from_ids, enumerate_viable
    from voxtaichi.physics.simulator import Simulator
    from voxtaichi.rollout import grid_capacity

    rng = np.random.default_rng(seed)
    viable = enumerate_viable((3, 3))
    dims = grid_capacity((3, 3))
    for precision in precisions:
        runtime.ensure(arch, precision)
        for n in sizes:
            for block_dim in ([None] + list(block_dims) if n == max(sizes) else [None]):
                batch = compile_bodies(bodies_from_ids(rng.choice(viable, n), (3, 3)))
                actions = rng.uniform(0.6, 1.6, (n, n_control_steps, dims[2]))
                sim = Simulator(n, *dims, precision=precision, arch=arch, max_steps_per_call=50,
                                max_actions=dims[2], block_dim=block_dim)
                sim.load(batch)
                sim.set_actions(actions[:, :10])
                start = time.perf_counter()
                sim.step(50, 5)                 # compiles
                ti.sync()
                compile_s = time.perf_counter() - start
                sim.reset()
                start = time.perf_counter()
                for k in range(0, n_control_steps, 10):
                    sim.set_actions(actions[:, k:k + 10])
                    sim.step(5 * actions[:, k:k + 10].shape[1], 5)
                ti.sync()
                seconds = time.perf_counter() - start
                steps = int(sim.status_and_time()[1].sum())
                print(f"[{arch} {precision}] N={n:>6}  block_dim={sim.layout.block_dim:>3}  "
                      f"{steps / seconds:>12,.0f} robot-env-steps/s  ({steps:,} steps in "
                      f"{seconds:.2f} s; first call {compile_s:.1f} s)", flush=True)
                del sim


def main():
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--arch", default="cuda")
    parser.add_argument("--sizes", default="1024,4096,16384,65536")
    parser.add_argument("--precisions", default="f64,f32")
    parser.add_argument("--control-steps", type=int, default=100)
    parser.add_argument("--block-dims", default="32,128", help="also timed at the largest N")
    parser.add_argument("--skip-parity", action="store_true")
    args = parser.parse_args()
    ok = True if args.skip_parity else parity(args.arch)
    throughput(args.arch, [int(s) for s in args.sizes.split(",")], args.precisions.split(","),
               args.control_steps, [int(b) for b in args.block_dims.split(",") if b])
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
