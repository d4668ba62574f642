"""The open-loop gait screen of every task on a small design space, and how degenerate each
task's landscape looks there: the first step of the generality study (studies/2x2-tasks).

For every task of the suite, every viable body of the grid runs its best of the 12 travelling
waves (`voxtaichi.gaits.screen_gaits`, as `cli.py screen` does). Per task:

- moving: the share of bodies whose rewards add up to more than 0.1 over the episode (the
  fitness above standing still, whose score is minus the control penalties);
- spread: the standard deviation of the best-gait fitness over the bodies, and its range;
- local maxima: bodies whose screened fitness is above every viable one-voxel neighbour's.

    python -m benchmarks.screen_tasks --grid 2x2 --out studies/2x2-tasks/screen.csv
"""

from __future__ import annotations

import argparse
import math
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
    fitness = screen_gaits(bodies_from_ids(ids, grid), task=task)["fitness"]
    still = -spec.control_penalty * math.ceil(spec.horizon / spec.action_repeat)
    offsets, nbrs = neighbours(ids, grid)
    position = {int(m): i for i, m in enumerate(ids)}
    maxima = sum(all(fitness[i] > fitness[position[int(n)]] for n in nbrs[offsets[i]:offsets[i + 1]])
                 for i in range(len(ids)))
    return dict(task=task, ids=ids, fitness=fitness,
                moving=float(np.mean(fitness - still > MOVING)), std=float(np.std(fitness)),
                low=float(fitness.min()), high=float(fitness.max()), local_maxima=int(maxima))


def choose(rows: list[dict], n: int = 2, min_maxima: int = 5) -> list[str]:
    """The `n` tasks other than Walker-v0 that look least degenerate: at least `min_maxima`
    local maxima, then the largest share of moving bodies times the spread."""
    fit = [r for r in rows if r["task"] != "Walker-v0" and r["local_maxima"] >= min_maxima]
    return [r["task"] for r in sorted(fit, key=lambda r: -r["moving"] * r["std"])[:n]]


def table(rows: list[dict], chosen: list[str]) -> list[str]:
    lines = ["| task | bodies moving | fitness std | fitness range | local maxima | chosen |",
             "|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['task']} | {r['moving']:.0%} | {r['std']:.3f} | {r['low']:.3f} .. "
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
        print(f"{task}: {r['moving']:.0%} moving, std {r['std']:.3f}, {r['local_maxima']} local "
              f"maxima ({time.perf_counter() - start:.0f} s)", flush=True)
    chosen = choose(rows)
    print("\n".join(table(rows, chosen)))
    print(f"chosen: {', '.join(chosen)}")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    pd.concat([pd.DataFrame(dict(task=r["task"], morphology_id=r["ids"], fitness=r["fitness"]))
               for r in rows]).to_csv(args.out, index=False)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
