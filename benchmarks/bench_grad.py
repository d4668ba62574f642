"""Cost of gradients: forward+backward per env step against forward only, and memory.

For random viable 3x3 bodies driven by random actions, one control step (5 env steps) at a time:
  * fast forward: the forward driver (`Simulator`, what `voxtaichi.rollout` uses);
  * taped-driver forward: the differentiable driver's own forward (`DiffSimulator.forward`);
  * forward + backward: what one control step of a gradient costs (`step`, then `vjp`, which
    re-runs the segment under the tape);
  * closed loop: a torch episode (`voxtaichi.autograd.episode`, the paper's MLP) and its
    `backward()`, per env step.
Memory: the differentiable driver's fields (fixed, reused by every control step) and the peak
RSS growth of closed-loop episodes of 100 and 500 env steps (forward + backward).
Compile time is excluded (warm-up first). Run: `python benchmarks/bench_grad.py`.
"""

from __future__ import annotations

import argparse
import resource
import time

import numpy as np


def _per_env_step(fn, env_steps, min_seconds=1.0):
    fn()
    start, calls = time.perf_counter(), 0
    while time.perf_counter() - start < min_seconds:
        fn()
        calls += 1
    return (time.perf_counter() - start) / (calls * env_steps)


def _peak_rss_mb():
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def run(sizes=(1, 8), precision="f64", seed=0) -> list[dict]:
    import torch

    from evo import mlp
    from evo.gradient import mlp_policy
    from voxtaichi import autograd
    from voxtaichi.bodies import compile_bodies
    from voxtaichi.morphology import bodies_from_ids, enumerate_viable

    rng = np.random.default_rng(seed)
    rows = []
    for n in sizes:
        bodies = bodies_from_ids(rng.choice(enumerate_viable((3, 3)), n), (3, 3))
        sim = autograd.simulator_for(compile_bodies(bodies), precision)
        state = sim.initial_state()
        action = rng.uniform(0.6, 1.6, (n, sim.n_actions))
        seeds = (rng.normal(size=(n, sim.env_steps, sim.dims[0], 2)),
                 *rng.normal(size=(2, n, sim.dims[0], 2)))
        env = sim.env_steps
        fast = _per_env_step(lambda: sim.step(*state, action), env)
        taped = _per_env_step(lambda: sim.forward(*state, action), env)
        both = _per_env_step(lambda: (sim.step(*state, action), sim.vjp(*state, action, *seeds)), env)

        dims = mlp.mlp_dims((3, 3))
        weights = torch.tensor(mlp.init_weights(rng, n, (3, 3)), requires_grad=True)
        policy = mlp_policy(weights, dims, sim.bodies.actuator_cells[:, :sim.n_actions])

        def episode(n_ctrl, backward):
            out = autograd.episode(sim, policy, n_ctrl, obs_dim=dims.obs_dim)
            if backward:
                out["fitness"].sum().backward()

        loop_fwd = _per_env_step(lambda: episode(20, False), 20 * env)
        loop_both = _per_env_step(lambda: episode(20, True), 20 * env)
        rss = {}
        for horizon in (100, 500):
            before = _peak_rss_mb()
            episode(horizon // env, True)
            rss[horizon] = _peak_rss_mb() - before
        row = dict(n=n, precision=precision, fast_us=fast * 1e6, taped_us=taped * 1e6,
                   fwd_bwd_us=both * 1e6, loop_fwd_us=loop_fwd * 1e6, loop_fwd_bwd_us=loop_both * 1e6,
                   fields_mb=sim.nbytes() / 2**20, kb_per_robot_substep=sim.nbytes() / (sim.n * sim.n_substeps) / 1024,
                   rss_growth_mb_100=rss[100], rss_growth_mb_500=rss[500])
        rows.append(row)
        print(f"{precision} N={n}: per env step (whole batch) fast forward {row['fast_us']:8.0f} us | taped "
              f"forward {row['taped_us']:8.0f} us | forward+backward {row['fwd_bwd_us']:8.0f} us "
              f"({row['fwd_bwd_us'] / row['fast_us']:.0f}x fast forward)", flush=True)
        print(f"    closed loop (torch MLP): forward {row['loop_fwd_us']:.0f} us, forward+backward "
              f"{row['loop_fwd_bwd_us']:.0f} us per env step | fields {row['fields_mb']:.1f} MB "
              f"({row['kb_per_robot_substep']:.1f} KB per robot and substep), peak RSS growth of a "
              f"100 / 500 env-step episode + backward: {rss[100]:.0f} / {rss[500]:.0f} MB", flush=True)
    return rows


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sizes", default="1,8")
    parser.add_argument("--precision", default="f64")
    args = parser.parse_args()
    run(tuple(int(s) for s in args.sizes.split(",")), args.precision)


if __name__ == "__main__":
    main()
