"""The open-loop gait screen of every task on a small design space, and how degenerate each
task's landscape looks there: the first step of the generality study (studies/2x2-tasks).

For every task of the suite, every viable body of the grid runs its best of the 12 travelling
waves (`voxtaichi.gaits.screen_gaits`, as `cli.py screen` does). Per task:

- moving: the share of bodies whose best gait's rewards (the task's own return, without the
  paper's control penalty) add up to more than 0.1;
- ended early: the share whose best gait's episode ended before the horizon (turned over,
  fell, reached the goal, unstable). Under the paper's penalty of 0.05 per control step, a
  task that ends an episode with -3 pays less for ending it at once than for standing still
  through a long horizon (-10 over 1,000 env steps), so where most best gaits end early, the
  landscape rewards giving up;
- spread: the standard deviation of the best-gait fitness over the bodies, and its range;
- local maxima: bodies whose screened fitness is above every viable one-voxel neighbour's.

    python -m benchmarks.screen_tasks --grid 2x2 --out studies/2x2-tasks/screen.csv
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

MOVING = 0.1          # rewards summed over the episode above this: the body does something


def screen_task(task: str, grid: str) -> dict:
    """Screened fitness of every viable body of `grid` on `task`, and the task's summary."""
    from voxtaichi.gaits import screen_gaits
    from voxtaichi.morphology import bodies_from_ids, enumerate_viable, neighbours
    from voxtaichi.tasks.suite import get_task

    spec = get_task(task)
    ids = enumerate_viable(grid)
    screened = screen_gaits(bodies_from_ids(ids, grid), task=task)
    fitness, steps = screened["fitness"], screened["env_steps"]
    returns = fitness + spec.control_penalty * np.ceil(steps / spec.action_repeat)
    offsets, nbrs = neighbours(ids, grid)
    position = {int(m): i for i, m in enumerate(ids)}
    maxima = sum(all(fitness[i] > fitness[position[int(n)]] for n in nbrs[offsets[i]:offsets[i + 1]])
                 for i in range(len(ids)))
    return dict(task=task, ids=ids, fitness=fitness, env_steps=steps,
                moving=float(np.mean(returns > MOVING)), early=float(np.mean(steps < spec.horizon)),
                std=float(np.std(fitness)),
                low=float(fitness.min()), high=float(fitness.max()), local_maxima=int(maxima))


def choose(rows: list[dict], n: int = 2, min_maxima: int = 5, max_early: float = 0.5) -> list[str]:
    """The `n` tasks other than Walker-v0 that look least degenerate: at least `min_maxima`
    local maxima, at most `max_early` of the best gaits ending early, then the largest share
    of moving bodies times the spread."""
    fit = [r for r in rows if r["task"] != "Walker-v0" and r["local_maxima"] >= min_maxima
           and r["early"] <= max_early]
    return [r["task"] for r in sorted(fit, key=lambda r: -r["moving"] * r["std"])[:n]]


def table(rows: list[dict], chosen: list[str]) -> list[str]:
    lines = ["| task | bodies moving | best gait ends early | fitness std | fitness range | "
             "local maxima | chosen |", "|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['task']} | {r['moving']:.0%} | {r['early']:.0%} | {r['std']:.3f} | {r['low']:.3f} .. "
                     f"{r['high']:.3f} | {r['local_maxima']} | {'yes' if r['task'] in chosen else ''} |")
    return lines


def main():
    import pandas as pd

    from voxtaichi.tasks.suite import task_names

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--grid", default="2x2")
    parser.add_argument("--out", type=Path, default=Path("runs/screen-tasks.csv"))
    args = parser.parse_args()
    rows = []
    for task in task_names():
        start = time.perf_counter()
        rows.append(screen_task(task, args.grid))
        r = rows[-1]
        print(f"{task}: {r['moving']:.0%} moving, {r['early']:.0%} ending early, std {r['std']:.3f}, {r['local_maxima']} local "
              f"maxima ({time.perf_counter() - start:.0f} s)", flush=True)
    chosen = choose(rows)
    print("\n".join(table(rows, chosen)))
    print(f"chosen: {', '.join(chosen)}")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    pd.concat([pd.DataFrame(dict(task=r["task"], morphology_id=r["ids"], fitness=r["fitness"],
                                 env_steps=r["env_steps"]))
               for r in rows]).to_csv(args.out, index=False)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
