"""Gymnasium adapters: EvoGym's Walker-v0 as `voxtaichi/Walker-v0`, and a batched vector env.

Importing this module registers ``voxtaichi/Walker-v0`` (or use the id
``"voxtaichi.gym:voxtaichi/Walker-v0"``, which imports it)::

    import gymnasium, voxtaichi.gym
    env = gymnasium.make("voxtaichi/Walker-v0", body="3,3,3/3,0,3/3,0,3")
    envs = gymnasium.make_vec("voxtaichi/Walker-v0", num_envs=64, body="3,3,3/3,0,3/3,0,3")

One `step` is one EvoGym env step (30 physics substeps) with Walker-v0's reward (centre of
mass x displacement, -3 on an unstable step, +1 on passing x = 9.9) and termination (unstable
or goal); `gymnasium.make` adds Walker-v0's 500-step time limit (truncation). The paper's
action repeat (5 env steps per control step) and per-control-step penalty (0.05) are separate
wrappers (`voxtaichi.wrappers`, `voxtaichi.wrappers.paper_env`).

Spaces follow EvoGym: observation Box(-inf, inf, (2 + 2 * n_points,), float64), the COM
velocity then point positions relative to the COM (all x, then all y); action Box(0.6, 1.6,
(n_actuators,), float64), actuators in row-major cell order.

Both envs take `task=` (a `voxtaichi.tasks.Task`, Walker-v0 by default): its terrain, its
observation, its reward and termination, and its step info (Walker: `reached_goal`).
"""

from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from voxtaichi.morphology import check_connections, parse_body, validate_body
from voxtaichi.physics import constants as c
from voxtaichi.tasks import Episodes, Task
from voxtaichi.tasks.arrays import reported
from voxtaichi.tasks.suite import get_task, task_names
from voxtaichi.tasks.walker import WALKER

ENV_ID = "voxtaichi/Walker-v0"     # the default task's id; every task has one (`env_id`)
RENDER_FPS = 50


def as_body(body) -> np.ndarray:
    """A validated int8 [R, C] body from CLI text ("3,3,3/3,0,3/3,0,3") or an array.

    Raises:
        InvalidBodyError: the body is malformed or breaks a viability rule.
    """
    if body is None:
        raise TypeError("a body is required, e.g. body='3,3,3/3,0,3/3,0,3'")
    return parse_body(body) if isinstance(body, str) else validate_body(body)


class _TaskBatch:
    """Episodes of a task for a batch of robots in one Simulator (shared by both envs).

    Holds the simulator (on the task's terrain), its initial state and the episodes' tally
    (`voxtaichi.tasks.Episodes`, as `voxtaichi.rollout.run_episodes` keeps it), so `step`
    returns the task's reward and termination exactly as the evaluators compute them.
    """

    def __init__(self, bodies: list[np.ndarray], precision: str, arch: str, task: Task):
        from voxtaichi.bodies import batch_capacity, grid_capacity
        from voxtaichi.physics.simulator import Simulator
        from voxtaichi.scene import compile_for_task

        task = self.task = get_task(task)
        self.bodies, self.seeds = bodies, np.zeros(len(bodies), np.int64)
        self.compiled = compile_for_task(bodies, task)
        self.grid = self.compiled.grid
        dims = batch_capacity(self.compiled)
        self.sim = Simulator(len(bodies), *dims, precision=precision, arch=arch,
                             max_steps_per_call=1, max_actions=dims[2], terrain=task.terrain)
        self.sim.load(self.compiled)
        self.n_points = self.compiled.robot_points      # the robot's (a scene's come first)
        self.n_actuators = self.compiled.n_actuators
        self.max_actuators = int(self.n_actuators.max())
        padding = max(grid_capacity(self.grid)[0], int(self.n_points.max()))
        self.obs_dim = task.observation_dim(padding)   # the grid's padding: 34 for 3x3
        self._initial = self.sim.get_state()
        self._start = self.sim.stored()[0].copy()
        self.episodes = Episodes(task, self._start.copy(), self.n_points)

    def reset(self, mask: np.ndarray | None = None, seeds=None):
        """Restore every robot (mask None) or those where `mask` is true to the start; `seeds`
        int [N] are the new episodes' seeds (the task's random elements)."""
        if getattr(self.task, "offsets", None) is not None and seeds is not None:
            self._place_worlds(np.ones(len(self.bodies), bool) if mask is None else mask, seeds)
        if mask is None:
            self.sim.reset()
            self.episodes = Episodes(self.task, self._start.copy(), self.n_points, seeds)
            return
        mask = np.asarray(mask, dtype=bool)
        if not mask.any():
            return
        state = self.sim.get_state()
        for name, value in state.items():
            value[:len(mask)][mask] = self._initial[name][:len(mask)][mask]
        self.sim.set_state(state)
        self.episodes.restart(mask, self._start, seeds)

    def _place_worlds(self, mask: np.ndarray, seeds) -> None:
        """Where the task places its passive bodies per episode (Catcher's): the scenes of the
        robots in `mask` rebuilt for their new episodes' seeds and loaded, the others' state
        kept."""
        self.seeds = np.where(mask, np.asarray(seeds, np.int64), self.seeds)
        from voxtaichi.scene import compile_for_task

        kept = self.sim.get_state()
        self.compiled = compile_for_task(self.bodies, self.task, seeds=self.seeds)
        self.sim.load(self.compiled)
        self._initial = self.sim.get_state()
        self._start = self.sim.stored()[0].copy()
        restored = {name: value.copy() for name, value in self._initial.items()}
        for name, value in restored.items():
            value[:len(mask)][~mask] = kept[name][:len(mask)][~mask]
        self.sim.set_state(restored)

    def observe(self, obs_dim: int | None = None) -> np.ndarray:
        """The task's observations float64 [N, obs_dim] (default width: the grid's padding)."""
        pos, vel = self.sim.stored()
        return self.episodes.observation(vel, obs_dim or self.obs_dim, positions=pos)

    def positions(self) -> np.ndarray:
        """Reported point positions float [N, P, 2] (rows past a robot's points: padding)."""
        return reported(self.sim.stored()[0])

    def step(self, actions: np.ndarray):
        """One env step of every robot; actions float [N, <= max_actuators].

        Returns:
            (reward float [N], terminated bool [N], info dict of NumPy [N] arrays: `unstable`,
            then the task's step info).
        """
        from voxtaichi.physics.simulator import UNSTABLE

        self.sim.set_actions(actions)
        after = self.sim.step(1)[:, 0]
        unstable = self.sim.status_and_time()[0] == UNSTABLE
        reward, _, terminated = self.episodes.step(after, ~unstable)
        return reward, terminated, dict(unstable=unstable, **self.episodes.info)


def _check_actions(actions, shape: tuple[int, ...]) -> np.ndarray:
    actions = np.asarray(actions, dtype=np.float64)
    if actions.shape != shape:
        raise ValueError(f"action must have shape {shape}, got {actions.shape}")
    if not np.isfinite(actions).all():
        raise ValueError("actions must be finite")
    return actions


class WalkerEnv(gymnasium.Env):
    """EvoGym's Walker-v0 (or another task) for one robot (one env step per `step`).

    Args:
        body: int [R, C] material grid or CLI text such as "3,3,3/3,0,3/3,0,3".
        render_mode: None or "rgb_array".
        precision: "f64" (default, EvoGym parity) or "f32".
        arch: Taichi arch ("cpu", "cuda", ...).
        frame_config: `voxtaichi.render.FrameConfig` of rendered frames.
        task: the task (`voxtaichi.tasks.Task`), default Walker-v0.
        connections: EvoGym's argument, a (2, k) array of connected voxel pairs; None, or one
            that connects every 4-adjacent pair (EvoGym's default), is what is simulated.

    Raises:
        InvalidBodyError: invalid body or connections; ValueError: unknown render mode.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": RENDER_FPS}

    def __init__(self, body=None, render_mode: str | None = None, precision: str = "f64",
                 arch: str = "cpu", frame_config=None, task: Task | str = WALKER, connections=None):
        task = get_task(task)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or one of "
                             f"{self.metadata['render_modes']}, got {render_mode!r}")
        self.body = as_body(body)
        check_connections(self.body, connections)     # EvoGym's argument: full connectivity only
        self.render_mode = render_mode
        self._frame_config = frame_config
        self._batch = _TaskBatch([self.body], precision, arch, task)
        self.task = self._batch.task                     # the task's definition (`EvoGymTask`)
        self.n_points = int(self._batch.n_points[0])
        self.n_actuators = int(self._batch.n_actuators[0])
        cells = self._batch.compiled.actuator_cells[0]
        self.actuator_cells = cells[cells >= 0].copy()   # row-major cell of each action entry
        self.observation_space = spaces.Box(-np.inf, np.inf,
                                            (task.observation_dim(self.n_points),), np.float64)
        self.action_space = spaces.Box(c.ACTION_LOW, c.ACTION_HIGH, (self.n_actuators,),
                                       np.float64)
        self._renderer = None
        self._t, self._return = 0, 0.0

    def _obs(self) -> np.ndarray:
        return self._batch.observe(self.observation_space.shape[0])[0]

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Start a new episode. The robot always starts alike; the task's random elements
        (BidirectionalWalker's goals) come from an episode seed drawn from the env's generator,
        which `seed` seeds, as Gymnasium's convention has it."""
        super().reset(seed=seed)
        self._batch.reset(seeds=self.np_random.integers(2 ** 31, size=1))
        self._t, self._return = 0, 0.0
        return self._obs(), {}

    def step(self, action):
        """One env step; returns (obs, reward, terminated, truncated=False, info) with info
        keys `unstable` (bool) and the task's (Walker: `reached_goal`, bool)."""
        action = _check_actions(action, self.action_space.shape)
        reward, terminated, info = self._batch.step(action[None])
        self._t += 1
        self._return += float(reward[0])
        info = {key: value[0].item() for key, value in info.items()}
        return self._obs(), float(reward[0]), bool(terminated[0]), False, info

    def positions(self) -> np.ndarray:
        """The robot's reported point positions float64 [n_points, 2], simulation units."""
        return self._batch.positions()[0, :self.n_points].astype(np.float64)

    def render(self):
        """The current frame, uint8 [H, W, 3] (render_mode "rgb_array"), else None."""
        if self.render_mode != "rgb_array":
            return None
        from voxtaichi.render import FrameConfig, Renderer
        if self._renderer is None:
            self._renderer = Renderer(self.body, self._frame_config or FrameConfig())
        return self._renderer.frame(self.positions(), text=(
            f"step {self._t}   return {self._return:+.3f}",))

    def close(self):
        self._renderer = None


class WalkerVectorEnv(VectorEnv):
    """Many Walker-v0 robots, possibly of different bodies, stepped in one simulator batch.

    Sub-environments share spaces, so observations are zero-padded to the grid's full point
    count (34 entries for 3x3 grids: the paper's observation) and actions to the largest
    actuator count; `info["action_mask"]` bool [num_envs, max_actuators] marks each robot's
    real action entries (padding entries are ignored). Each robot's observation, reward and
    termination equal those of its own `WalkerEnv` (padded); episodes are truncated after
    `max_episode_steps` env steps. Autoreset follows Gymnasium 1.x (`autoreset_mode`:
    NEXT_STEP, the default, or SAME_STEP with `final_obs`/`final_info` in info).

    Args:
        bodies: sequence of bodies (arrays or CLI text); or give `body` and `num_envs`.
        num_envs: number of robots (with `body`; with `bodies` it must equal their number).
        body: one body for every robot.
        max_episode_steps: time limit in env steps (default "horizon": the task's, Walker-v0's
            500; None: none).
        render_mode: None or "rgb_array" (`render` returns one frame per robot).
        autoreset_mode: an `AutoresetMode` or its value ("NextStep", "SameStep").
        precision, arch: simulator settings.
        task: the task (`voxtaichi.tasks.Task`) or its name, default Walker-v0.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": RENDER_FPS,
                "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(self, bodies=None, num_envs: int | None = None, body=None,
                 max_episode_steps: int | str | None = "horizon",
                 render_mode: str | None = None,
                 autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
                 precision: str = "f64", arch: str = "cpu", frame_config=None,
                 task: Task | str = WALKER):
        task = get_task(task)
        if max_episode_steps == "horizon":
            max_episode_steps = task.horizon
        if (bodies is None) == (body is None):
            raise TypeError("give either bodies (one per robot) or body (with num_envs)")
        if bodies is None:
            bodies = [body] * (1 if num_envs is None else int(num_envs))
        else:
            bodies = list(bodies)
            if num_envs is not None and int(num_envs) != len(bodies):
                raise ValueError(f"num_envs ({num_envs}) must equal the number of bodies "
                                 f"({len(bodies)})")
        if not bodies:
            raise ValueError("no bodies given")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        mode = AutoresetMode(autoreset_mode)
        if mode not in (AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP):
            raise ValueError(f"autoreset_mode must be NEXT_STEP or SAME_STEP, got {mode}")
        if max_episode_steps is not None and max_episode_steps < 1:
            raise ValueError(f"max_episode_steps must be >= 1, got {max_episode_steps}")
        self.bodies = [as_body(b) for b in bodies]
        self.metadata = dict(self.metadata, autoreset_mode=mode)
        self.autoreset_mode = mode
        self.render_mode = render_mode
        self.max_episode_steps = max_episode_steps
        self._frame_config = frame_config
        self._batch = _TaskBatch(self.bodies, precision, arch, task)
        self.num_envs = len(self.bodies)
        self.n_points = self._batch.n_points.astype(np.int64)
        self.n_actuators = self._batch.n_actuators.astype(np.int64)
        width = self._batch.max_actuators
        self.action_mask = np.arange(width)[None, :] < self.n_actuators[:, None]
        self.single_observation_space = spaces.Box(-np.inf, np.inf, (self._batch.obs_dim,),
                                                   np.float64)
        self.single_action_space = spaces.Box(c.ACTION_LOW, c.ACTION_HIGH, (width,), np.float64)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self._elapsed = np.zeros(self.num_envs, dtype=np.int64)
        self._autoreset = np.zeros(self.num_envs, dtype=bool)
        self._renderers = None

    def _info(self) -> dict[str, Any]:
        return {"action_mask": self.action_mask.copy(),
                "_action_mask": np.ones(self.num_envs, dtype=bool)}

    def _episode_seeds(self) -> np.ndarray:
        """Seeds of new episodes (the task's random elements), from the env's generator."""
        return self.np_random.integers(2 ** 31, size=self.num_envs)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Reset every robot (options={"reset_mask": bool [num_envs]} resets only those)."""
        super().reset(seed=seed)
        mask = None if options is None else options.get("reset_mask")
        if mask is not None:
            mask = np.asarray(mask, dtype=bool)
            if mask.shape != (self.num_envs,):
                raise ValueError(f"reset_mask must have shape ({self.num_envs},)")
            self._batch.reset(mask, self._episode_seeds())
        else:
            mask = np.ones(self.num_envs, dtype=bool)
            self._batch.reset(seeds=self._episode_seeds())
        self._elapsed[mask] = 0
        self._autoreset[mask] = False
        return self._batch.observe(), self._info()

    def step(self, actions):
        """One env step of every robot (robots due for an autoreset are reset instead).

        Args:
            actions: float [num_envs, max_actuators]; entries where `action_mask` is false
                are ignored.

        Returns:
            (obs float64 [num_envs, obs_dim], rewards float64 [num_envs], terminations bool,
            truncations bool, info dict of arrays with `_key` masks: action_mask, unstable,
            the task's (Walker: reached_goal), and in SAME_STEP mode final_obs / final_info).
        """
        actions = _check_actions(actions, self.action_space.shape)
        reward, terminated, step_info = self._batch.step(actions)
        resetting = self._autoreset.copy()
        self._elapsed += 1
        if self.max_episode_steps is None:
            truncated = np.zeros(self.num_envs, dtype=bool)
        else:
            truncated = self._elapsed >= self.max_episode_steps
        if resetting.any():                       # NEXT_STEP: these return the reset obs
            self._batch.reset(resetting, self._episode_seeds())
            self._elapsed[resetting] = 0
            reward[resetting] = 0.0
            for flags in (terminated, truncated, *step_info.values()):
                flags[resetting] = False
        obs = self._batch.observe()
        done = terminated | truncated
        info = self._info()
        for key, value in step_info.items():
            info[key], info["_" + key] = value.copy(), ~resetting
        if self.autoreset_mode == AutoresetMode.SAME_STEP:
            if done.any():
                final_obs = np.full(self.num_envs, None, dtype=object)
                for i in np.flatnonzero(done):
                    final_obs[i] = obs[i].copy()
                info["final_obs"], info["_final_obs"] = final_obs, done.copy()
                final_info = {}
                for key, value in step_info.items():
                    final_info[key], final_info["_" + key] = value.copy(), done.copy()
                info["final_info"] = final_info
                info["_final_info"] = done.copy()
                self._batch.reset(done, self._episode_seeds())
                self._elapsed[done] = 0
                obs = self._batch.observe()
        else:
            self._autoreset = done
        return obs, reward.astype(np.float64), terminated, truncated, info

    def render(self):
        """One frame per robot (render_mode "rgb_array"), else None."""
        if self.render_mode != "rgb_array":
            return None
        from voxtaichi.render import FrameConfig, Renderer
        if self._renderers is None:
            self._renderers = [Renderer(b, self._frame_config or FrameConfig())
                               for b in self.bodies]
        pos = self._batch.positions()
        return tuple(r.frame(pos[i], text=(f"robot {i}   step {self._elapsed[i]}",))
                     for i, r in enumerate(self._renderers))

    def close_extras(self, **kwargs):
        self._renderers = None


def env_id(task: str) -> str:
    """The Gymnasium id of a task, e.g. "voxtaichi/UpStepper-v0"."""
    return f"voxtaichi/{task}"


def register() -> None:
    """Register `voxtaichi/<Task>` with Gymnasium for every task of the suite, with its time
    limit (done on import; safe to repeat)."""
    for name in task_names():
        if env_id(name) not in gymnasium.registry:
            gymnasium.register(env_id(name), entry_point="voxtaichi.gym:WalkerEnv",
                               vector_entry_point="voxtaichi.gym:WalkerVectorEnv",
                               max_episode_steps=get_task(name).horizon, kwargs={"task": name})


register()
