"""The differentiable driver: same trajectory as the forward driver, gradients that match
central finite differences, and the PyTorch bridge (observation, fitness, truncation)."""

import numpy as np
import pytest
import torch

import voxtaichi
from conftest import DATA
from evo import mlp
from evo.grad_compare import compare
from evo.trainers.afpo import AFPOConfig
from evo.trainers.gradient import (GradConfig, clip_per_body, exploding, mlp_policy,
                                   open_loop_policy)
from voxtaichi import autograd
from voxtaichi.bodies import compile_bodies
from voxtaichi.mlp import mlp_dims
from voxtaichi.physics.cache import thread_cache
from voxtaichi.tasks import arrays, walker

WALKER = [[3, 3, 3], [3, 0, 3], [3, 0, 3]]
MIXED = [[1, 3, 4], [2, 4, 1], [3, 0, 3]]          # rigid and soft voxels: both clamps at work
SOFT = [[3, 3, 4], [2, 0, 4], [3, 0, 3]]           # no rigid voxel
UNSTABLE = np.load(DATA / "oracle_unstable.npz")   # self-collides: unstable at env step 34
BODIES = np.array([WALKER, MIXED, SOFT, UNSTABLE["body"]])


@pytest.fixture(scope="module")
def sim():
    return thread_cache().diff_simulator(compile_bodies(BODIES), walker.ACTION_REPEAT)


def _actuator_actions(sim, cell_actions):
    """[N, n_ctrl, 9] row-major cell actions -> [N, n_ctrl, A] actuator order."""
    cells = np.where(sim.bodies.actuator_cells >= 0, sim.bodies.actuator_cells, 0)[:, :sim.n_actions]
    return np.take_along_axis(cell_actions, cells[:, None, :], axis=2)


def _lifted(sim, height=0.3):
    x, v, vt = sim.initial_state()
    return x + np.array([0.0, height]), v, vt


def test_forward_equals_forward_driver_bit_for_bit(sim):
    """20 control steps (100 env steps) of bang-bang actions, with ground and self contact,
    both clamps, and one robot stopped by EvoGym's instability test at the oracle's env step."""
    rng = np.random.default_rng(0)
    cell_actions = np.where(rng.random((len(BODIES), 20, 9)) < 0.5, 0.6, 1.6)
    cell_actions[3] = UNSTABLE["actions"]
    actions = _actuator_actions(sim, cell_actions)
    fast = diff = sim.initial_state()
    live = np.ones(len(BODIES), bool)
    done_at = np.full(len(BODIES), -1)
    for k in range(20):
        a = sim.forward_fast(*fast, actions[:, k], live)
        b = sim.forward(*diff, actions[:, k], live)
        np.testing.assert_array_equal(a[3], b[3])
        np.testing.assert_array_equal(a[0][a[3]], b[0][b[3]])
        np.testing.assert_array_equal(a[1][live], b[1][live])
        np.testing.assert_array_equal(a[2][live], b[2][live])
        stopped = live & ~a[3].all(axis=1)
        done_at[stopped] = 5 * k + a[3][stopped].sum(axis=1) + 1
        live &= ~stopped
        fast, diff = (a[0][:, -1], a[1], a[2]), (b[0][:, -1], b[1], b[2])
    assert done_at.tolist() == [-1, -1, -1, int(UNSTABLE["done_at"])]


def _directional_check(loss, args, which, direction, eps, grad):
    """Central difference of loss along `direction` in argument `which` against <grad, direction>."""
    def shifted(h):
        moved = list(args)
        moved[which] = args[which] + h * direction
        return loss(*moved)

    fd = (shifted(eps) - shifted(-eps)) / (2 * eps)
    ad = float(np.sum(grad * direction))
    return ad, fd


@pytest.mark.parametrize("where", ["air", "ground"])
def test_segment_gradients_match_finite_differences(sim, where):
    """Actions and initial state (x, v, vt) of one control step, all bodies at once. On the
    ground the test first checks that the contact set is the same at both FD points."""
    rng = np.random.default_rng(1)
    running = np.array([True, True, True, where == "air"])     # the unstable body only in the air
    action = rng.uniform(0.9, 1.3, (len(BODIES), sim.n_actions))
    state = _lifted(sim)
    if where == "ground":       # mid-stride: the initial state sits exactly on contact boundaries
        state = sim.initial_state()
        for _ in range(3):
            x_env, v, vt, _ = sim.forward_fast(*state, action, running)
            state = x_env[:, -1], v, vt
    n_pts = sim.dims[0]
    w_x = rng.normal(size=(len(BODIES), sim.env_steps, n_pts, 2))
    w_v, w_vt = rng.normal(size=(2, len(BODIES), n_pts, 2)) * 1e-3

    def loss(x, v, vt, a):
        x_env, v_end, vt_end, _ = sim.forward(x, v, vt, a, running)
        return np.sum(w_x * x_env) + np.sum(w_v * v_end) + np.sum(w_vt * vt_end)

    args = [*state, action]
    grads = sim.vjp(*args, w_x, w_v, w_vt, running=running)
    for which, eps in ((3, 1e-6), (0, 1e-7), (1, 1e-5), (2, 1e-3)):
        direction = rng.normal(size=args[which].shape)
        if where == "ground":
            records = []
            for h in (eps, -eps):
                moved = list(args)
                moved[which] = args[which] + h * direction
                sim.forward(*moved, running)
                n_rec = sim.n_rec.to_numpy()
                valid = np.arange(sim.max_contacts) < n_rec[..., None]
                records.append((n_rec, sim.rec.to_numpy()[valid]))
            assert records[0][0].sum() > 0
            for a, b in zip(*records):
                np.testing.assert_array_equal(a, b)
        ad, fd = _directional_check(loss, args, which, direction, eps, grads[which])
        assert abs(ad - fd) <= 1e-4 * abs(fd), (which, ad, fd)


def test_torch_observation_and_com_equal_numpy():
    rng = np.random.default_rng(2)
    n_points = np.array([16, 12, 14])
    pos, vel = rng.normal(size=(2, 3, 16, 2))
    obs = walker.observation(torch.from_numpy(pos), torch.from_numpy(vel), n_points, 34)
    np.testing.assert_array_equal(obs.numpy(), walker.observation(pos, vel, n_points, 34))
    np.testing.assert_array_equal(arrays.center_of_mass(torch.from_numpy(pos), n_points).numpy(),
                                  arrays.center_of_mass(pos, n_points))


def test_open_loop_episode_equals_rollout_including_instability(sim):
    rng = np.random.default_rng(3)
    cell_actions = rng.uniform(0.6, 1.6, (len(BODIES), 10, 9))
    cell_actions[3] = UNSTABLE["actions"][:10]
    ref = voxtaichi.rollout_open_loop(BODIES, cell_actions)
    actions = torch.from_numpy(_actuator_actions(sim, cell_actions))
    out = autograd.episode(sim, lambda k, _obs: actions[:, k], 10)
    np.testing.assert_allclose(out["fitness"].numpy(), ref["fitness"], rtol=0, atol=1e-12)
    np.testing.assert_array_equal(out["env_steps"], ref["env_steps"])
    assert ref["done_at"][3] == int(UNSTABLE["done_at"])


@pytest.fixture(scope="module")
def closed_loop(sim):
    """The paper's controllers on every body for 4 control steps: torch fitness, gradients."""
    dims = mlp_dims((3, 3))
    weights = mlp.init_weights(np.random.default_rng(4), len(BODIES), (3, 3))
    cells = sim.bodies.actuator_cells[:, :sim.n_actions]

    def fitness(w, grad=False):
        w = torch.tensor(w, requires_grad=grad)
        out = autograd.episode(sim, mlp_policy(w, dims, cells), 4, obs_dim=dims.obs_dim)
        if grad:
            out["fitness"].sum().backward()
            return out["fitness"].detach().numpy(), w.grad.numpy()
        return out["fitness"].detach().numpy()

    return weights, fitness


def test_closed_loop_fitness_equals_evaluate_mlp(closed_loop):
    weights, fitness = closed_loop
    ref = voxtaichi.evaluate_mlp(BODIES, weights, max_env_steps=20)["fitness"]
    np.testing.assert_allclose(fitness(weights), ref, rtol=0, atol=1e-12)


def test_mlp_weight_gradients_match_finite_differences(closed_loop):
    """loss.backward() through the MLP, the observation and 20 env steps of physics."""
    weights, fitness = closed_loop
    _, grad = fitness(weights, grad=True)
    rng = np.random.default_rng(5)
    for _ in range(2):
        direction = rng.normal(size=weights.shape)
        eps = 1e-7
        fd = (fitness(weights + eps * direction) - fitness(weights - eps * direction)) / (2 * eps)
        ad = np.sum(grad * direction, axis=1)
        np.testing.assert_allclose(ad, fd, rtol=1e-4, atol=1e-9)


def test_truncated_backpropagation_stops_at_windows(sim):
    """With windows of one control step, the first action's gradient is exactly that of a
    one-control-step episode; without truncation it also sees the later steps."""
    theta0 = np.random.default_rng(6).normal(size=(len(BODIES), 3, sim.n_actions))

    def grad(n_ctrl, truncate):
        theta = torch.tensor(theta0, requires_grad=True)
        autograd.episode(sim, open_loop_policy(theta), n_ctrl, truncate=truncate)["fitness"].sum().backward()
        return theta.grad.numpy()

    one, windowed, full = grad(1, 0), grad(3, 1), grad(3, 0)
    np.testing.assert_array_equal(windowed[:, 0], one[:, 0])
    assert np.abs(full[:, 0] - one[:, 0]).max() > 1e-6


@pytest.mark.parametrize("open_loop", [False, True])
def test_compare_gives_both_methods_the_same_env_steps(sim, open_loop):
    afpo = AFPOConfig(pop_size=2, generations=2)
    report = compare(BODIES, np.arange(len(BODIES)), seed=0, afpo=afpo,
                     grad=GradConfig(horizon=10, open_loop=open_loop, lr=0.1))
    for row in report["bodies"]:
        afpo_steps, grad_steps = row["afpo"]["env_steps"], row["grad"]["env_steps"]
        assert afpo_steps[-1] <= afpo.episodes_per_morphology * 10
        assert afpo_steps[-1] - 10 < grad_steps[-1] <= afpo_steps[-1]
        for curve in (row["afpo"]["best_fitness"], row["grad"]["best_fitness"]):
            assert np.all(np.diff(curve) >= 0)
        assert row["grad_best"] == pytest.approx(row["grad_best_reevaluated"], abs=1e-9)


def test_clipping_limits_each_body_and_zeroes_overflowed_gradients():
    grad = torch.tensor([[3.0, 4.0], [0.3, 0.4], [float("inf"), 1.0], [float("nan"), 0.0]], dtype=torch.float64)
    norms = clip_per_body(grad, 1.0)
    assert norms[:2].tolist() == pytest.approx([5.0, 0.5])
    assert grad[0].norm().item() == pytest.approx(1.0)           # rescaled to the limit
    assert grad[1].tolist() == pytest.approx([0.3, 0.4])          # under the limit: untouched
    assert grad[2:].eq(0).all() and torch.isfinite(grad).all()    # overflow: no step, no NaN
    unclipped = torch.tensor([[30.0, 40.0], [float("inf"), 0.0]], dtype=torch.float64)
    clip_per_body(unclipped, 0.0)
    assert unclipped.tolist() == [[30.0, 40.0], [0.0, 0.0]]


def test_gait_start_reproduces_the_travelling_wave():
    from evo.trainers.gradient import gait_start, open_loop_cell_actions
    from voxtaichi.gaits import gait_family, screen_gaits, travelling_wave

    bodies = np.array([[[3, 3, 3], [3, 0, 3], [3, 0, 3]], [[0, 4, 4], [3, 3, 0], [1, 0, 0]]])
    theta, fitness = gait_start(bodies, walker.MAX_ENV_STEPS)
    np.testing.assert_array_equal(fitness, screen_gaits(bodies)["fitness"])
    actions = open_loop_cell_actions(bodies, theta, walker.MAX_ENV_STEPS)
    waves = [travelling_wave((3, 3), 100, **gait_family()[g]) for g in screen_gaits(bodies)["gait"]]
    for m, cells in enumerate(compile_bodies(bodies).actuator_cells):
        used = cells[cells >= 0]                      # the wave, its extremes pulled 1e-3 inside the range
        np.testing.assert_allclose(actions[m][:, used], np.clip(waves[m][:, used], 0.601, 1.599), atol=1e-12)
    with pytest.raises(ValueError, match="cell_actions must have shape"):
        from evo.trainers.gradient import open_loop_theta
        open_loop_theta(bodies, actions[:, :, :4])


def test_exploding_gradient_norms_are_flagged():
    assert exploding([0.1, 1e5, 1e7, np.inf, np.nan]).tolist() == [False, False, True, True, True]
