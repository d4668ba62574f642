"""Parity with EvoGym's own Walker-v0 recordings (tests/data, f64 on the CPU)."""

import numpy as np
import pytest
from scipy.stats import spearmanr

import voxtaichi
from voxtaichi.bodies import compile_body
from voxtaichi.tasks.arrays import reported

from conftest import DATA, actions_by_cell


@pytest.fixture(scope="module")
def open_loop(openloop_ref):
    d = openloop_ref
    n = int(d["n"])
    bodies = np.stack([d[f"b{j}_body"] for j in range(n)])
    actions = np.stack([actions_by_cell(bodies[j], d[f"b{j}_actions"]) for j in range(n)])
    out = voxtaichi.rollout_open_loop(bodies, actions)
    refs = [d[f"b{j}_positions"].transpose(0, 2, 1) for j in range(n)]   # [T+1, P, 2]
    return d, bodies, out, refs


def test_initial_positions_exact(open_loop):
    d, bodies, out, refs = open_loop
    for j, ref in enumerate(refs):
        assert np.array_equal(reported(compile_body(bodies[j]).positions), ref[0])
        assert np.array_equal(out["positions"][j, 0, :ref.shape[1]], ref[0])


def test_open_loop_first_100_steps_round_off(open_loop):
    d, bodies, out, refs = open_loop
    errors = [np.abs(out["positions"][j, :101, :ref.shape[1]] - ref[:101]).max()
              for j, ref in enumerate(refs)]
    assert max(errors) <= 1e-9, f"worst body {int(np.argmax(errors))}: {max(errors):.3e}"
    # absent points are NaN
    for j, ref in enumerate(refs):
        assert np.isnan(out["positions"][j, :, ref.shape[1]:]).all()


def test_open_loop_full_episode_fitness(open_loop):
    d, bodies, out, refs = open_loop
    ref_fit = np.array([float(d[f"b{j}_fitness"]) for j in range(len(refs))])
    err = np.abs(out["fitness"] - ref_fit)
    assert np.median(err) <= 1e-4
    assert spearmanr(out["fitness"], ref_fit).statistic >= 0.99
    ref_done = np.array([int(d[f"b{j}_done_at"]) for j in range(len(refs))])
    assert np.array_equal(out["done_at"], ref_done)
    # rewards of the first 100 env steps agree to round-off
    ref_rew = np.stack([d[f"b{j}_rewards"] for j in range(len(refs))])
    assert np.abs(out["rewards"][:, :100] - ref_rew[:, :100]).max() <= 1e-9


@pytest.fixture(scope="module")
def closed_loop(closedloop_ref):
    d = closedloop_ref
    out = voxtaichi.evaluate_mlp(d["bodies"], d["weights"], return_first_steps=3)
    return d, out


def test_closed_loop_first_observations_and_actions(closed_loop):
    d, out = closed_loop
    assert np.abs(out["first_obs"] - d["first_obs"]).max() <= 1e-9
    assert np.abs(out["first_actions"] - d["first_actions"]).max() <= 1e-9


def test_closed_loop_fitness(closed_loop):
    d, out = closed_loop
    err = np.abs(out["fitness"] - d["fitness"])
    assert np.median(err) <= 1e-4
    assert spearmanr(out["fitness"], d["fitness"]).statistic >= 0.99
    assert np.array_equal(out["env_steps"], d["env_steps"])
    assert out["com"].shape == (144, 101, 2)
    # COM over the first 10 control steps agrees to round-off (the closed loop amplifies
    # round-off chaotically later on)
    assert np.nanmax(np.abs(out["com"][:, :11] - d["com_per_control_step"][:, :11])) <= 1e-9


def test_instability_termination_matches_oracle():
    """A self-colliding robot ends with -3 at the env step EvoGym's model reports (fixture
    produced by the NumPy oracle, which is bit-identical to EvoGym on the recordings)."""
    d = np.load(DATA / "oracle_unstable.npz")
    out = voxtaichi.rollout_open_loop(d["body"][None], d["actions"][None])
    done = int(d["done_at"])
    assert out["done_at"][0] == done
    n = d["positions"].shape[1]
    assert np.abs(out["positions"][0, :done + 1, :n] - d["positions"]).max() <= 1e-9
    assert np.isnan(out["positions"][0, done + 1:]).all()
    assert out["rewards"][0, done - 1] == -3.0
    assert np.abs(out["rewards"][0, :done] - d["rewards"]).max() <= 1e-9
    assert out["fitness"][0] == pytest.approx(d["rewards"].sum() - 0.05 * -(-done // 5), abs=1e-9)
