"""Shared fixtures: EvoGym reference recordings shipped in tests/data; hypothesis profiles."""

import os
from pathlib import Path

import numpy as np
import pytest
from hypothesis import settings

# property tests: a small fixed budget keeps the default suite fast; HYPOTHESIS_PROFILE=long
# draws many more examples
settings.register_profile("default", max_examples=15, deadline=None, derandomize=True)
settings.register_profile("long", max_examples=2000, deadline=None)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "default"))

DATA = Path(__file__).parent / "data"


@pytest.fixture(scope="session")
def openloop_ref():
    return np.load(DATA / "evogym_walker_openloop.npz")


@pytest.fixture(scope="session")
def closedloop_ref():
    return np.load(DATA / "evogym_walker_closedloop.npz")


def actions_by_cell(body, actuator_actions):
    """EvoGym's actions [n_ctrl, n_actuators] spread into row-major cell order [n_ctrl, R*C],
    as `voxtaichi.rollout_open_loop` takes them."""
    out = np.zeros((len(actuator_actions), body.size))
    out[:, np.flatnonzero(body.reshape(-1) >= 3)] = actuator_actions
    return out


SCENE_STEPS = (1, 10, 50, 100)    # the scene fixtures' positions and observations after these


def replay_in_env(body, task, episode: dict) -> tuple[float, np.ndarray, list[int]]:
    """A recorded EvoGym episode (``actions`` per control step of 5 env steps, ``rewards`` per
    env step) replayed through the task's Gymnasium env: the largest reward difference, the
    observations at reset and after SCENE_STEPS (as far as the episode goes), and the env
    steps at which the env said the episode terminated."""
    from voxtaichi.gym import WalkerEnv

    env = WalkerEnv(body, task=task)
    obs, _ = env.reset()
    observed, worst, ends = [obs], 0.0, []
    for t in range(len(episode["rewards"])):
        obs, reward, terminated, _, _ = env.step(episode["actions"][t // 5])
        worst = max(worst, abs(reward - float(episode["rewards"][t])))
        if t + 1 in SCENE_STEPS:
            observed.append(obs)
        if terminated:
            ends.append(t + 1)
    return worst, np.stack(observed), ends


def open_loop_against_evogym(recorded, prefix: str, ks, **rollout_options):
    """The recorded episodes ``{prefix}{k}`` (``_body``, ``_actions``, ``_steps``, ``_positions``
    [S, 2, P]) run as one batch here; per episode (positions here, EvoGym's), both [S, P, 2] at
    the recorded env steps."""
    import voxtaichi

    bodies = np.stack([recorded[f"{prefix}{k}_body"] for k in ks])
    actions = np.stack([actions_by_cell(b, recorded[f"{prefix}{k}_actions"]) for b, k in zip(bodies, ks)])
    out = voxtaichi.rollout_open_loop(bodies, actions, **rollout_options)
    pairs = []
    for i, k in enumerate(ks):
        ref = recorded[f"{prefix}{k}_positions"].transpose(0, 2, 1)
        pairs.append((out["positions"][i][recorded[f"{prefix}{k}_steps"], :ref.shape[1]], ref))
    return pairs
