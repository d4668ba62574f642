"""Simulator handles: each thread evaluates on simulators of its own, never on a shared one."""

import threading

import numpy as np
import pytest

import voxtaichi
from evo.mlp import init_weights
from voxtaichi.bodies import compile_bodies
from voxtaichi.morphology import bodies_from_ids, enumerate_viable
from voxtaichi.physics.cache import SimulatorCache, thread_cache


def _batches():
    """Two different batches of 12 closed-loop robots (one simulator capacity: a shared cache
    would hand both threads the same instance)."""
    rng = np.random.default_rng(11)
    bodies = bodies_from_ids(rng.choice(enumerate_viable((3, 3)), 24, replace=False), (3, 3))
    weights = init_weights(rng, 24, "3x3")
    return (bodies[:12], weights[:12]), (bodies[12:], weights[12:])


def _run_at_once(jobs, repeats=2):
    """Runs every job in its own thread, all released together; returns their results."""
    results, errors = [[] for _ in jobs], []
    start = threading.Barrier(len(jobs))

    def work(i):
        try:
            start.wait()
            for _ in range(repeats):
                results[i].append(jobs[i]())
        except BaseException as err:  # noqa: BLE001  (re-raised in the main thread)
            errors.append(err)

    threads = [threading.Thread(target=work, args=(i,)) for i in range(len(jobs))]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    if errors:
        raise errors[0]
    return results


def test_two_threads_evaluating_different_batches_get_the_serial_results():
    batches = _batches()
    serial = [voxtaichi.evaluate_mlp(b, w, max_env_steps=150) for b, w in batches]
    jobs = [lambda b=b, w=w: voxtaichi.evaluate_mlp(b, w, max_env_steps=150) for b, w in batches]
    for expected, runs in zip(serial, _run_at_once(jobs)):
        for out in runs:
            np.testing.assert_array_equal(out["fitness"], expected["fitness"])
            np.testing.assert_array_equal(out["env_steps"], expected["env_steps"])
            np.testing.assert_array_equal(out["com"], expected["com"])


def test_each_thread_has_its_own_cache_and_a_cache_refuses_other_threads():
    (bodies, _), _ = _batches()
    mine = thread_cache()
    assert thread_cache() is mine
    theirs = _run_at_once([thread_cache], repeats=1)[0][0]
    assert theirs is not mine
    owned = SimulatorCache()
    batch = compile_bodies(bodies)
    sim = owned.simulator(batch)
    assert owned.simulator(batch) is sim                   # reused by its owner
    with pytest.raises(RuntimeError, match="another thread"):
        _run_at_once([lambda: owned.simulator(batch)], repeats=1)


def test_a_caller_owned_cache_gives_the_default_results():
    (bodies, weights), _ = _batches()
    own = SimulatorCache(max_simulators=1)
    out = voxtaichi.evaluate_mlp(bodies, weights, max_env_steps=50, cache=own)
    ref = voxtaichi.evaluate_mlp(bodies, weights, max_env_steps=50)
    np.testing.assert_array_equal(out["fitness"], ref["fitness"])


def test_arrays_collected_after_a_reinit_leave_the_new_programs_arrays_intact():
    """Taichi's ndarray finaliser deletes through the current program: an array of an earlier
    program, collected late, could free a new array at its address (`runtime.ndarray`)."""
    import gc

    import taichi as ti

    from voxtaichi import runtime

    shape = (8, 9, 15)
    gc.disable()                  # collect the stale arrays exactly when the new ones exist
    try:
        for precision, other in [("f64", "f32"), ("f32", "f64")] * 3:
            runtime.ensure("cpu", precision)
            stale = [runtime.ndarray(ti.i32, shape) for _ in range(50)]
            runtime.ensure("cpu", other)
            live = [runtime.ndarray(ti.i32, shape) for _ in range(50)]
            del stale
            gc.collect()
            for i, array in enumerate(live):
                array.from_numpy(np.full(shape, i, np.int32))
            assert [int(a.to_numpy()[0, 0, 0]) for a in live] == list(range(50))
    finally:
        gc.enable()
        runtime.ensure("cpu", "f64")
