"""Gymnasium wrappers that turn a `voxtaichi/<Task>` env into the paper's control problem.

The paper holds each action for 5 env steps (`ActionRepeat`), subtracts 0.05 per control step
(`ControlPenalty`), feeds its MLP the observation zero-padded to the grid's full point count
(`PaddedObservation`, 34 entries for 3x3) and outputs one action per grid cell, of which the
actuator cells are used (`CellActions`). `paper_env` stacks all four: the sum of its rewards
over an episode is the paper's fitness.
"""

from __future__ import annotations

import gymnasium
import numpy as np
from gymnasium import spaces

from voxtaichi.physics import constants as c
from voxtaichi.mlp import mlp_dims
from voxtaichi.tasks.base import ACTION_REPEAT, CONTROL_PENALTY, protocol
from voxtaichi.tasks.suite import get_task


class ActionRepeat(gymnasium.Wrapper, gymnasium.utils.RecordConstructorArgs):
    """Holds each action for `repeat` env steps (stopping early when the episode ends).

    The reward is the sum of the env steps' rewards; info is the last step's, plus
    `env_steps` (steps taken).
    """

    def __init__(self, env: gymnasium.Env, repeat: int = ACTION_REPEAT):
        if int(repeat) < 1:
            raise ValueError(f"repeat must be >= 1, got {repeat}")
        gymnasium.utils.RecordConstructorArgs.__init__(self, repeat=repeat)
        gymnasium.Wrapper.__init__(self, env)
        self.repeat = int(repeat)

    def step(self, action):
        total = 0.0
        for k in range(self.repeat):
            obs, reward, terminated, truncated, info = self.env.step(action)
            total += float(reward)
            if terminated or truncated:
                break
        return obs, total, terminated, truncated, dict(info, env_steps=k + 1)


class ControlPenalty(gymnasium.RewardWrapper, gymnasium.utils.RecordConstructorArgs):
    """Subtracts `penalty` from every step's reward (the paper: 0.05 per control step)."""

    def __init__(self, env: gymnasium.Env, penalty: float = CONTROL_PENALTY):
        gymnasium.utils.RecordConstructorArgs.__init__(self, penalty=penalty)
        gymnasium.RewardWrapper.__init__(self, env)
        self.penalty = float(penalty)

    def reward(self, reward):
        return float(reward) - self.penalty


class PaddedObservation(gymnasium.ObservationWrapper, gymnasium.utils.RecordConstructorArgs):
    """Zero-pads observations to `obs_dim` entries (default: the controller's input width for
    the body's grid on the env's task, `voxtaichi.mlp.mlp_dims`: 34 for 3x3 on Walker-v0)."""

    def __init__(self, env: gymnasium.Env, obs_dim: int | None = None):
        gymnasium.utils.RecordConstructorArgs.__init__(self, obs_dim=obs_dim)
        gymnasium.ObservationWrapper.__init__(self, env)
        width = env.observation_space.shape[0]
        if obs_dim is None:
            obs_dim = mlp_dims(env.unwrapped.body.shape, task=env.unwrapped.task).obs_dim
        if obs_dim < width:
            raise ValueError(f"obs_dim ({obs_dim}) is smaller than the observation ({width})")
        self.obs_dim = int(obs_dim)
        self.observation_space = spaces.Box(-np.inf, np.inf, (self.obs_dim,), np.float64)
        # the task's layout: the padding fills the point block, later sensors keep their place
        self._real = env.unwrapped.task.observation_mask(env.unwrapped.n_points, self.obs_dim)

    def observation(self, observation):
        out = np.zeros(self.obs_dim, dtype=np.float64)
        out[self._real] = observation
        return out


class CellActions(gymnasium.ActionWrapper, gymnasium.utils.RecordConstructorArgs):
    """Takes one action per grid cell (row-major, R * C entries) and passes the actuator
    cells' entries on, as the paper's MLP controller does."""

    def __init__(self, env: gymnasium.Env):
        gymnasium.utils.RecordConstructorArgs.__init__(self)
        gymnasium.ActionWrapper.__init__(self, env)
        body = env.unwrapped.body
        self.cells = np.asarray(env.unwrapped.actuator_cells, dtype=np.int64)
        self.action_space = spaces.Box(c.ACTION_LOW, c.ACTION_HIGH, (body.size,), np.float64)

    def action(self, action):
        action = np.asarray(action, dtype=np.float64)
        if action.shape != self.action_space.shape:
            raise ValueError(f"action must have shape {self.action_space.shape}, got "
                             f"{action.shape}")
        return action[self.cells]


def paper_env(body, task: str = "Walker-v0", max_episode_steps: int | None = None,
              action_repeat: int | None = None, control_penalty: float | None = None,
              **kwargs) -> gymnasium.Env:
    """The paper's problem on `task` (default Walker-v0): its `voxtaichi/<task>` env with a
    `max_episode_steps` time limit (default: the task's horizon), per-cell actions held for
    `action_repeat` env steps, `control_penalty` per control step (defaults: the task's, 5 and
    0.05), and observations padded to the grid's full width.

    Args:
        body: int [R, C] material grid or CLI text.
        **kwargs: passed to `gymnasium.make` (render_mode, precision, arch, ...).
    """
    import voxtaichi.gym

    task = get_task(task)
    env = gymnasium.make(voxtaichi.gym.env_id(task.name), body=body,
                         max_episode_steps=max_episode_steps or task.horizon, **kwargs)
    env = CellActions(env)
    repeat, penalty = protocol(task)
    env = ActionRepeat(env, action_repeat or repeat)
    env = ControlPenalty(env, penalty if control_penalty is None else control_penalty)
    return PaddedObservation(env)
