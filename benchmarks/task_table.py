"""The task suite's table and pictures for docs/tasks.md: each task's observation, reward,
endings and horizon (from its definition, `voxtaichi.tasks.suite`), its parity with EvoGym 2.0.0
(from the recorded episodes the tests replay: the robot's positions on fixed worlds, every
object's in scenes with passive bodies), and one picture of its world with a robot at its start
cell, drawn by the project's renderer.

    python -m benchmarks.task_table            # prints the table
    python -m benchmarks.task_table --write    # also writes docs/tasks.md's table and pictures
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "tasks.md"
PICTURES = ROOT / "docs" / "tasks"
BEGIN, END = "<!-- task-table: begin -->", "<!-- task-table: end -->"
PICTURE_BODY = np.array([[3, 3, 3, 3, 3], [3, 0, 0, 0, 3], [3, 3, 3, 3, 3], [4, 4, 4, 4, 4],
                         [4, 0, 4, 0, 4]])          # a 5x5 robot for the pictures
SMALL_BODY = np.array([[3, 3, 3], [3, 0, 3], [3, 0, 3]])


def parity() -> dict[str, dict]:
    """Per task, over the recorded 3x3 episodes: the largest position and reward differences
    from EvoGym up to env step 100, and how many episodes ended at EvoGym's step."""
    sys.path.insert(0, str(ROOT / "tests"))
    from test_task_parity import PARITY_STEPS, _by_task, _full_episodes

    from voxtaichi.tasks.suite import get_task

    d, by_task = _by_task("evogym_tasks_episodes.npz", "w")
    out = {}
    for name, ks in by_task.items():
        run = _full_episodes(d, ks, get_task(name))
        pos_err = rew_err = 0.0
        ended = same = 0
        for i, k in enumerate(ks):
            ref = d[f"w{k}_rewards"]
            rew_err = max(rew_err, float(np.abs(run["rewards"][i][:PARITY_STEPS] - ref[:PARITY_STEPS]).max()))
            steps = d[f"w{k}_steps"]
            ref_pos = d[f"w{k}_positions"].transpose(0, 2, 1)
            kept = steps[steps <= PARITY_STEPS]
            got = run["positions"][i][kept, :ref_pos.shape[1]]
            pos_err = max(pos_err, float(np.abs(got - ref_pos[:len(kept)]).max()))
            theirs = int(d[f"w{k}_done_at"])
            if theirs > 0:
                ended += 1
                same += int(run["done_at"][i]) == theirs
        out[name] = dict(positions=pos_err, rewards=rew_err, ended=ended, same_end=same)
    out.update(scene_parity())
    for name, f in large_scene_parity().items():
        if name in out:
            out[name] = {key: max(out[name][key], f[key]) for key in f}
        else:
            out[name] = f
    return out


def scene_parity() -> dict[str, dict]:
    """The same figures for the tasks with passive bodies, over EvoGym's recorded episodes
    (tests/test_scene_parity.py): every object's positions and the rewards up to env step 100."""
    from conftest import actions_by_cell
    from test_scene_parity import CHECKED_STEPS

    import voxtaichi
    from voxtaichi.tasks.suite import get_task, task_names

    d = np.load(ROOT / "tests" / "data" / "evogym_scenes_openloop.npz")
    out = {}
    for k in range(int(d["n"])):
        g = {key[len(f"s{k}_"):]: d[key] for key in d.files if key.startswith(f"s{k}_")}
        name = str(g["task"])
        if name not in task_names():
            continue
        task = get_task(name)
        if task.offsets is not None:          # Catcher-v0: the episode's recorded offsets
            dx, dy = (int(v) for v in g["offsets"])
            task = dataclasses.replace(task, passive=tuple(b.moved(dx, dy) for b in task.passive),
                                       offsets=None)
        actions = actions_by_cell(g["body"], g["actions"])[None]
        run = voxtaichi.rollout_open_loop(g["body"][None], actions, max_env_steps=100, task=task)
        ref = np.concatenate([g["pos_robot"], *(g[f"pos_{b.name}"] for b in task.passive)],
                             axis=2).transpose(0, 2, 1)
        got = run["positions"][0][list(CHECKED_STEPS), :ref.shape[1]]
        f = out.setdefault(name, dict(positions=0.0, rewards=0.0, ended=0, same_end=0))
        f["positions"] = max(f["positions"], float(np.abs(got - ref[1:]).max()))
        f["rewards"] = max(f["rewards"], float(np.abs(run["rewards"][0][:100] - g["rewards"][:100]).max()))
    return out


def large_scene_parity() -> dict[str, dict]:
    """The same figures over the large scenes' episodes (tests/test_large_scenes.py: soft
    terrain, Traverser's blocks, and 5x5 robots in every scene task): every object's points,
    the rewards of the task's own env up to env step 100."""
    from conftest import replay_in_env
    from test_large_scenes import _histories, episode_errors

    from voxtaichi.tasks.suite import get_task

    d = np.load(ROOT / "tests" / "data" / "evogym_large_scenes_openloop.npz")
    episodes = [{key[len(f"s{k}_"):]: d[key] for key in d.files if key.startswith(f"s{k}_")}
                for k in range(int(d["n"]))]
    out = {}
    for g, (scene, history) in zip(episodes, _histories(episodes)):
        task = get_task(str(g["task"]))
        f = out.setdefault(task.name, dict(positions=0.0, rewards=0.0, ended=0, same_end=0))
        f["positions"] = max(f["positions"], episode_errors(g, scene, history)[0])
        f["rewards"] = max(f["rewards"], replay_in_env(g["body"], task, g)[0])
    return out


def rows(figures: dict[str, dict]) -> list[str]:
    from voxtaichi.tasks.suite import get_task, task_names

    head = ("| task | picture | observation (3x3 / 5x5 width) | reward per env step | episode ends "
            "(besides -3 on an unstable step) | horizon | vs EvoGym to step 100 (3x3; scenes 3x3 "
            "and 5x5): positions, rewards | EvoGym's early ends matched |")
    lines = [head, "|" + "---|" * 8]
    for name in task_names():
        t = get_task(name)
        sensors = ", ".join(s.describe() for s in t.sensors)
        ends = "; ".join(e.describe() for e in t.endings) or "time limit only"
        f = figures[name]
        matched = f"{f['same_end']} of {f['ended']}" if f["ended"] else "none ended"
        lines.append(f"| {name} | ![{name}](tasks/{name}.png) | {sensors}: "
                     f"{t.observation_dim(16)} / {t.observation_dim(36)} | {t.reward.describe()} | "
                     f"{ends} | {t.horizon} | {f['positions']:.1e}, {f['rewards']:.1e} | {matched} |")
    return lines


def pictures() -> None:
    """One PNG per task: its world around the start cell, with a 5x5 robot (3x3 where a 5x5
    body does not fit the start)."""
    from voxtaichi.physics.constants import VOXEL_SIZE
    from voxtaichi.render import FrameConfig, Renderer, save_image
    from voxtaichi.scene import compile_for_task
    from voxtaichi.tasks.suite import get_task, task_names

    PICTURES.mkdir(parents=True, exist_ok=True)
    for name in task_names():
        task = get_task(name)
        body = PICTURE_BODY
        try:
            compile_for_task(body[None], task)
        except ValueError:
            body = SMALL_BODY
        compiled = compile_for_task(body[None], task)
        positions = compiled.positions[0, :compiled.n_points[0]]
        robot = positions[:compiled.robot_points[0]]          # the view follows the robot
        camera_y = max(0.1, float(robot[:, 1].min()) - 0.6)
        # tall enough for the objects above the robot (Catcher's package falls from 4 m)
        rows = int(np.clip((positions[:, 1].max() - camera_y) / VOXEL_SIZE + 3, 20, 50))
        renderer = Renderer(body, FrameConfig(width=360, height=10 * rows, voxel_px=10,
                                              ground_px=20), task)
        bounds = task.terrain.arrays().bounds
        centre = float(np.clip(robot[:, 0].mean(), bounds[0] + 18 * VOXEL_SIZE,
                               max(bounds[0] + 18 * VOXEL_SIZE, bounds[2] - 18 * VOXEL_SIZE)))
        frame = renderer.frame(positions, camera_x=centre, text=(name,), camera_y=camera_y)
        save_image(frame, PICTURES / f"{name}.png")


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--write", action="store_true", help="write docs/tasks.md's table and pictures")
    args = parser.parse_args()
    table = rows(parity())
    print("\n".join(table))
    if args.write:
        text = DOC.read_text()
        start, stop = text.index(BEGIN) + len(BEGIN), text.index(END)
        DOC.write_text(text[:start] + "\n" + "\n".join(table) + "\n" + text[stop:])
        pictures()
        print(f"wrote {DOC} and {PICTURES}/")


if __name__ == "__main__":
    main()
