"""EvoGym 2.0.0's own episodes of its 19 fixed-world tasks, against the task suite
(`voxtaichi.tasks.suite`): rewards per env step, terminations, observations, horizons.

tests/data/evogym_tasks_episodes.npz: per task 6 random viable 3x3 bodies with random actions in
[0.6, 1.6] (20 control steps of 5 env steps, cycled), run by EvoGym to its task's end (at most
its horizon); tests/data/evogym_tasks_large_bodies.npz: 3 bodies of each of 4x4, 5x5, 3x5, 5x3 and
7x7 from EvoGym's `sample_robot` on UpStepper-v0 and Jumper-v0, 100 env steps. Both recorded with
EvoGym built by the reference's build_evogym.sh (tests/data/evogym_worlds/README.md says how).
"""

import dataclasses

import numpy as np
import pytest

import voxtaichi
from conftest import DATA, actions_by_cell
from voxtaichi.gym import WalkerEnv
from voxtaichi.tasks import rules
from voxtaichi.tasks.suite import get_task, task_names
from voxtaichi.worlds import fixed_world_tasks

FIXED = fixed_world_tasks()

TOLERANCE = 1e-9         # Walker-v0's standard, up to env step 100
OBS_TOLERANCE = 1e-8     # observations hold velocities, which amplify round-off tenfold
PARITY_STEPS = 100


def _by_task(path, prefix):
    d = np.load(DATA / path)
    by_task = {}
    for k in range(int(d["n"])):
        by_task.setdefault(str(d[f"{prefix}{k}_task"]), []).append(k)
    return d, by_task


@pytest.fixture(scope="module")
def small():
    return _by_task("evogym_tasks_episodes.npz", "w")


@pytest.fixture(scope="module")
def large():
    return _by_task("evogym_tasks_large_bodies.npz", "b")


def _replayed(task, d, key):
    """The task, replaying EvoGym's goals where it drew them at random."""
    goals = d[f"{key}_goals"]
    if len(goals):
        return dataclasses.replace(task, reward=rules.Goals(fixed=tuple(int(g) for g in goals)))
    return task


def _episodes(d, prefix, ks, task, steps):
    bodies = np.stack([d[f"{prefix}{k}_body"] for k in ks])
    n_ctrl = -(-steps // 5)
    actions = np.stack([actions_by_cell(b, d[f"{prefix}{k}_actions"]) for b, k in zip(bodies, ks)])
    actions = actions[:, np.arange(n_ctrl) % actions.shape[1]]
    return voxtaichi.rollout_open_loop(bodies, actions, max_env_steps=steps, task=task)


def test_every_task_is_recorded_with_its_horizon(small):
    d, by_task = small
    assert set(by_task) == set(FIXED) and len(FIXED) == 19
    for name, ks in by_task.items():
        assert len(ks) == 6
        assert get_task(name).horizon == int(d[f"w{ks[0]}_horizon"]), name


def _full_episodes(d, ks, task):
    """EvoGym's recorded episodes ks of one task, run here to the task's horizon (one batch;
    one at a time where the task replays EvoGym's random goals)."""
    if len(d[f"w{ks[0]}_goals"]):
        outs = [_episodes(d, "w", [k], _replayed(task, d, f"w{k}"), task.horizon) for k in ks]
        return {key: np.concatenate([o[key] for o in outs]) for key in ("rewards", "done_at", "positions")}
    return _episodes(d, "w", ks, task, task.horizon)


@pytest.fixture(scope="module")
def replayed(small):
    d, by_task = small
    return {name: _full_episodes(d, ks, get_task(name)) for name, ks in by_task.items()}


@pytest.mark.parametrize("name", sorted(FIXED))
def test_rewards_and_positions_follow_evogym(small, replayed, name):
    d, by_task = small
    out = replayed[name]
    for i, k in enumerate(by_task[name]):
        ref = d[f"w{k}_rewards"]
        assert np.abs(out["rewards"][i][:PARITY_STEPS] - ref[:PARITY_STEPS]).max() <= TOLERANCE, k
        steps = d[f"w{k}_steps"]
        ref_pos = d[f"w{k}_positions"].transpose(0, 2, 1)
        pos = out["positions"][i][steps[steps <= PARITY_STEPS], :ref_pos.shape[1]]
        assert np.array_equal(pos[0], ref_pos[0]), "the start, to the bit"
        assert np.abs(pos - ref_pos[:len(pos)]).max() <= TOLERANCE


def test_episodes_end_when_evogym_ends_them_until_chaos_sets_in(small, replayed):
    """An episode that EvoGym or this simulator ends (turned over, fell, reached the goal) ends
    at the same env step wherever the two reward sequences still agree to 1e-6 up to then
    (rounding differences grow over hundreds of steps, as in any chaotic system)."""
    d, by_task = small
    ended = agreeing = 0
    for name, ks in by_task.items():
        out = replayed[name]
        for i, k in enumerate(ks):
            ours, theirs = int(out["done_at"][i]), int(d[f"w{k}_done_at"])
            if ours < 0 and theirs < 0:
                continue
            ended += 1
            ref = d[f"w{k}_rewards"]
            until = min(t for t in (ours, theirs, len(ref) + 1) if t > 0) - 1
            if np.abs(out["rewards"][i][:until] - ref[:until]).max() <= 1e-6:
                agreeing += 1
                assert ours == theirs, (name, k, ours, theirs)
    assert ended >= 16 and agreeing >= 9, (ended, agreeing)


def _on_sensor_edge(task, env) -> np.ndarray:
    """bool [obs_dim]: terrain-sensor entries whose column edge lies within 1e-9 of a sensed
    terrain point: there the observation jumps by design, and round-off decides the side."""
    edge = np.zeros(env.observation_space.shape[0], bool)
    x = env._batch.sim.stored()[0][0, :env.n_points] / 0.1
    com_x = x.mean(0)[0]
    offset = 0
    for sensor in task.sensors:
        width = sensor.width(env.n_points)
        if isinstance(sensor, rules.Elevations):
            for c, i in enumerate(range(-sensor.sight, sensor.sight + 1)):
                for side in (i - 0.5, i + 0.5):
                    if np.abs(sensor.points[:, 0] - (com_x + side)).min() < 1e-9:
                        edge[offset + c] = True
        offset += width
    return edge


@pytest.mark.parametrize("name", sorted(FIXED))
def test_observations_follow_evogym(small, name):
    d, by_task = small
    task = get_task(name)
    on_edge = compared = 0
    for k in by_task[name]:
        env = WalkerEnv(d[f"w{k}_body"], task=_replayed(task, d, f"w{k}"))
        obs, _ = env.reset()
        steps, ref = list(d[f"w{k}_steps"]), d[f"w{k}_obs"]
        assert obs.shape == ref[0].shape, "EvoGym's observation width"
        assert np.abs(obs - ref[0]).max() <= OBS_TOLERANCE
        actions = d[f"w{k}_actions"]
        for t in range(PARITY_STEPS):
            obs, *_ = env.step(actions[(t // 5) % len(actions)])
            if t + 1 in steps:
                keep = ~_on_sensor_edge(task, env)
                on_edge += int((~keep).sum())
                compared += int(keep.sum())
                assert np.abs(obs - ref[steps.index(t + 1)])[keep].max() <= OBS_TOLERANCE, (k, t + 1)
    # a symmetric body stands with its centre exactly on column edges; the rest is compared
    assert compared > 4 * on_edge, (compared, on_edge)


@pytest.mark.parametrize("name", ["UpStepper-v0", "Jumper-v0"])
def test_larger_bodies_follow_evogym_on_terrain_tasks(large, name):
    d, by_task = large
    ks = by_task[name]
    shapes = {d[f"b{k}_body"].shape for k in ks}
    assert shapes == {(4, 4), (5, 5), (3, 5), (5, 3), (7, 7)}
    task = get_task(name)
    for k in ks:
        out = _episodes(d, "b", [k], task, PARITY_STEPS)
        ref = d[f"b{k}_rewards"]
        n = len(ref)
        assert np.abs(out["rewards"][0][:n] - ref).max() <= TOLERANCE, k
        assert int(out["done_at"][0]) == int(d[f"b{k}_done_at"])
        steps = d[f"b{k}_steps"]
        ref_pos = d[f"b{k}_positions"].transpose(0, 2, 1)
        got = out["positions"][0][steps, :ref_pos.shape[1]]
        assert np.abs(got - ref_pos).max() <= TOLERANCE, k


def test_the_docs_table_states_the_definitions():
    """docs/tasks.md's table (benchmarks/task_table.py) matches the tasks as defined."""
    doc = (DATA.parents[1] / "docs" / "tasks.md").read_text()
    rows = {line.split("|")[1].strip(): line.split("|") for line in doc.splitlines()
            if line.startswith("| ") and "![" in line}
    assert set(rows) == set(task_names())
    for name, cells in rows.items():
        task = get_task(name)
        assert cells[3].strip().endswith(f"{task.observation_dim(16)} / {task.observation_dim(36)}")
        assert cells[4].strip() == task.reward.describe()
        assert int(cells[6]) == task.horizon
        assert (DATA.parents[1] / "docs" / "tasks" / f"{name}.png").is_file()
