"""The differentiable driver under Taichi's debug mode (tape validation) and in f32; each test
re-initialises Taichi, so they live apart from tests/test_grad.py."""

import numpy as np

from voxtaichi import runtime
from voxtaichi.bodies import compile_bodies
from voxtaichi.physics.cache import thread_cache

MIXED = np.array([[[1, 3, 4], [2, 4, 1], [3, 0, 3]]])


def _one_segment(precision="f64", validation=False, lift=0.0):
    sim = thread_cache().diff_simulator(compile_bodies(MIXED), 1, precision=precision)
    x, v, vt = sim.initial_state()
    x = x + np.array([0.0, lift], dtype=x.dtype)
    action = np.full((1, sim.n_actions), 1.3)
    rng = np.random.default_rng(0)
    seeds = rng.normal(size=(1, 1, sim.dims[0], 2)), *rng.normal(size=(2, 1, sim.dims[0], 2))
    return sim, sim.vjp(x, v, vt, action, *seeds, validation=validation), (x, v, vt, action)


def test_tape_validation_in_debug_mode(monkeypatch):
    """Taichi checks the global data access rules of every taped kernel (ti.init(debug=True),
    ti.ad.Tape(validation=True)) and the gradients are those of the normal mode."""
    reference = _one_segment()[1]
    ensure = runtime.ensure
    monkeypatch.setattr(runtime, "ensure", lambda arch="cpu", precision="f64", debug=False:
                        ensure(arch, precision, True))
    checked = _one_segment(validation=True)[1]
    for a, b in zip(reference, checked):
        np.testing.assert_array_equal(a, b)


def test_f32_forward_and_gradients():
    """f32: the drivers agree bit for bit, and in the air (f32 changes the contact kicks of the
    initial state) gradients are close to f64's."""
    reference = _one_segment("f64", lift=0.3)[1]
    sim, grads, inputs = _one_segment("f32", lift=0.3)
    assert sim.x.dtype == runtime.real_type("f32")
    fast, diff = sim.forward_fast(*inputs), sim.forward(*inputs)
    for a, b in zip(fast, diff):
        np.testing.assert_array_equal(a, b)
    for g32, g64 in zip(grads, reference):
        assert np.isfinite(g32).all()
        np.testing.assert_allclose(g32, g64, rtol=0, atol=1e-3 * np.abs(g64).max())
    runtime.ensure("cpu", "f64")
