"""This tree's simulator against another git revision's, in one process: ratio and bit identity.

Absolute throughput on a shared machine is noise; a ratio measured in one process, alternating
the two simulators over the same bodies and actions, is not. The other revision's `voxtaichi`
is extracted with `git archive` into a temporary package (`voxbase`) that shares this tree's
Taichi runtime. Each round resets both simulators and runs the same open-loop episode slice;
after every round their full states must be bit-identical.

Times are CPU seconds of this process (`time.process_time`, all threads), so that other jobs on
the machine inflate them less than wall time; wall-clock ratios are printed too.
Run: `python benchmarks/bench_ab.py --base main [--robots 1024] [--threads 1]`.
"""

from __future__ import annotations

import argparse
import importlib
import os
import subprocess
import sys
import tarfile
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))          # this tree's voxtaichi, not an installed one


def import_revision(rev: str, name: str = "voxbase"):
    """Package `name`: `voxtaichi` as of git revision `rev`, sharing this tree's runtime module."""
    import voxtaichi.runtime

    tmp = Path(tempfile.mkdtemp(prefix="bench_ab_"))
    archive = subprocess.run(["git", "-C", str(ROOT), "archive", rev, "voxtaichi"], check=True,
                             capture_output=True).stdout
    tar_path = tmp / "src.tar"
    tar_path.write_bytes(archive)
    with tarfile.open(tar_path) as tar:
        tar.extractall(tmp, filter="data")
    (tmp / "voxtaichi").rename(tmp / name)
    for path in (tmp / name).rglob("*.py"):
        path.write_text(path.read_text().replace("voxtaichi", name))
    sys.path.insert(0, str(tmp))
    pkg = importlib.import_module(name)
    sys.modules[f"{name}.runtime"] = voxtaichi.runtime      # one Taichi runtime for both
    pkg.runtime = voxtaichi.runtime
    return pkg


def make_sim(pkg, ids, steps_per_call: int, precision: str):
    bodies_mod = importlib.import_module(pkg.__name__ + ".bodies")
    morph = importlib.import_module(pkg.__name__ + ".morphology")
    sim_mod = importlib.import_module(pkg.__name__ + ".physics.simulator")
    batch = bodies_mod.compile_bodies(morph.bodies_from_ids(ids, (3, 3)))
    dims = bodies_mod.grid_capacity((3, 3))
    sim = sim_mod.Simulator(len(ids), *dims, precision=precision, max_steps_per_call=steps_per_call,
                            max_actions=dims[2])
    sim.load(batch)
    return sim, batch


def episode_slice(sim, batch, actions, steps_per_call, repeat=5):
    """Reset, then run len(actions) control steps open loop; returns robot-env-steps done."""
    sim.reset()
    per_call = steps_per_call // repeat
    cells = np.where(batch.actuator_cells >= 0, batch.actuator_cells, 0)
    for k0 in range(0, actions.shape[1], per_call):
        a = actions[:, k0:k0 + per_call]
        a = np.take_along_axis(a, np.broadcast_to(cells[:, None], a.shape[:2] + cells.shape[1:]),
                               axis=2)
        sim.set_actions(a)
        sim.step(a.shape[1] * repeat, repeat)
    return int(sim.status_and_time()[1].sum())


def main():
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--base", default=None,
                        help="git revision to compare with (default: merge base with main)")
    parser.add_argument("--robots", type=int, default=1024)
    parser.add_argument("--control-steps", type=int, default=20, help="per round (5 env steps each)")
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--threads", type=int, default=0, help="Taichi CPU threads (0: all)")
    parser.add_argument("--precision", default="f64")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--cache", action="store_true",
                        help="use Taichi's offline cache (default: off, so first calls compile)")
    args = parser.parse_args()
    if not args.cache:
        os.environ["TI_OFFLINE_CACHE"] = "0"
    if args.base is None:
        args.base = subprocess.run(["git", "-C", str(ROOT), "merge-base", "HEAD", "main"],
                                   check=True, capture_output=True, text=True).stdout.strip()
    if args.threads:
        os.environ["VOXTAICHI_THREADS"] = str(args.threads)
    import taichi as ti

    from voxtaichi import runtime
    from voxtaichi.morphology import enumerate_viable

    runtime.ensure("cpu", args.precision)
    base = import_revision(args.base)
    print(f"base: {args.base}; new: this tree ({ROOT})")
    import voxtaichi
    rng = np.random.default_rng(args.seed)
    ids = rng.choice(enumerate_viable((3, 3)), args.robots)
    actions = rng.uniform(0.6, 1.6, (args.robots, 100, 9))
    steps_per_call = 50
    sims = {}
    for label, pkg in (("base", base), ("new", voxtaichi)):
        sim, batch = make_sim(pkg, ids, steps_per_call, args.precision)
        start = time.perf_counter()
        episode_slice(sim, batch, actions[:, :1], steps_per_call)
        ti.sync()
        print(f"{label}: first call (compile{' or cache load' if args.cache else ''}) "
              f"{time.perf_counter() - start:.1f} s", flush=True)
        sims[label] = (sim, batch)
    cpu = {"base": [], "new": []}
    wall = {"base": [], "new": []}
    identical = True
    offset = 0
    for r in range(args.rounds):
        # a different slice of the action schedule each round, same for both simulators
        acts = np.roll(actions, -offset, axis=1)[:, :args.control_steps]
        offset += 7
        states = {}
        order = ("base", "new") if r % 2 == 0 else ("new", "base")
        for label in order:
            sim, batch = sims[label]
            c0, w0 = time.process_time(), time.perf_counter()
            steps = episode_slice(sim, batch, acts, steps_per_call)
            cpu[label].append((time.process_time() - c0) / steps)
            wall[label].append((time.perf_counter() - w0) / steps)
            states[label] = sim.get_state()
        same = all(np.array_equal(states["base"][k], states["new"][k], equal_nan=True)
                   for k in states["base"])
        identical &= same
        print(f"round {r}: base {1 / cpu['base'][-1]:,.0f}  new {1 / cpu['new'][-1]:,.0f} "
              f"robot-env-steps per CPU-second  (ratio {cpu['base'][-1] / cpu['new'][-1]:.3f}, "
              f"wall ratio {wall['base'][-1] / wall['new'][-1]:.3f})  identical={same}", flush=True)
    cpu_ratio = np.median(np.array(cpu["base"]) / np.array(cpu["new"]))
    wall_ratio = np.median(np.array(wall["base"]) / np.array(wall["new"]))
    print(f"median speed-up new/base: {cpu_ratio:.3f} (CPU time), {wall_ratio:.3f} (wall); "
          f"new {1 / np.median(cpu['new']):,.0f} robot-env-steps per CPU-second; "
          f"states bit-identical: {identical}; load {os.getloadavg()[0]:.1f} on "
          f"{os.cpu_count()} cores; threads "
          f"{ti.lang.impl.current_cfg().cpu_max_num_threads}")
    return 0 if identical else 1


if __name__ == "__main__":
    sys.exit(main())
