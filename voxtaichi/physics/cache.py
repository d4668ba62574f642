"""Simulators sized for batches of bodies, reused across calls by the caller that owns them.

A `Simulator` or `DiffSimulator` is mutable: loading bodies and stepping overwrite its arrays,
so one instance must never serve two callers at once. Reuse is therefore explicit: a
`SimulatorCache` belongs to one thread (the first that uses it; another thread gets an error),
and every rollout function takes a `cache` argument defaulting to the calling thread's own
(`thread_cache()`). Threads and Ray actors that evaluate concurrently thus never share an
instance; the compiled kernels are shared regardless (they depend only on padding and
precision), so a separate cache costs only its arrays. Taichi has one runtime per process
(`voxtaichi.runtime`), so concurrent threads must agree on arch and precision.
"""

from __future__ import annotations

import threading
from collections import OrderedDict

import numpy as np

from voxtaichi import runtime
from voxtaichi.bodies import Bodies, batch_capacity
from voxtaichi.terrain import FLAT, Terrain

MIN_CAPACITY = 8            # smallest forward batch (capacities are powers of two)
# env steps one forward `Simulator.step` call may run (open loop: 10 control steps): one kernel
# launch, or on SPIR-V archs one launch per env step (`runtime.env_steps_per_kernel`)
STEPS_PER_CALL = 50


def _capacity(n: int, minimum: int = 1) -> int:
    return max(minimum, 1 << max(0, int(np.ceil(np.log2(n)))))


class SimulatorCache:
    """Loaded simulators that fit batches of bodies, kept for reuse by one thread.

    Batches of one grid share the grid's full padding and a power-of-two capacity, hence one
    compiled kernel; caching the instances also saves re-allocating their arrays in training
    loops.

    Args:
        max_simulators: forward simulators kept (least recently used dropped first); at most
            one `DiffSimulator` is kept besides (each holds a whole segment of slots).
    """

    def __init__(self, max_simulators: int = 4):
        self.max_simulators = max_simulators
        self._forward: OrderedDict = OrderedDict()
        self._diff: dict = {}
        self._owner: int | None = None

    def _claim(self):
        me = threading.get_ident()
        if self._owner is None:
            self._owner = me
        elif self._owner != me:
            raise RuntimeError("this SimulatorCache belongs to another thread: its simulators "
                               "are mutable, so give each thread its own cache (the default, "
                               "voxtaichi.physics.cache.thread_cache(), already is)")

    def simulator(self, bodies: Bodies, precision: str = "f64", arch: str = "cpu",
                  steps_per_call: int = STEPS_PER_CALL, terrain: Terrain = FLAT):
        """A forward `Simulator` that fits `bodies`, loaded and reset, on `terrain`.

        Args:
            bodies: the batch to load.
            precision, arch: simulator settings.
            steps_per_call: most env steps one `step` call may run.
            terrain: the world's fixed voxels (default: Walker-v0's flat ground).

        Raises:
            RuntimeError: if the cache is used from a thread other than its owner.
        """
        from voxtaichi.physics.simulator import Simulator

        self._claim()
        generation = runtime.ensure(arch, precision)
        dims = batch_capacity(bodies)
        key = (_capacity(bodies.size, MIN_CAPACITY), dims, steps_per_call, precision, arch,
               generation)
        sim = self._forward.pop(key, None)
        if sim is None:
            sim = Simulator(key[0], *dims, precision=precision, arch=arch,
                            max_steps_per_call=steps_per_call, max_actions=dims[2])
        self._forward[key] = sim
        while len(self._forward) > self.max_simulators:
            self._forward.popitem(last=False)
        sim.set_terrain(terrain)
        sim.load(bodies)
        return sim

    def diff_simulator(self, bodies: Bodies, env_steps: int, precision: str = "f64",
                       arch: str = "cpu", terrain: Terrain = FLAT):
        """A `DiffSimulator` that fits `bodies` (segments of `env_steps` env steps: one
        control step), loaded, on `terrain` (default: Walker-v0's flat ground).

        Raises:
            RuntimeError: if the cache is used from a thread other than its owner.
        """
        from voxtaichi.physics.diff import DiffSimulator

        self._claim()
        generation = runtime.ensure(arch, precision)
        grid = bodies.grid
        key = (_capacity(bodies.size), grid, batch_capacity(bodies), env_steps, precision, arch,
               generation)
        if key not in self._diff:
            self._diff.clear()
            self._diff[key] = DiffSimulator(key[0], *key[2], precision=precision,
                                            arch=arch, env_steps=env_steps,
                                            max_actions=grid[0] * grid[1])
        sim = self._diff[key]
        sim.set_terrain(terrain)
        sim.load(bodies)
        return sim

    def clear(self):
        """Drop every simulator (their memory is freed once nothing else refers to them)."""
        self._forward.clear()
        self._diff.clear()


_LOCAL = threading.local()


def thread_cache() -> SimulatorCache:
    """The calling thread's own SimulatorCache (created on first use)."""
    cache = getattr(_LOCAL, "cache", None)
    if cache is None:
        cache = _LOCAL.cache = SimulatorCache()
    return cache
