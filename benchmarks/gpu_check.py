"""The simulator on a GPU: parity, throughput, co-optimization and sweep, in one short run.

1. Parity on `--arch` (default cuda) against EvoGym's recordings (tests/data), in f64 where the
   arch has it (cpu, cuda), else f32 (SPIR-V archs: vulkan, metal; `voxtaichi.runtime`):
   the 48 recorded open-loop bodies (max |position error| after 1/10/50/100/500 env steps;
   f64 bar <= 1e-9 over the first 100, fitness Spearman >= 0.99) and the 144 closed-loop MLP
   controllers (first observations and actions <= 1e-9, fitness Spearman >= 0.99). A GPU's
   tanh may differ from the CPU's by an ulp, so GPU trajectories need not be bit-identical to
   the CPU's; these are the bars the CPU meets against EvoGym. f32 is not EvoGym parity (the
   CPU's f32 run is 1e-3 off after one env step), so in f32 the errors against the recordings
   are printed beside the CPU's f32 ones, and the bar is agreement with the CPU's f32 run on the
   same inputs: positions <= 1e-4 over the first 10 env steps, first observations and actions
   <= 1e-3 (round-off: the two compilers order and fuse operations differently).
2. Throughput: robot-env-steps/s of open-loop episodes of random viable 3x3 bodies for
   N = 1,024 ... 65,536 (f64, then f32; precisions the arch lacks are skipped), compile time
   excluded; `--block-dims` also times other robots-per-block settings at the largest N.
3. One co-optimization generation (AFPO, `--coopt-runs` runs, default 100, on 3x3: the
   initial population and one more generation, through `evo.coopt.driver.run_coopt`) and one
   sweep batch (`--sweep-batch` morphologies, default the largest N / 21, for two AFPO
   generations, through `evo.landscape.sweep.run_sweep`), each with the paper's budget extrapolated
   (3 algorithms x 100 runs x 10,000 generations; the full 3x3 sweep).

`--control-steps` (default 100: Walker-v0's full 500 env steps) is the episode length of every
part; shorter episodes make a dry run (parity then compares the steps that ran and leaves out
the fitness correlations; the extrapolations scale the measured rate linearly to 500 env
steps). Exits non-zero if a parity bar fails. Run: `python -m benchmarks.gpu_check` (sized to
finish in about 8 minutes on one GPU, compilation included; not yet run on one). Dry runs:
`--arch cpu --sizes 64 --control-steps 10` (under two minutes on 2 cores); on Mesa's software
Vulkan device (300x slower than the CPU backend) `--arch vulkan --sizes 8 --control-steps 2
--parity-bodies 8 --coopt-runs 2 --sweep-batch 2 --block-dims ""` (a few minutes: each other
block size would compile the kernel again).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))          # this tree's voxtaichi

import numpy as np  # noqa: E402
from scipy.stats import spearmanr  # noqa: E402

DATA = ROOT / "tests" / "data"
MAX_ENV_STEPS, ACTION_REPEAT = 500, 5        # Walker-v0's time limit; the paper's action repeat
CHECKPOINTS = (1, 10, 50, 100, 500)          # env steps at which position errors are printed
F64_BAR, SPEARMAN_BAR = 1e-9, 0.99           # the CPU's bars against EvoGym (f64)
F32_STEPS, F32_POSITION_BAR, F32_FIRST_BAR = 10, 1e-4, 1e-3   # f32: against the CPU's f32 run


class ShortEpisodes:
    """`voxtaichi.evaluate_mlp` with episodes cut to `env_steps` (a dry run's --control-steps)."""

    def __init__(self, env_steps: int):
        self.env_steps = env_steps

    def __call__(self, bodies, weights, precision="f64", arch="cpu"):
        import voxtaichi
        return voxtaichi.evaluate_mlp(bodies, weights, precision=precision, arch=arch,
                                      max_env_steps=self.env_steps)


def evaluator(control_steps: int):
    """The co-optimization's and sweep's evaluator: evaluate_mlp, shortened for a dry run."""
    import voxtaichi
    horizon = ACTION_REPEAT * control_steps
    return voxtaichi.evaluate_mlp if horizon >= MAX_ENV_STEPS else ShortEpisodes(horizon)


def best_precision(arch: str) -> str:
    """f64 where the arch runs it, else f32 (SPIR-V archs; "gpu": whichever Taichi picks)."""
    from voxtaichi import runtime
    if arch == "gpu":
        runtime.ensure(arch, "f32")
        arch = runtime.resolved_arch(arch)
    return "f64" if "f64" in runtime.supported_precisions(arch) else "f32"


def _recordings(n_bodies: int | None):
    from benchmarks.parity_report import open_loop_recordings
    d, bodies, actions = open_loop_recordings()
    c = dict(np.load(DATA / "evogym_walker_closedloop.npz"))
    n, m = (len(bodies), len(c["fitness"])) if not n_bodies else (n_bodies, n_bodies)
    return d, bodies[:n], actions[:n], {k: v[:m] for k, v in c.items()}


def _episodes(arch, precision, control_steps, bodies, actions, c):
    import voxtaichi
    start = time.perf_counter()
    horizon = min(MAX_ENV_STEPS, ACTION_REPEAT * control_steps)
    ol = voxtaichi.rollout_open_loop(bodies, actions[:, :control_steps], precision=precision,
                                     arch=arch)
    cl = voxtaichi.evaluate_mlp(c["bodies"], c["weights"], precision=precision, arch=arch,
                                max_env_steps=horizon, return_first_steps=min(3, control_steps))
    return ol, cl, time.perf_counter() - start


def _position_errors(positions, d, horizon) -> dict:
    """Max over bodies of max |position - EvoGym's| after each checkpoint <= horizon (a NaN
    where EvoGym has a position counts as infinite)."""
    out = {}
    for t in (t for t in CHECKPOINTS if t <= horizon):
        err = [np.nan_to_num(np.abs(positions[j, t, :d[f"b{j}_positions"].shape[2]]
                                    - d[f"b{j}_positions"][t].T), nan=np.inf).max()
               for j in range(len(positions))]
        out[t] = (float(np.median(err)), float(np.max(err)))
    return out


def _against_evogym(label, ol, cl, d, c, horizon, cpu=None):
    """Print the errors against the recordings (beside the CPU's, if given); returns
    (max position error over the first 100 env steps, first obs/actions error, Spearman of the
    open-loop and closed-loop fitness, None when the episodes were shortened)."""
    n, full = len(ol["fitness"]), horizon >= MAX_ENV_STEPS
    errors = _position_errors(ol["positions"], d, horizon)
    beside = _position_errors(cpu[0]["positions"], d, horizon) if cpu else {}
    print(f"[{label}] open loop, {n} bodies: max |position error| against EvoGym after env step"
          + (" (the CPU's in the same precision in brackets)" if cpu else ""))
    for t, (median, worst) in errors.items():
        extra = f"   [cpu: median {beside[t][0]:.1e}, max {beside[t][1]:.1e}]" if cpu else ""
        print(f"    {t:>3}: median {median:.1e}, max {worst:.1e}{extra}")
    rho_open = rho_closed = None
    if full:
        ref = np.array([float(d[f"b{j}_fitness"]) for j in range(n)])
        rho_open = spearmanr(ol["fitness"], ref).statistic
        print(f"    fitness max |error| {np.abs(ol['fitness'] - ref).max():.1e}, Spearman "
              f"{rho_open:.4f}")
    k = cl["first_obs"].shape[1]
    first = max(np.abs(cl["first_obs"] - c["first_obs"][:, :k]).max(),
                np.abs(cl["first_actions"] - c["first_actions"][:, :k]).max())
    line = (f"[{label}] closed loop, {len(cl['fitness'])} controllers: first {k} observations "
            f"and actions max |error| {first:.1e}")
    if full:
        rho_closed = spearmanr(cl["fitness"], c["fitness"]).statistic
        line += f"; fitness Spearman {rho_closed:.4f}"
    else:
        line += f" (episodes of {horizon} env steps: no fitness correlation)"
    print(line)
    worst = max((v[1] for t, v in errors.items() if t <= 100), default=0.0)
    return worst, first, rho_open, rho_closed


def parity(arch: str, control_steps: int = 100, n_bodies: int | None = None) -> bool:
    """Parity on `arch` in its best precision; True when every bar holds (see the docstring)."""
    precision = best_precision(arch)
    horizon = min(MAX_ENV_STEPS, ACTION_REPEAT * control_steps)
    d, bodies, actions, c = _recordings(n_bodies)
    ol, cl, seconds = _episodes(arch, precision, control_steps, bodies, actions, c)
    print(f"[{arch} {precision}] parity episodes ({horizon} env steps): {seconds:.1f} s, "
          f"compilation included", flush=True)
    label = f"{arch} {precision}"
    if precision == "f64":
        worst, first, rho_open, rho_closed = _against_evogym(label, ol, cl, d, c, horizon)
        ok = worst <= F64_BAR and first <= F64_BAR
        ok &= all(r is None or r >= SPEARMAN_BAR for r in (rho_open, rho_closed))
    else:
        cpu = _episodes("cpu", precision, control_steps, bodies, actions, c)
        _against_evogym(label, ol, cl, d, c, horizon, cpu=cpu)
        steps = min(F32_STEPS, horizon)
        position = np.nan_to_num(np.abs(ol["positions"][:, :steps + 1]
                                        - cpu[0]["positions"][:, :steps + 1]), nan=0.0).max()
        same_nan = np.array_equal(np.isnan(ol["positions"]), np.isnan(cpu[0]["positions"]))
        first = max(np.abs(cl["first_obs"] - cpu[1]["first_obs"]).max(),
                    np.abs(cl["first_actions"] - cpu[1]["first_actions"]).max())
        ran = (np.array_equal(ol["env_steps"], cpu[0]["env_steps"])      # no step lost
               and np.array_equal(ol["done_at"], cpu[0]["done_at"])
               and np.array_equal(cl["env_steps"], cpu[1]["env_steps"]))
        print(f"[{label}] against the CPU's f32 run: positions max |difference| over the first "
              f"{steps} env steps {position:.1e} (bar {F32_POSITION_BAR:.0e}), first observations "
              f"and actions {first:.1e} (bar {F32_FIRST_BAR:.0e}); episode lengths equal: {ran}; "
              f"NaN pattern equal: {same_nan}")
        ok = position <= F32_POSITION_BAR and first <= F32_FIRST_BAR and ran and same_nan
    print(f"parity: {'PASS' if ok else 'FAIL'}", flush=True)
    return bool(ok)


def throughput(arch: str, sizes, precisions, n_control_steps: int, block_dims, seed: int = 0):
    import taichi as ti

    from voxtaichi import runtime
    from voxtaichi.bodies import compile_bodies
    from voxtaichi.morphology import bodies_from_ids, enumerate_viable
    from voxtaichi.bodies import grid_capacity
    from voxtaichi.physics.simulator import Simulator

    rng = np.random.default_rng(seed)
    viable = enumerate_viable((3, 3))
    dims = grid_capacity((3, 3))
    if arch == "cpu" and block_dims:
        print("[cpu] --block-dims skipped: Taichi's CPU runtime ignores block_dim")
        block_dims = []
    for precision in precisions:
        supported = runtime.supported_precisions(runtime.resolved_arch(arch))
        if precision not in supported:
            print(f"[{arch} {precision}] skipped: {arch} runs {', '.join(supported)} only "
                  "(voxtaichi.runtime)")
            continue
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
                sim.step(min(50, 5 * n_control_steps), 5)      # compiles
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


def _paper_time(seconds: float) -> str:
    from evo.progress import format_duration
    return f"{format_duration(seconds)} ({seconds / 86400 / 365.25:,.2f} years)"


def coopt_generation(arch: str, precision: str, n_runs: int, control_steps: int) -> None:
    """One AFPO co-optimization generation of `n_runs` runs on 3x3 (the initial population and
    one more), through the driver, and the paper's budget at that rate."""
    from evo.coopt.algorithms import CooptConfig
    from evo.coopt.driver import estimate_cost, run_coopt

    config = CooptConfig("afpo", grid="3x3", n_runs=n_runs, generations=1, precision=precision,
                         arch=arch)
    with tempfile.TemporaryDirectory() as out:
        summary = run_coopt(config, Path(out), evaluate=evaluator(control_steps), progress=False,
                            episodes_per_s=1.0, log=lambda _: None)
    per_generation = summary.seconds / summary.n_generations_run
    scale = min(MAX_ENV_STEPS, ACTION_REPEAT * control_steps) / MAX_ENV_STEPS
    rate = summary.episodes / summary.seconds * scale     # full-length episodes per second
    print(f"[{arch} {precision}] co-optimization: AFPO, {n_runs} runs on 3x3, generations 0-1: "
          f"{summary.episodes:,} episodes ({summary.env_steps:,} env steps) in "
          f"{summary.seconds:.1f} s ({summary.evaluate_seconds:.1f} s in the simulator), "
          f"{per_generation:.2f} s per generation", flush=True)
    total = sum(estimate_cost(CooptConfig(algorithm, grid="3x3"), episodes_per_s=rate).seconds
                for algorithm in ("afpo", "mip", "map-elites"))
    print(f"    paper budget (AFPO, MIP, MAP-Elites x 100 runs x 10,000 generations) at this "
          f"rate{' scaled to 500-env-step episodes' if scale < 1 else ''}: {_paper_time(total)}")


def sweep_batch(arch: str, precision: str, n_morphologies: int, control_steps: int) -> None:
    """One sweep batch (`n_morphologies` 3x3 morphologies, two AFPO generations) through
    `run_sweep`, and the paper's full 3x3 sweep at that rate."""
    from evo.landscape.sweep import SweepConfig, estimate_cost, run_sweep
    from voxtaichi.morphology import enumerate_viable

    viable = enumerate_viable((3, 3))
    ids = viable[np.linspace(0, len(viable) - 1, n_morphologies).astype(int)]
    config = SweepConfig(grid="3x3", generations=2, batch_size=n_morphologies,
                         chunk_size=n_morphologies, ids=tuple(int(i) for i in ids),
                         precision=precision, arch=arch)
    with tempfile.TemporaryDirectory() as out:
        summary = run_sweep(config, out, evaluate=evaluator(control_steps), progress=False,
                            episodes_per_s=1.0, log=lambda _: None)
    episodes = summary.cost.episodes
    scale = min(MAX_ENV_STEPS, ACTION_REPEAT * control_steps) / MAX_ENV_STEPS
    rate = episodes / summary.seconds * scale
    full = estimate_cost(SweepConfig(grid="3x3"))
    print(f"[{arch} {precision}] sweep batch: {n_morphologies:,} morphologies x "
          f"{config.pop_size + 1} controllers, 2 generations: {episodes:,} episodes in "
          f"{summary.seconds:.1f} s", flush=True)
    print(f"    paper sweep ({full.n_morphologies:,} morphologies, {full.episodes:,} episodes) at "
          f"this rate{' scaled to 500-env-step episodes' if scale < 1 else ''}: "
          f"{_paper_time(full.episodes / rate)}")


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--arch", default="cuda")
    parser.add_argument("--sizes", default="1024,4096,16384,65536")
    parser.add_argument("--precisions", default="f64,f32")
    parser.add_argument("--control-steps", type=int, default=100,
                        help="episode length of every part (100: Walker-v0's 500 env steps)")
    parser.add_argument("--block-dims", default="32,128", help="also timed at the largest N")
    parser.add_argument("--parity-bodies", type=int, default=0,
                        help="the first K recorded bodies and controllers (0: all 48 and 144)")
    parser.add_argument("--coopt-runs", type=int, default=100)
    parser.add_argument("--sweep-batch", type=int, default=0,
                        help="morphologies of the sweep batch (0: the largest N / 21)")
    parser.add_argument("--skip-parity", action="store_true")
    args = parser.parse_args(argv)
    from voxtaichi import runtime
    sizes = [int(s) for s in args.sizes.split(",")]
    if args.control_steps < 1 or min(sizes) < 1:
        parser.error("--control-steps and --sizes must be >= 1")
    start = time.perf_counter()
    try:
        precision = best_precision(args.arch)
        runtime.ensure(args.arch, precision)
    except ValueError as err:              # an unknown or absent arch: one line
        print(f"error: {err}", file=sys.stderr)
        return 2
    ok = True if args.skip_parity else parity(args.arch, args.control_steps,
                                              args.parity_bodies or None)
    throughput(args.arch, sizes, args.precisions.split(","), args.control_steps,
               [int(b) for b in args.block_dims.split(",") if b])
    coopt_generation(args.arch, precision, args.coopt_runs, args.control_steps)
    sweep_batch(args.arch, precision, args.sweep_batch or max(1, max(sizes) // 21),
                args.control_steps)
    print(f"gpu_check on {args.arch} ({runtime.resolved_arch(args.arch)}): "
          f"{time.perf_counter() - start:.0f} s in all; parity {'PASS' if ok else 'FAIL'}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
