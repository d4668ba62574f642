"""EvoGym's own Walker-v0 speed against this simulator's, in one run (the ratio per core).

EvoGym steps one robot per environment on one core. Its env steps/s are measured on random
viable 3x3 bodies with random actions, full 500-step episodes; the same kind of episodes are
then run here on one Taichi thread and timed in CPU seconds. Without an importable `evogym` (no
wheel for this Python: evogym 2.0.0 requires Python < 3.11) the EvoGym side is skipped and the
ratio uses the project's recorded 540-720 env steps/s.
Run: `python benchmarks/bench_evogym.py [--bodies 4] [--robots 1024]`.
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


def evogym_steps_per_s(n_bodies: int = 4, n_steps: int = 500, seed: int = 0) -> float | None:
    """EvoGym Walker-v0 env steps per second (wall, one process), or None without evogym."""
    try:
        import evogym.envs  # noqa: F401  (registers Walker-v0)
        import gymnasium as gym
    except ImportError:
        return None
    from voxtaichi.morphology import bodies_from_ids, enumerate_viable

    rng = np.random.default_rng(seed)
    steps, seconds = 0, 0.0
    for body in bodies_from_ids(rng.choice(enumerate_viable((3, 3)), n_bodies), (3, 3)):
        env = gym.make("Walker-v0", body=np.asarray(body), max_episode_steps=n_steps)
        env.reset(seed=int(rng.integers(1 << 31)))
        start = time.perf_counter()
        for _ in range(n_steps):
            _, _, terminated, truncated, _ = env.step(env.action_space.sample())
            steps += 1
            if terminated or truncated:
                env.reset()
        seconds += time.perf_counter() - start
        env.close()
    return steps / seconds


def ours_steps_per_cpu_s(n_robots: int = 1024, n_control_steps: int = 100, seed: int = 0) -> float:
    """Robot-env-steps per CPU second of full open-loop episodes on one Taichi thread."""
    os.environ["VOXTAICHI_THREADS"] = "1"
    import voxtaichi
    from voxtaichi.morphology import bodies_from_ids, enumerate_viable

    rng = np.random.default_rng(seed)
    bodies = bodies_from_ids(rng.choice(enumerate_viable((3, 3)), n_robots), (3, 3))
    actions = rng.uniform(0.6, 1.6, (n_robots, n_control_steps, 9))
    voxtaichi.rollout_open_loop(bodies, actions[:, :1])               # compiles
    start = time.process_time()
    out = voxtaichi.rollout_open_loop(bodies, actions)
    return int(out["env_steps"].sum()) / (time.process_time() - start)


def main():
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--bodies", type=int, default=4, help="EvoGym episodes (one body each)")
    parser.add_argument("--robots", type=int, default=1024)
    args = parser.parse_args()
    evogym = evogym_steps_per_s(args.bodies)
    if evogym is None:
        print("evogym: not importable here (no wheel for this Python); using the recorded "
              f"{RECORDED_EVOGYM[0]:.0f}-{RECORDED_EVOGYM[1]:.0f} env steps/s on one core")
    else:
        print(f"evogym: {evogym:,.0f} env steps/s on one core (measured now)")
    ours = ours_steps_per_cpu_s(args.robots)
    print(f"voxtaichi: {ours:,.0f} robot-env-steps per CPU second (one thread, N={args.robots}, "
          f"f64); load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    if evogym is None:
        print(f"ratio per core: {ours / RECORDED_EVOGYM[1]:.0f}x-{ours / RECORDED_EVOGYM[0]:.0f}x "
              "EvoGym (recorded figure)")
    else:
        print(f"ratio per core: {ours / evogym:.0f}x EvoGym (same run)")


if __name__ == "__main__":
    main()
