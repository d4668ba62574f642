"""EvoGym's own speed against this simulator's on one task (default Walker-v0), in one run (the
ratio per core).

EvoGym steps one robot per environment on one core. Its env steps/s are measured on bodies of
its own `sample_robot` with random actions, 500 env steps each, in an interpreter where EvoGym
is installed (`--evogym-python`, e.g. the one `../shared/reference/build_evogym.sh` builds:
EvoGym is never imported by the project); the same size of bodies is then run here on one
Taichi thread and timed in CPU seconds. Both report points per CPU second too (the work that
grows with the body). Without `--evogym-python` the ratio uses the project's recorded 540-720
env steps/s (3x3).
Run: `python benchmarks/bench_evogym.py [--grid 5x5] [--task Carrier-v0] [--evogym-python VENV/bin/python]`.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))    # this tree's voxtaichi

import numpy as np  # noqa: E402

RECORDED_EVOGYM = (540.0, 720.0)      # env steps/s on one core, measured earlier on this machine


_EVOGYM_SIDE = """
import json, sys, time
import numpy as np, gymnasium as gym
import evogym.envs  # registers the tasks
from evogym import sample_robot
rows, cols, n_bodies, n_steps, seed = (int(a) for a in sys.argv[1:6])
task = sys.argv[6]
np.random.seed(seed)
steps = points = 0
seconds = 0.0
for _ in range(n_bodies):
    body, connections = sample_robot((rows, cols))
    env = gym.make(task, body=body, connections=connections)
    env.reset(seed=seed)
    n_points = env.unwrapped.object_pos_at_time(env.unwrapped.get_time(), "robot").shape[1]
    start = time.process_time()
    for _ in range(n_steps):
        _, _, terminated, truncated, _ = env.step(env.action_space.sample())
        steps += 1
        points += n_points
        if terminated or truncated:
            env.reset()
    seconds += time.process_time() - start
    env.close()
print(json.dumps({"steps_per_cpu_s": steps / seconds, "points_per_cpu_s": points / seconds}))
"""


def evogym_rates(grid=(3, 3), n_bodies: int = 4, n_steps: int = 500, seed: int = 0,
                 python: str | None = None, task: str = "Walker-v0") -> dict | None:
    """EvoGym's env steps and robot points per CPU second on `task` on one core, its bodies
    drawn by its own `sample_robot`; run by `python` (an interpreter where EvoGym is installed,
    e.g. one that `build_evogym.sh` made), or None where there is none. EvoGym is never
    imported here."""
    import json
    import subprocess

    if python is None:
        return None
    done = subprocess.run([python, "-c", _EVOGYM_SIDE, *map(str, (*grid, n_bodies, n_steps, seed)), task],
                          capture_output=True, text=True, cwd="/")
    if done.returncode:
        raise RuntimeError(f"the EvoGym side failed:\n{done.stderr[-2000:]}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def ours_rates(grid=(3, 3), n_robots: int = 1024, n_control_steps: int = 100, seed: int = 0,
               task: str = "Walker-v0") -> dict:
    """Robot-env-steps and robot points per CPU second of open-loop episodes on `task` on one
    Taichi thread (a scene's passive bodies are simulated too, and not counted as points)."""
    os.environ["VOXTAICHI_THREADS"] = "1"
    import voxtaichi
    from voxtaichi.throughput import benchmark_bodies, points_simulated, robot_points

    rng = np.random.default_rng(seed)
    bodies = benchmark_bodies(grid, n_robots, rng)
    actions = rng.uniform(0.6, 1.6, (n_robots, n_control_steps, grid[0] * grid[1]))
    voxtaichi.rollout_open_loop(bodies, actions[:, :1], task=task)    # compiles
    start = time.process_time()
    out = voxtaichi.rollout_open_loop(bodies, actions, task=task, max_env_steps=5 * n_control_steps)
    seconds = time.process_time() - start
    return {"steps_per_cpu_s": int(out["env_steps"].sum()) / seconds,
            "points_per_cpu_s": points_simulated(out, robot_points(bodies, task)) / seconds}


def main():
    from voxtaichi.morphology import MAX_BODY_SIDE, parse_grid

    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--bodies", type=int, default=4, help="EvoGym episodes (one body each)")
    parser.add_argument("--robots", type=int, default=1024)
    parser.add_argument("--grid", default="3x3", help="body grid RxC (up to 10x10)")
    parser.add_argument("--task", default="Walker-v0", help="the task, on both sides")
    parser.add_argument("--evogym-python", help="an interpreter with EvoGym installed "
                        "(../shared/reference/build_evogym.sh VENV: VENV/bin/python)")
    args = parser.parse_args()
    grid = parse_grid(args.grid, MAX_BODY_SIDE)
    evogym = evogym_rates(grid, args.bodies, python=args.evogym_python, task=args.task)
    if evogym is None:
        print("evogym: no --evogym-python given; using the recorded "
              f"{RECORDED_EVOGYM[0]:.0f}-{RECORDED_EVOGYM[1]:.0f} env steps/s on one core (3x3)")
    else:
        print(f"evogym {args.task} {args.grid}: {evogym['steps_per_cpu_s']:,.0f} env steps per CPU-s, "
              f"{evogym['points_per_cpu_s']:,.0f} points per CPU-s (one core, measured now)")
    ours = ours_rates(grid, args.robots, task=args.task)
    print(f"voxtaichi {args.task} {args.grid}: {ours['steps_per_cpu_s']:,.0f} robot-env-steps per CPU-s, "
          f"{ours['points_per_cpu_s']:,.0f} points per CPU-s (one thread, N={args.robots}, f64); "
          f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    if evogym is None:
        print(f"ratio per core: {ours['steps_per_cpu_s'] / RECORDED_EVOGYM[1]:.0f}x-"
              f"{ours['steps_per_cpu_s'] / RECORDED_EVOGYM[0]:.0f}x EvoGym (recorded figure)")
    else:
        print(f"ratio per core: {ours['steps_per_cpu_s'] / evogym['steps_per_cpu_s']:.1f}x EvoGym "
              "(same run)")


if __name__ == "__main__":
    main()
