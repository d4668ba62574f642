"""Evaluation gives the same bits on every CPU: the portable kernels, golden closed-loop values,
a golden co-optimization with PGPE learning, and the same evaluations in a process whose NumPy
and torch may not use their optional CPU features."""

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from voxtaichi import portable
from voxtaichi.mlp import MLPBatch, mlp_dims, mlp_forward

from voxtaichi.portable import torch_capability
from golden import GOLDEN, GOLDEN_LEARNING, GRIDS, dispatched_features, evaluate_all

ROOT = Path(__file__).resolve().parents[1]


def test_exp_is_within_1_1_ulp_of_the_true_value():
    mpmath = pytest.importorskip("mpmath")
    mpmath.mp.prec = 120
    rng = np.random.default_rng(0)
    # results whose ulp is a normal number: once Taichi has run, a process may flush
    # subnormals to zero (its CPU runtime sets the FPU's FTZ/DAZ flags), so math.ulp would be 0
    x = np.concatenate([rng.uniform(-650, 709, 1500), rng.normal(size=1500) * 3,
                        [0.0, 1e-300, -1e-300, 0.5 * math.log(2), 709.7, -650.0]])
    got = portable.exp(x)
    for xi, gi in zip(x, got):
        true = mpmath.exp(mpmath.mpf(float(xi)))
        assert abs(mpmath.mpf(float(gi)) - true) <= 1.1 * math.ulp(float(true)), xi


def test_exp_limits_match_ieee():
    x = np.array([np.inf, -np.inf, np.nan, 710.0, -746.0, -745.0, 0.0, -0.0])
    got = portable.exp(x)
    assert got[0] == np.inf and got[1] == 0.0 and np.isnan(got[2])
    assert got[3] == np.inf and got[4] == 0.0
    assert got[5] == np.exp(-745.0)     # the smallest subnormal, or 0 where subnormals are flushed
    assert got[6] == got[7] == 1.0


def test_sigmoid_saturates_without_warnings():
    with np.errstate(all="raise"):
        out = portable.sigmoid(np.array([-1e4, -800.0, 0.0, 800.0, 1e4]))
    assert out.tolist() == [0.0, 0.0, 0.5, 1.0, 1.0]


def test_matvec_sums_left_to_right():
    rng = np.random.default_rng(1)
    m, v = rng.normal(size=(3, 4, 5)), rng.normal(size=(3, 5))
    got = portable.batched_matvec(np.ascontiguousarray(np.moveaxis(m, 2, 0)), v)
    for n in range(3):
        for i in range(4):
            total = m[n, i, 0] * v[n, 0]
            for j in range(1, 5):
                total = total + m[n, i, j] * v[n, j]
            assert got[n, i] == total


def test_mlp_forward_agrees_with_torch_to_round_off():
    torch = pytest.importorskip("torch")
    from evo.mlp import init_weights, to_torch

    rng = np.random.default_rng(2)
    weights, obs = init_weights(rng, 4, "3x3") * 4, rng.normal(size=(4, mlp_dims("3x3").obs_dim))
    ours = mlp_forward(weights, obs, "3x3")
    for n in range(4):
        with torch.no_grad():
            theirs = to_torch(weights[n], "3x3")(torch.from_numpy(obs[n])).numpy() - 0.6
        np.testing.assert_allclose(ours[n], theirs, rtol=0, atol=1e-15)
    assert np.array_equal(MLPBatch(weights, "3x3")(obs), ours)


@pytest.fixture(scope="module")
def here():
    return evaluate_all()


def test_golden_closed_loop_fitness_bit_for_bit(here):
    """48 closed-loop f64 episodes over three grids, against the committed values (written once
    by `python tests/golden.py --write` for evaluator version 2)."""
    committed = json.loads(GOLDEN.read_text())
    assert sorted(committed) == sorted(GRIDS)
    for grid in GRIDS:
        assert here["closed_f64"][grid] == committed[grid], grid


def test_es_learning_reproduces_the_committed_pilot_bit_for_bit(here):
    """Generations 0-1 of a co-optimization with PGPE learning (evotorch's PGPE in torch, the
    portable evaluator) against the rows the learning pilot stored on another CPU type."""
    committed = json.loads(GOLDEN_LEARNING.read_text())
    committed.pop("source")
    assert here["es_learning"] == committed


def test_evaluation_does_not_depend_on_optional_cpu_features(here):
    """The same evaluations (closed loop f64 and f32, open loop, a gym episode, PGPE learning)
    in a process whose NumPy may use only its baseline kernels and torch only its default
    ones (ATEN_CPU_CAPABILITY=default): bit for bit. On an AVX-512 or AVX2 machine this stands
    in for one without (the controller's np.exp differed there; so does torch's forward pass of
    the MLP in gradient training, which is therefore not among these)."""
    off = os.environ.get("NPY_DISABLE_CPU_FEATURES", "").split()   # already off in this process
    features = dispatched_features()
    if not features and torch_capability() == "DEFAULT":
        pytest.skip("neither NumPy nor torch dispatches to an optional CPU feature on this machine")
    env = dict(os.environ, NPY_DISABLE_CPU_FEATURES=" ".join(dict.fromkeys(off + features)),
               ATEN_CPU_CAPABILITY="default")
    proc = subprocess.run([sys.executable, str(ROOT / "tests" / "golden.py")], env=env,
                          capture_output=True, text=True, timeout=900, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr[-3000:]
    there = json.loads(proc.stdout.strip().splitlines()[-1])
    assert there.pop("numpy_features") == [] and there.pop("torch_capability") == "DEFAULT"
    assert {k: v for k, v in here.items() if k not in ("numpy_features", "torch_capability")} == there
