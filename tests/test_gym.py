"""Gymnasium adapters: the Walker-v0 env, its vector env and the paper's wrappers."""

import warnings

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from gymnasium.vector import AutoresetMode

import voxtaichi
import voxtaichi.gym
from voxtaichi.gym import WalkerEnv, WalkerVectorEnv
from voxtaichi.mlp import mlp_forward
from voxtaichi.morphology import InvalidBodyError, bodies_from_ids, enumerate_viable
from voxtaichi.wrappers import ActionRepeat, ControlPenalty, PaddedObservation, paper_env

REFERENCE = "3,3,3/3,0,3/3,0,3"


def _random_batch(n, seed=0, n_ctrl=20):
    """As tests/test_simulator.py: with seed=2, robot 1 ([[1,2,4],[4,0,0],[4,4,4]]) goes
    unstable at env step 34."""
    rng = np.random.default_rng(seed)
    bodies = bodies_from_ids(rng.choice(enumerate_viable((3, 3)), n), (3, 3))
    actions = np.where(rng.random((n, n_ctrl, 9)) < 0.5, 0.6, 1.6)
    return bodies, actions


def _check_env_quietly(env):
    with warnings.catch_warnings():
        # EvoGym's spaces: unbounded observations and an action box of [0.6, 1.6]
        warnings.filterwarnings("ignore", message=".*(infinity|symmetric and normalized).*")
        warnings.filterwarnings("ignore", message=".*different from the unwrapped.*")
        check_env(env)


def test_env_checker_passes():
    env = gymnasium.make(voxtaichi.gym.ENV_ID, body=REFERENCE, render_mode="rgb_array")
    _check_env_quietly(env.unwrapped)
    _check_env_quietly(paper_env(REFERENCE))
    env.close()


def test_spaces_follow_evogym_walker():
    env = gymnasium.make(voxtaichi.gym.ENV_ID, body=REFERENCE)
    assert env.spec.max_episode_steps == 500
    assert env.observation_space.shape == (2 + 2 * 16,)        # 16 points, 7 actuators
    assert env.observation_space.dtype == np.float64
    assert env.action_space.shape == (7,) and env.action_space.dtype == np.float64
    np.testing.assert_array_equal(env.action_space.low, 0.6)
    np.testing.assert_array_equal(env.action_space.high, 1.6)
    np.testing.assert_array_equal(env.unwrapped.actuator_cells, [0, 1, 2, 3, 5, 6, 8])
    small = "0,0,0/3,3,3/4,0,4"                                # 12 points, 5 actuators
    env = gymnasium.make(voxtaichi.gym.ENV_ID, body=small)
    assert env.observation_space.shape == (26,) and env.action_space.shape == (5,)
    obs, info = env.reset(seed=0)
    assert obs.shape == (26,) and np.all(obs[:2] == 0)           # at rest
    np.testing.assert_allclose(obs[2:14].mean(), 0, atol=1e-12)  # x relative to the COM
    paper = paper_env(small)
    assert paper.observation_space.shape == (34,) and paper.action_space.shape == (9,)
    padded, _ = paper.reset()
    np.testing.assert_array_equal(padded[:26], obs)
    np.testing.assert_array_equal(padded[26:], 0)


def test_rollout_equals_rollout_open_loop_bit_for_bit():
    bodies, actions = _random_batch(4, seed=2)
    ref = voxtaichi.rollout_open_loop(bodies, actions)
    assert ref["done_at"].tolist() == [-1, 34, -1, -1]
    for i in range(4):
        env = gymnasium.make(voxtaichi.gym.ENV_ID, body=bodies[i], max_episode_steps=100)
        env.reset(seed=i)
        cells = env.unwrapped.actuator_cells
        n_pts = env.unwrapped.n_points
        rewards, positions = [], [env.unwrapped.positions()]
        for t in range(100):
            _, reward, terminated, truncated, info = env.step(actions[i, t // 5, cells])
            rewards.append(reward)
            positions.append(env.unwrapped.positions())
            if terminated or truncated:
                break
        n = len(rewards)
        assert n == ref["env_steps"][i]
        np.testing.assert_array_equal(rewards, ref["rewards"][i, :n])
        np.testing.assert_array_equal(np.stack(positions), ref["positions"][i, :n + 1, :n_pts])
        if i == 1:
            assert terminated and not truncated and info["unstable"] and rewards[-1] < -2.5
        else:
            assert truncated and not terminated


def test_reset_restores_the_initial_state():
    env = WalkerEnv(REFERENCE)
    first, _ = env.reset(seed=3)
    for _ in range(15):
        obs, *_ = env.step(env.action_space.high)
    assert not np.array_equal(obs, first)
    again, _ = env.reset()
    np.testing.assert_array_equal(again, first)


def test_vector_env_equals_per_robot_envs():
    """Different bodies in one batch, with truncation, an unstable robot and autoreset."""
    bodies, actions = _random_batch(4, seed=2)
    bodies = list(bodies) + [np.array([[0, 0, 0], [3, 3, 3], [4, 0, 4]])]
    actions = np.concatenate([actions, actions[:1]])
    venv = WalkerVectorEnv(bodies, max_episode_steps=40)
    assert venv.single_observation_space.shape == (34,)
    width = venv.single_action_space.shape[0]
    assert width == max(int(np.isin(b, (3, 4)).sum()) for b in bodies)
    envs = [gymnasium.make(voxtaichi.gym.ENV_ID, body=b, max_episode_steps=40) for b in bodies]
    obs, info = venv.reset(seed=0)
    np.testing.assert_array_equal(info["action_mask"].sum(axis=1),
                                  [e.action_space.shape[0] for e in envs])
    single = [e.reset(seed=0)[0] for e in envs]
    for i in range(5):
        np.testing.assert_array_equal(obs[i, :len(single[i])], single[i])
    autoreset = np.zeros(5, bool)
    seen_unstable = seen_truncated = False
    for t in range(90):
        act = np.zeros((5, width))
        for i, e in enumerate(envs):
            cells = e.unwrapped.actuator_cells
            act[i, :len(cells)] = actions[i, (t // 5) % 20, cells]
        act[~info["action_mask"]] = 7.0                 # padding entries must be ignored
        obs, rew, term, trunc, info = venv.step(act)
        for i, e in enumerate(envs):
            if autoreset[i]:
                o, r, te, tr = *e.reset()[:1], 0.0, False, False
            else:
                o, r, te, tr, _ = e.step(act[i, :e.action_space.shape[0]])
            autoreset[i] = te or tr
            assert (r, te, tr) == (rew[i], term[i], trunc[i]), (t, i)
            np.testing.assert_array_equal(obs[i, :len(o)], o)
            np.testing.assert_array_equal(obs[i, len(o):], 0)
        seen_unstable |= bool(info["unstable"][1])
        seen_truncated |= bool(trunc.any())
    assert seen_unstable and seen_truncated


def test_vector_env_same_step_autoreset():
    bodies, actions = _random_batch(4, seed=2)
    venv = WalkerVectorEnv(bodies[:2], max_episode_steps=50, autoreset_mode="SameStep")
    assert venv.metadata["autoreset_mode"] == AutoresetMode.SAME_STEP
    env = WalkerEnv(bodies[1])
    start, info = venv.reset()
    env.reset()
    cells = env.actuator_cells
    for t in range(34):
        act = np.zeros((2, venv.single_action_space.shape[0]))
        act[:, :len(cells)] = actions[1, t // 5, cells]
        obs, rew, term, trunc, info = venv.step(act)
        o, r, te, _, _ = env.step(act[1, :len(cells)])
    assert te and term[1] and not term[0] and rew[1] == r
    assert info["_final_obs"].tolist() == [False, True]
    np.testing.assert_array_equal(info["final_obs"][1][:len(o)], o)
    np.testing.assert_array_equal(obs[1], start[1])              # already reset


def test_make_vec_uses_the_batched_env():
    envs = gymnasium.make_vec(voxtaichi.gym.ENV_ID, num_envs=3, body=REFERENCE)
    assert isinstance(envs, WalkerVectorEnv) and envs.max_episode_steps == 500
    assert envs.observation_space.shape == (3, 34) and envs.action_space.shape == (3, 7)
    obs, _ = envs.reset(seed=0)
    obs2, *_ = envs.step(np.full((3, 7), 1.2))
    assert np.array_equal(obs2[0], obs2[2]) and not np.array_equal(obs2[0], obs[0])


@pytest.mark.parametrize("task", ["Walker-v0", "UpStepper-v0"])
def test_paper_wrappers_reproduce_evaluate_mlp(task):
    """On any task: the wrappers take the task's action repeat, penalty and input width."""
    bodies, _ = _random_batch(4, seed=2)
    bodies = bodies[:2]
    n_params = voxtaichi.mlp.mlp_dims((3, 3), task=task).n_params
    weights = np.random.default_rng(0).normal(0, 0.5, (2, n_params))
    ref = voxtaichi.evaluate_mlp(bodies, weights, max_env_steps=100, task=task)
    for i in range(2):
        env = paper_env(bodies[i], task=task, max_episode_steps=100)
        assert env.observation_space.shape == (voxtaichi.mlp.mlp_dims((3, 3), task=task).obs_dim,)
        obs, _ = env.reset()
        fitness, env_steps = 0.0, 0
        while True:
            action = 0.6 + mlp_forward(weights[i:i + 1], obs[None], (3, 3), task=task)[0]
            obs, reward, terminated, truncated, info = env.step(action)
            fitness += reward
            env_steps += info["env_steps"]
            if terminated or truncated:
                break
        assert env_steps == ref["env_steps"][i]
        assert fitness == pytest.approx(ref["fitness"][i], abs=1e-12)


def test_action_repeat_and_penalty_wrappers():
    base = gymnasium.make(voxtaichi.gym.ENV_ID, body=REFERENCE, max_episode_steps=12)
    env = ControlPenalty(ActionRepeat(base, 5), 0.5)
    env.reset()
    single = gymnasium.make(voxtaichi.gym.ENV_ID, body=REFERENCE)
    single.reset()
    action = np.full(7, 1.5)
    expected = [single.step(action)[1] for _ in range(12)]
    out = [env.step(action) for _ in range(3)]
    assert [o[4]["env_steps"] for o in out] == [5, 5, 2]         # truncated after 12 steps
    assert [o[3] for o in out] == [False, False, True]
    np.testing.assert_allclose([o[1] for o in out], [sum(expected[:5]) - 0.5,
                                                     sum(expected[5:10]) - 0.5,
                                                     sum(expected[10:]) - 0.5], atol=1e-14)
    with pytest.raises(ValueError):
        PaddedObservation(base, obs_dim=10)


# Walker-v0 frames (voxtaichi/render.py, FrameConfig defaults): 480 x 240 pixels, 24 per voxel
# (0.1 units), the ground's top (y = 0.1) 48 pixels above the bottom, the camera's x at the
# robot's centre of mass. EvoGym's colours: rigid and the ground's fixed voxels 0.15 grey, soft
# 0.75 grey, horizontal actuators orange, vertical ones teal-blue (at rest length).
MATERIAL_RGB = {1: (38, 38, 38), 2: (191, 191, 191), 3: (253, 140, 58), 4: (105, 173, 213)}
BACKGROUND_RGB, SURFACE_EDGE_RGB = (244, 245, 247), (0, 63, 92)
GROUND_TOP_ROW = 240 - 48


def _voxel_centre_pixels(body, rest, now):
    """{(r, c): (row, col)}: the frame pixel of each voxel's centre, the mean of its 4 corner
    points now; a point's lattice corner is its place in the resting body (0.1 apart)."""
    lattice = np.rint((rest - [rest[:, 0].min(), rest[:, 1].max()]) / 0.1 * [1, -1]).astype(int)
    camera_x = now[:, 0].mean()
    pixels = {}
    for (r, c), material in np.ndenumerate(body):
        if material:
            corners = [k for k, (i, j) in enumerate(lattice) if c <= i <= c + 1 and r <= j <= r + 1]
            assert len(corners) == 4
            x, y = now[corners].mean(axis=0)
            pixels[r, c] = (int(GROUND_TOP_ROW - (y - 0.1) * 240), int(240 + (x - camera_x) * 240))
    return pixels


def test_render_draws_the_robot_at_its_voxels_in_its_colours_on_the_ground():
    other = "1,2,4/3,0,3/3,0,3"                   # rigid, soft, vertical actuator on top
    frames = {}
    for text in (REFERENCE, other):
        env = gymnasium.make(voxtaichi.gym.ENV_ID, body=text, render_mode="rgb_array")
        env.reset()
        frame, body, rest = env.render(), env.unwrapped.body, env.unwrapped.positions()
        assert frame.shape == (240, 480, 3) and frame.dtype == np.uint8
        centres = _voxel_centre_pixels(body, rest, rest)
        # at rest on the ground, voxel (r, c) of the 3 x 3 body is centred 12 + 24 c pixels right
        # of the body's left edge (x 0.1 to 0.4, centre of mass x 0.25: 36 pixels left of the
        # middle) and 12 + 24 (2 - r) above the ground
        assert centres == {(r, c): (GROUND_TOP_ROW - 12 - 24 * (2 - r), 240 - 36 + 12 + 24 * c)
                           for (r, c), m in np.ndenumerate(body) if m}
        for (r, c), (row, col) in centres.items():
            assert tuple(frame[row, col]) == MATERIAL_RGB[body[r, c]], (text, r, c)
        for row, col in [(156, 240), (180, 240)]:  # the empty cells (1, 1) and (2, 1)
            assert tuple(frame[row, col]) == BACKGROUND_RGB
        # the ground: fixed voxels for x in [0, 10] (x = 0 is 60 pixels left of the middle),
        # 24 pixels high under its surface edge; nothing left of x = 0
        ground = frame[GROUND_TOP_ROW + 2:GROUND_TOP_ROW + 23]
        assert (ground[:, 182:] == MATERIAL_RGB[1]).all()
        assert not (ground[:, :178] == MATERIAL_RGB[1]).all(axis=-1).any()
        assert (frame[GROUND_TOP_ROW, 300:] == SURFACE_EDGE_RGB).all()
        # no robot colour away from the robot (above the ground, right of it)
        sky = frame[40:GROUND_TOP_ROW - 2, 300:].reshape(-1, 3)
        for rgb in (MATERIAL_RGB[3], MATERIAL_RGB[4], MATERIAL_RGB[2]):
            assert not (sky == rgb).all(axis=1).any()
        # contracted (the lowest action): horizontal actuators drawn darker than at rest, still orange
        for _ in range(10):
            env.step(env.action_space.low)
        moved = env.render()
        for (r, c), (row, col) in _voxel_centre_pixels(body, rest, env.unwrapped.positions()).items():
            if body[r, c] == 3:
                rgb = moved[row, col].astype(int)
                assert np.all(rgb <= MATERIAL_RGB[3]), (text, r, c, rgb)
                assert rgb.sum() < sum(MATERIAL_RGB[3]) - 30, (text, r, c, rgb)
                assert rgb[0] > rgb[1] > rgb[2]
        frames[text] = frame
        env.close()
    # the two bodies differ at the top row's voxels only (and the rest of the frame is equal
    # below the overlay text: the same place, the same ground)
    differ = (frames[REFERENCE] != frames[other]).any(axis=-1)
    differ[:40] = False
    rows, cols = np.nonzero(differ)
    assert rows.min() >= GROUND_TOP_ROW - 72 - 1 and rows.max() <= GROUND_TOP_ROW - 48 + 1
    assert cols.min() >= 204 - 1 and cols.max() <= 276 + 1
    assert differ[132, 216] and differ[132, 240] and differ[132, 264]


def test_render_modes_and_the_vector_envs_frames():
    plain = gymnasium.make(voxtaichi.gym.ENV_ID, body=REFERENCE)
    plain.reset()
    assert plain.render() is None
    other = "1,2,4/3,0,3/3,0,3"
    venv = WalkerVectorEnv([REFERENCE, other], render_mode="rgb_array")
    venv.reset()
    frames = venv.render()
    assert len(frames) == 2
    for text, frame in zip((REFERENCE, other), frames):  # each robot's frame is its own env's
        env = gymnasium.make(voxtaichi.gym.ENV_ID, body=text, render_mode="rgb_array")
        env.reset()
        np.testing.assert_array_equal(frame[40:], env.render()[40:])   # below the overlay text
        env.close()
    assert not np.array_equal(frames[0][40:], frames[1][40:])


def test_bad_inputs_raise():
    with pytest.raises(InvalidBodyError, match="4-connected"):
        WalkerEnv("3,3,1/0,0,0/1,1,1")
    with pytest.raises(TypeError, match="body"):
        WalkerEnv()
    env = WalkerEnv(REFERENCE)
    env.reset()
    with pytest.raises(ValueError, match="shape"):
        env.step(np.ones(9))
    with pytest.raises(ValueError, match="render_mode"):
        WalkerEnv(REFERENCE, render_mode="human")
    with pytest.raises(ValueError, match="num_envs"):
        WalkerVectorEnv([REFERENCE, REFERENCE], num_envs=3)
    venv = WalkerVectorEnv(body=REFERENCE, num_envs=2)
    venv.reset()
    with pytest.raises(ValueError, match="shape"):
        venv.step(np.ones((3, 7)))


def test_evogyms_connections_argument_full_connectivity_only():
    from voxtaichi.morphology import full_connections

    body = np.array([[3, 3, 3], [3, 0, 3], [3, 0, 3]])
    full = full_connections(body)
    assert full.tolist() == [[0, 0, 1, 2, 3, 5], [1, 3, 2, 5, 6, 8]]   # EvoGym's get_full_connectivity
    env = gymnasium.make("voxtaichi/Walker-v0", body=body, connections=full[:, ::-1])   # any order
    env.reset(seed=0)
    assert env.unwrapped.n_points == 16
    with pytest.raises(InvalidBodyError, match="leave adjacent voxels 0 and 1 unconnected"):
        WalkerEnv(body, connections=full[:, 1:])
    with pytest.raises(InvalidBodyError, match="join voxels 0 and 8, which are not adjacent"):
        WalkerEnv(body, connections=np.concatenate([full, [[0], [8]]], axis=1))
    with pytest.raises(InvalidBodyError, match=r"\(2, k\) array"):
        WalkerEnv(body, connections=np.zeros((3, 2)))
