"""Cost of gradients: forward+backward per env step against forward only, and memory.

For random viable 3x3 bodies driven by random actions, one control step (5 env steps) at a time:
  * fast forward: the forward driver (`Simulator`, what `voxtaichi.rollout` uses);
  * taped-driver forward: the differentiable driver's own forward (`DiffSimulator.forward`; `forward_fast` is the fast one);
  * forward + backward: what one control step of a gradient costs (`step`, then `vjp`, which
    re-runs the segment under the tape);
  * closed loop: a torch episode (`voxtaichi.autograd.episode`, the paper's MLP) and its
    `backward()`, per env step.
Memory: the differentiable driver's fields (fixed, reused by every control step), the bytes
torch's autograd keeps for backward per env step of horizon (counted with saved-tensor hooks:
control-step checkpoints, observations, MLP activations) and the resident-memory growth while a
closed-loop episode's graph is alive (100 and 500 env steps, measured before backward).
Compile time is excluded (warm-up first). Run: `python -m benchmarks.bench_grad`.
"""

from __future__ import annotations

import argparse
import gc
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


def _rss_mb():
    """Current resident set size (Linux), not the peak: the graph's memory shows up while alive."""
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * resource.getpagesize() / 2**20


def _saved_bytes(fn):
    """Run `fn` recording every tensor autograd saves for backward; returns (fn(), bytes), each
    storage counted once."""
    import torch

    storages = {}

    def pack(tensor):
        storage = tensor.untyped_storage()
        storages[storage.data_ptr()] = storage.nbytes()
        return tensor

    with torch.autograd.graph.saved_tensors_hooks(pack, lambda tensor: tensor):
        result = fn()
    return result, sum(storages.values())


def run(sizes=(1, 8), precision="f64", seed=0, timing=True) -> list[dict]:
    import torch

    from evo import mlp
    from evo.trainers.gradient import mlp_policy
    from voxtaichi import autograd
    from voxtaichi.bodies import compile_bodies
    from voxtaichi.morphology import bodies_from_ids, enumerate_viable
    from voxtaichi.physics.cache import thread_cache
    from voxtaichi.physics.constants import ACTION_HIGH, ACTION_LOW
    from voxtaichi.tasks.walker import ACTION_REPEAT

    rng = np.random.default_rng(seed)
    rows = []
    for n in sizes:
        bodies = bodies_from_ids(rng.choice(enumerate_viable((3, 3)), n), (3, 3))
        sim = thread_cache().diff_simulator(compile_bodies(bodies), ACTION_REPEAT, precision)
        state = sim.initial_state()
        action = rng.uniform(ACTION_LOW, ACTION_HIGH, (n, sim.n_actions))
        seeds = (rng.normal(size=(n, sim.env_steps, sim.dims[0], 2)),
                 *rng.normal(size=(2, n, sim.dims[0], 2)))
        env = sim.env_steps

        dims = mlp.mlp_dims((3, 3))
        weights = torch.tensor(mlp.init_weights(rng, n, (3, 3)), requires_grad=True)
        policy = mlp_policy(weights, dims, sim.bodies.actuator_cells[:, :sim.n_actions])

        def episode(n_ctrl, backward):
            out = autograd.episode(sim, policy, n_ctrl, obs_dim=dims.obs_dim)
            if backward:
                out["fitness"].sum().backward()
            return out

        row = dict(n=n, precision=precision)
        if timing:
            row.update(fast_us=_per_env_step(lambda: sim.forward_fast(*state, action), env) * 1e6,
                       taped_us=_per_env_step(lambda: sim.forward(*state, action), env) * 1e6,
                       fwd_bwd_us=_per_env_step(lambda: (sim.forward_fast(*state, action),
                                                         sim.vjp(*state, action, *seeds)), env) * 1e6,
                       loop_fwd_us=_per_env_step(lambda: episode(20, False), 20 * env) * 1e6,
                       loop_fwd_bwd_us=_per_env_step(lambda: episode(20, True), 20 * env) * 1e6)
        episode(1, True)                               # warm-up: compiled kernels, first allocations
        saved, rss = {}, {}
        for horizon in (100, 500):
            gc.collect()
            before = _rss_mb()
            out, saved[horizon] = _saved_bytes(lambda: episode(horizon // env, False))
            rss[horizon] = _rss_mb() - before          # the graph of this episode is alive here
            out["fitness"].sum().backward()
            del out
        per_step_kb = saved[500] / (500 * n) / 1024
        kb_substep = sim.nbytes() / (sim.n * sim.n_substeps) / 1024
        row.update(fields_mb=sim.nbytes() / 2**20, kb_per_robot_substep=kb_substep,
                   saved_kb_per_robot_env_step=per_step_kb, saved_mb_500=saved[500] / 2**20,
                   rss_growth_mb_100=rss[100], rss_growth_mb_500=rss[500],
                   untaped_episode_mb_per_robot=kb_substep * 500 * sim.n_substeps / sim.env_steps / 1024)
        rows.append(row)
        if timing:
            print(f"{precision} N={n}: per env step (whole batch) fast forward {row['fast_us']:8.0f} us | taped "
                  f"forward {row['taped_us']:8.0f} us | forward+backward {row['fwd_bwd_us']:8.0f} us "
                  f"({row['fwd_bwd_us'] / row['fast_us']:.0f}x fast forward)", flush=True)
            print(f"    closed loop (torch MLP): forward {row['loop_fwd_us']:.0f} us, forward+backward "
                  f"{row['loop_fwd_bwd_us']:.0f} us per env step "
                  f"({row['loop_fwd_bwd_us'] / row['fast_us']:.0f}x fast forward)", flush=True)
        print(f"{precision} N={n} memory: driver fields {row['fields_mb']:.1f} MB ({kb_substep:.1f} KB per robot "
              f"and substep, fixed) | kept for backward {per_step_kb:.2f} KB per robot and env step "
              f"({row['saved_mb_500']:.2f} MB for the 500-step episode) | RSS growth with the graph alive, "
              f"100 / 500 env steps: {rss[100]:.1f} / {rss[500]:.1f} MB | one tape over a whole 500-step "
              f"episode would need {row['untaped_episode_mb_per_robot']:.0f} MB per robot", flush=True)
    return rows


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sizes", default="1,8")
    parser.add_argument("--precision", default="f64")
    parser.add_argument("--memory-only", action="store_true", help="skip the timings")
    args = parser.parse_args()
    run(tuple(int(s) for s in args.sizes.split(",")), args.precision, timing=not args.memory_only)


if __name__ == "__main__":
    main()
