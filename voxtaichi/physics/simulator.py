"""Batched EvoGym physics: many robots of different bodies stepped in parallel by Taichi.

One kernel call advances every running robot by whole env steps (30 substeps each); robots are
independent (one parallel loop over robots, substeps serial inside), so a robot's trajectory
never depends on its batch neighbours. The world's fixed voxels are data (`voxtaichi.terrain`),
loaded like the bodies and shared by every robot of the batch. No reward, observation or
termination logic lives here.

Storage is Taichi ndarrays passed to module-level kernels, so every simulator of the same
padding and precision shares one compiled kernel, whatever its batch size.
"""


import numpy as np
import taichi as ti

from voxtaichi import runtime
from voxtaichi.bodies import Bodies
from voxtaichi.physics import constants as c
from voxtaichi.physics.layout import LocalLayout, voxel_blocks
from voxtaichi.physics.substep import (TerrainArgs, apply_actions, corner_masks, far_pairs, substep,
                                      use_body_corner_masks, use_far_masks)
from voxtaichi.physics.views import SCRATCH_POINTS, SCRATCH_SPRINGS, body_view, scratch_view, state_view
from voxtaichi.terrain import FLAT, Terrain, world_arrays

RUNNING, UNSTABLE, STOPPED = 0, 1, 2

# A robot's voxels packed as int rows (`voxel_i[b, v]`): corner points (TL, TR, BR, BL), side
# springs (top, right, bottom, left), surface flags of those sides, grid cell (row, col), at
# VOXEL_SURFACE_LIST the voxel index of the v-th surface voxel, and at VOXEL_OBJECT the voxel's
# object in its scene (0: the robot; `voxtaichi.scene`).
VOXEL_CORNERS, VOXEL_SIDES, VOXEL_SURFACE, VOXEL_CELL, VOXEL_SURFACE_LIST = 0, 4, 8, 12, 14
VOXEL_OBJECT = 15
VOXEL_INTS = 16
# A robot's counts (`counts[b]`): points, springs, surface voxels, rigid sides, fixed points
# (`fixed[b]` lists them), the first point of the scene's soft terrain (-1: none) and the world
# (terrain) it is on.
COUNTS = 7


class Simulator:
    """EvoGym physics for a padded batch of up to `n_robots` robots on one terrain.

    Args:
        n_robots: capacity of the batch.
        max_points, max_springs, max_voxels: padding of each robot (compile-time sizes of the
            kernel's robot-local arrays).
        precision: "f64" (default; EvoGym parity) or "f32".
        arch: Taichi arch name: "cpu" (default), "cuda", "vulkan", "metal".
        max_steps_per_call: most env steps one `step` call may run and record (in one kernel
            launch, or on SPIR-V archs one launch per env step: `runtime.env_steps_per_kernel`).
        max_actions: most actuators per robot (default: every voxel one).
        block_dim: robots per block of the kernel's parallel loop on GPUs (default 64); Taichi's
            CPU runtime ignores it (see `cpu_spread`).
        terrain: the world's fixed voxels (default: Walker-v0's flat ground), or a sequence of
            worlds (robots of different tasks in one batch: `load`'s `worlds` says whose);
            `set_terrain` changes it.
    """

    def __init__(self, n_robots: int, max_points: int, max_springs: int, max_voxels: int,
                 precision: str = "f64", arch: str = "cpu", max_steps_per_call: int = 1,
                 max_actions: int | None = None, block_dim: int | None = None,
                 terrain: Terrain = FLAT):
        max_actions = max_voxels if max_actions is None else max_actions
        if max_actions > max_voxels:
            raise ValueError(f"max_actions ({max_actions}) exceeds max_voxels ({max_voxels})")
        self.generation = runtime.ensure(arch, precision)
        self.precision, self.arch = precision, arch
        real = runtime.real_type(precision)
        self.np_real = np.float64 if precision == "f64" else np.float32
        n, n_pts, n_spr, n_vox = n_robots, max_points, max_springs, max_voxels
        self.n, self.dims = n, (n_pts, n_spr, n_vox)
        self.max_steps_per_call, self.n_actions = max_steps_per_call, max_actions
        self.n_loaded = 0
        self.layout = local_layout(n_pts, n_spr, n_vox, precision, block_dim or default_block_dim(arch))
        self.spread = cpu_spread(n) if arch == "cpu" else 1
        self.env_steps_per_kernel = runtime.env_steps_per_kernel(arch)
        i32 = ti.i32
        # static description
        self.counts = runtime.ndarray(i32, (n, COUNTS))         # see COUNTS
        self.fixed = runtime.ndarray(i32, (n, n_pts))           # fixed points (soft terrain)
        self.spring_i = runtime.ndarray(i32, (n, n_spr, 4))     # a, b, actuator 0, actuator 1
        self.spring_f = runtime.ndarray(real, (n, n_spr, 2))    # rest length, stiffness
        self.voxel_i = runtime.ndarray(i32, (n, n_vox, VOXEL_INTS))
        self.rigid = runtime.ndarray(i32, (n, 4 * n_vox))
        self.initial = runtime.ndarray(real, (n, n_pts, 2))
        # dynamic state
        self.state = runtime.ndarray(real, (n, 4, n_pts, 2))    # x, v, x_prev, v_true
        self.spring_state = runtime.ndarray(real, (n, n_spr, 2))  # rest length, goal length
        self.stored_state = runtime.ndarray(real, (n, 2, n_pts, 2))  # reported x, v
        self.status = runtime.ndarray(i32, (n, 2))              # status, env steps completed
        self.action = runtime.ndarray(real, (n, max_steps_per_call, max_actions))
        self.history = runtime.ndarray(real, (n, max_steps_per_call, n_pts, 2))
        # substep intermediates in global memory, for robots too large for local structs
        m = (n, n_pts, n_spr, n_vox) if self.layout.global_state else (1, 1, 1, 1)
        self.scratch = (runtime.ndarray(real, (m[0], len(SCRATCH_POINTS), m[1], 2)),
                        runtime.ndarray(real, (m[0], len(SCRATCH_SPRINGS), m[2], 2)),
                        runtime.ndarray(real, (m[0], m[3], 4)), runtime.ndarray(ti.i64, (m[0], m[3])),
                        runtime.ndarray(real, (m[0], voxel_blocks(m[3]), 4)))
        self.terrain = None
        self.set_terrain(terrain)

    @classmethod
    def for_bodies(cls, bodies: Bodies, **kwargs) -> "Simulator":
        """A simulator sized exactly for `bodies`, loaded and reset."""
        sim = cls(bodies.size, bodies.max_points, bodies.max_springs, bodies.max_voxels,
                  max_actions=max(1, int(bodies.n_actuators.max())), **kwargs)
        sim.load(bodies)
        return sim

    # ------------------------------------------------------------------ host side
    def set_terrain(self, terrain):
        """Load the world's fixed voxels, or several worlds' (a sequence of `Terrain`: robots
        of different tasks in one batch, each on the world `load`'s `worlds` names); kept by
        `load` and `reset`; the kernels are the same for every terrain."""
        self._check_live()
        if terrain == self.terrain:
            return
        arrays = world_arrays(terrain, self.np_real)
        self.terrain_arrays = tuple(
            _ndarray_of(getattr(arrays, name)) for name in TerrainArgs._fields)
        self.terrain, self.n_worlds = terrain, len(arrays.bounds)

    def _check_live(self):
        if runtime.generation != self.generation:
            raise RuntimeError("this Simulator's Taichi runtime was re-initialised (another "
                               "precision or arch was requested since); create a new Simulator")

    def load(self, bodies: Bodies, worlds=None):
        """Put `bodies` in slots 0..len-1 (slots beyond hold no robot) and reset; `worlds` int
        [N]: each robot's world among `set_terrain`'s (default: the first)."""
        self._check_live()
        worlds = np.zeros(bodies.size, np.int32) if worlds is None else np.asarray(worlds, np.int32)
        if worlds.shape != (bodies.size,) or worlds.min() < 0 or worlds.max() >= self.n_worlds:
            raise ValueError(f"worlds must give each of the {bodies.size} robots one of the "
                             f"{self.n_worlds} worlds loaded (set_terrain), got {worlds.tolist()}")
        n_pts, n_spr, n_vox = self.dims
        if bodies.size > self.n or bodies.max_points > n_pts or bodies.max_springs > n_spr \
                or bodies.max_voxels > n_vox or int(bodies.n_actuators.max()) > self.n_actions:
            raise ValueError(f"bodies do not fit this simulator: {bodies.size} robots of up to "
                             f"{bodies.max_points} points (capacity {self.n} x {n_pts})")

        def fit(a, width, fill=0):
            out = np.full((self.n, width) + a.shape[2:], fill, dtype=a.dtype)
            out[:a.shape[0], :a.shape[1]] = a
            return out

        self.bodies, self.n_loaded = bodies, bodies.size
        counts = np.zeros((self.n, COUNTS), np.int32)
        counts[:bodies.size] = np.stack([bodies.n_points, bodies.n_springs, bodies.n_surface,
                                         bodies.n_rigid_sides, bodies.n_fixed, bodies.anchor_base,
                                         worlds], axis=1)
        self.counts.from_numpy(counts)
        self.fixed.from_numpy(fit(bodies.fixed_points, n_pts, -1))
        self.spring_i.from_numpy(fit(np.concatenate([bodies.spring_ends, bodies.spring_actuators],
                                                    axis=2), n_spr, -1))
        self.spring_f.from_numpy(fit(np.stack([bodies.rest_lengths, bodies.stiffness], axis=2),
                                     n_spr, 1.0).astype(self.np_real))
        surface_list = np.zeros(bodies.voxel_corners.shape[:2], np.int32)
        surface_list[:, :bodies.surface_voxels.shape[1]] = bodies.surface_voxels
        voxels = np.concatenate([bodies.voxel_corners, bodies.voxel_sides,
                                 bodies.voxel_surface.astype(np.int32), bodies.voxel_cells,
                                 surface_list[..., None], bodies.voxel_objects[..., None]], axis=2)
        self.voxel_i.from_numpy(fit(voxels, n_vox))
        self.rigid.from_numpy(fit(bodies.rigid_sides, 4 * n_vox))
        self.initial.from_numpy(fit(bodies.positions, n_pts).astype(self.np_real))
        self.reset()

    def reset(self):
        """Restore every robot to its initial state (EvoGym's reset is complete)."""
        self._check_live()
        _reset(self.counts, self.initial, self.spring_f, self.state, self.spring_state,
               self.stored_state, self.status)

    def set_actions(self, actions: np.ndarray):
        """Set the actions of the next `step`: float [N, A] (one action per robot) or
        [N, K, A] (K consecutive actions, each held for `action_repeat` env steps), actuators
        in row-major order.

        Entries past a robot's actuator count are ignored; values are clipped to [0.6, 1.6]
        when applied, as EvoGym does.
        """
        self._check_live()
        actions = np.asarray(actions, dtype=np.float64)
        if actions.ndim == 2:
            actions = actions[:, None]
        if actions.ndim != 3 or actions.shape[0] != self.n_loaded \
                or actions.shape[1] > self.max_steps_per_call or actions.shape[2] > self.n_actions:
            raise ValueError(f"actions must have shape ({self.n_loaded}, [<= "
                             f"{self.max_steps_per_call},] <= {self.n_actions}), got {actions.shape}")
        full = np.zeros((self.n, self.max_steps_per_call, self.n_actions), dtype=self.np_real)
        full[:actions.shape[0], :actions.shape[1], :actions.shape[2]] = actions
        self.action.from_numpy(full)

    def step(self, n_env_steps: int = 1, action_repeat: int | None = None) -> np.ndarray:
        """Advance every running robot by `n_env_steps` env steps.

        Action k of the last `set_actions` drives env steps [k * action_repeat, (k + 1) *
        action_repeat); by default the first action drives them all.

        Returns:
            float [N, n_env_steps, P, 2]: each robot's stored point positions after each env
            step (a robot that went unstable or was stopped repeats its last stored state).
        """
        self._check_live()
        if not 1 <= n_env_steps <= self.max_steps_per_call:
            raise ValueError(f"n_env_steps must be in 1..{self.max_steps_per_call}, got {n_env_steps}")
        # one launch, or on SPIR-V archs one per env step (runtime.env_steps_per_kernel): the
        # same env steps either way, the state carried between launches in `state`
        launch = self.env_steps_per_kernel or n_env_steps
        with runtime.first_call("forward", (self.precision, self.arch, self.dims)):
            for first in range(0, n_env_steps, launch):
                _advance(first, min(launch, n_env_steps - first), action_repeat or n_env_steps,
                         self.spread, self.layout, self.counts, self.spring_i, self.spring_f,
                         self.voxel_i, self.rigid, self.fixed, self.state, self.spring_state,
                         self.stored_state, self.status, self.action, self.history,
                         *self.scratch, *self.terrain_arrays)
        return self.history.to_numpy()[:self.n_loaded, :n_env_steps]

    def stop(self, mask: np.ndarray):
        """Freeze the robots where `mask` is true (a task ended their episode)."""
        status = self.status.to_numpy()
        stop = np.zeros(self.n, bool)
        stop[:self.n_loaded] = np.asarray(mask, dtype=bool)
        status[stop & (status[:, 0] == RUNNING), 0] = STOPPED
        self.status.from_numpy(status)

    def stored(self) -> tuple[np.ndarray, np.ndarray]:
        """(positions, velocities) float [N, P, 2] as EvoGym stores them after each env step
        (P: this simulator's point padding; entries past a robot's point count are padding)."""
        stored = self.stored_state.to_numpy()[:self.n_loaded]
        return stored[:, 0], stored[:, 1]

    def status_and_time(self) -> tuple[np.ndarray, np.ndarray]:
        """Per robot: status (RUNNING, UNSTABLE, STOPPED) and env steps completed."""
        status = self.status.to_numpy()[:self.n_loaded]
        return status[:, 0], status[:, 1]

    _STATE = ("state", "spring_state", "stored_state", "status")

    def get_state(self) -> dict:
        """Everything that changes while simulating, as NumPy arrays (all slots)."""
        self._check_live()
        return {name: getattr(self, name).to_numpy() for name in self._STATE}

    def set_state(self, state: dict):
        """Restore a state returned by `get_state`."""
        self._check_live()
        for name in self._STATE:
            getattr(self, name).from_numpy(np.asarray(state[name]))


_LAYOUTS: dict = {}


CPU_BLOCK_DIM, GPU_BLOCK_DIM = 2, 64


def default_block_dim(arch: str) -> int:
    return CPU_BLOCK_DIM if arch == "cpu" else GPU_BLOCK_DIM


# Taichi 1.7's CPU runtime hands a parallel loop out to its threads in tasks of 512 iterations,
# whatever block_dim says, so a loop over fewer robots runs on one thread (measured: 420 robots
# on 2 threads took as much CPU time as wall time). `_advance` therefore spreads the robots
# over at least CPU_TASKS_PER_THREAD such tasks per thread (idle indices in between).
CPU_TASK_ITERATIONS, CPU_TASKS_PER_THREAD = 512, 4


def cpu_spread(n_robots: int) -> int:
    """Loop indices per robot in `_advance` on the CPU (1 once the robots fill the tasks)."""
    threads = ti.lang.impl.current_cfg().cpu_max_num_threads
    wanted = CPU_TASK_ITERATIONS * CPU_TASKS_PER_THREAD * threads
    return max(1, -(-wanted // max(1, n_robots)))


def local_layout(n_points: int, n_springs: int, n_voxels: int, precision: str,
                 block_dim: int = CPU_BLOCK_DIM) -> LocalLayout:
    """One layout object per size (and block size), so that kernels instantiated on it are
    shared."""
    key = (n_points, n_springs, n_voxels, precision, block_dim)
    if key not in _LAYOUTS:
        _LAYOUTS[key] = LocalLayout(n_points, n_springs, n_voxels, runtime.real_type(precision),
                                    block_dim)
    return _LAYOUTS[key]


def _ndarray_of(values: np.ndarray):
    """A Taichi ndarray holding `values` (int32 or the simulator's float type)."""
    dtype = {np.dtype(np.int32): ti.i32, np.dtype(np.float32): ti.f32,
             np.dtype(np.float64): ti.f64}[values.dtype]
    out = runtime.ndarray(dtype, values.shape)
    out.from_numpy(values)
    return out


# ---------------------------------------------------------------------- kernels
nd = ti.types.ndarray()


@ti.kernel
def _reset(counts: nd, initial: nd, spring_f: nd, state: nd, spring_state: nd,
           stored_state: nd, status: nd):
    for b in range(counts.shape[0]):
        for p in range(initial.shape[1]):
            for d in ti.static(range(2)):
                x = initial[b, p, d]
                state[b, 0, p, d], state[b, 1, p, d] = x, 0.0
                state[b, 2, p, d], state[b, 3, p, d] = x, 0.0
                stored_state[b, 0, p, d], stored_state[b, 1, p, d] = x, 0.0
        for s in range(spring_f.shape[1]):
            spring_state[b, s, 0] = spring_f[b, s, 0]
            spring_state[b, s, 1] = spring_f[b, s, 0]
        status[b, 0] = RUNNING if counts[b, 0] > 0 else STOPPED
        status[b, 1] = 0


@ti.func
def _load_body(b, body: ti.template(), counts: ti.template(), spring_i: ti.template(),
               spring_f: ti.template(), voxel_i: ti.template(), rigid: ti.template(),
               fixed: ti.template()):
    body.n_points, body.n_springs = counts[b, 0], counts[b, 1]
    body.n_surface, body.n_rigid = counts[b, 2], counts[b, 3]
    body.n_fixed, body.anchor_base, body.world = counts[b, 4], counts[b, 5], counts[b, 6]
    for i in range(body.n_fixed):
        body.fixed[i] = fixed[b, i]
    for s in range(body.n_springs):
        body.a[s], body.b[s] = spring_i[b, s, 0], spring_i[b, s, 1]
        body.act[s, 0], body.act[s, 1] = spring_i[b, s, 2], spring_i[b, s, 3]
        body.rest0[s], body.k[s] = spring_f[b, s, 0], spring_f[b, s, 1]
    for v in range(voxel_i.shape[1]):
        for j in ti.static(range(4)):
            body.corner[v, j] = voxel_i[b, v, VOXEL_CORNERS + j]
            body.side[v, j] = voxel_i[b, v, VOXEL_SIDES + j]
            body.surf[v, j] = voxel_i[b, v, VOXEL_SURFACE + j]
        body.cell[v, 0] = voxel_i[b, v, VOXEL_CELL]
        body.cell[v, 1] = voxel_i[b, v, VOXEL_CELL + 1]
        body.surface_voxel[v] = voxel_i[b, v, VOXEL_SURFACE_LIST]
        body.obj[v] = voxel_i[b, v, VOXEL_OBJECT]
    for i in range(body.n_rigid):
        body.rigid[i] = rigid[b, i]
    if ti.static(use_far_masks(body)):
        far_pairs(body)
    if ti.static(use_body_corner_masks(body)):
        corner_masks(body)


@ti.func
def _load_state(b, body: ti.template(), st: ti.template(), state: ti.template(),
                spring_state: ti.template()):
    for p in range(body.n_points):
        for d in ti.static(range(2)):
            st.x[p, d], st.v[p, d] = state[b, 0, p, d], state[b, 1, p, d]
            st.x_prev[p, d], st.v_true[p, d] = state[b, 2, p, d], state[b, 3, p, d]
    for s in range(body.n_springs):
        st.rest[s], st.goal[s] = spring_state[b, s, 0], spring_state[b, s, 1]


@ti.func
def _save_state(b, body: ti.template(), st: ti.template(), state: ti.template(),
                spring_state: ti.template()):
    for p in range(body.n_points):
        for d in ti.static(range(2)):
            state[b, 0, p, d], state[b, 1, p, d] = st.x[p, d], st.v[p, d]
            state[b, 2, p, d], state[b, 3, p, d] = st.x_prev[p, d], st.v_true[p, d]
    for s in range(body.n_springs):
        spring_state[b, s, 0], spring_state[b, s, 1] = st.rest[s], st.goal[s]


@ti.kernel
def _advance(first: ti.i32, n_env_steps: ti.i32, action_repeat: ti.i32, spread: ti.i32,
             layout: ti.template(), counts: nd, spring_i: nd, spring_f: nd, voxel_i: nd,
             rigid: nd, fixed: nd, state: nd, spring_state: nd, stored_state: nd, status: nd,
             action: nd, history: nd, s_points: nd, s_springs: nd, s_boxes: nd, s_near: nd, s_blocks: nd,
             t_corners: nd, t_surface: nd, t_columns: nd, t_bounds: nd, t_owners: nd,
             t_anchors: nd):
    """Env steps first .. first + n_env_steps - 1 of a `Simulator.step` call (its action k
    drives steps [k * action_repeat, (k + 1) * action_repeat); history is indexed likewise).
    The s_* arrays hold the substeps' intermediates of robots too large for local structs
    (`layout.global_state`)."""
    terrain = ti.static(TerrainArgs(t_corners, t_surface, t_columns, t_bounds, t_owners,
                                    t_anchors))
    ti.loop_config(block_dim=layout.block_dim)
    for t in range(counts.shape[0] * spread):     # robot t // spread at every spread-th index
        b = t // spread
        if t % spread == 0:
            if status[b, 0] == RUNNING:
                if ti.static(layout.global_state):
                    _run_robot(b, first, n_env_steps, action_repeat, layout,
                               body_view(b, counts, spring_i, spring_f, voxel_i, rigid, fixed),
                               state_view(b, state, spring_state, layout.n_points),
                               scratch_view(b, s_points, s_springs, s_boxes, s_near, s_blocks,
                                            layout.n_points, layout.n_voxels),
                               stored_state, status, action, history, terrain)
                else:
                    body = layout.body_type()
                    st = layout.state_type()
                    tmp = layout.scratch_type()
                    _load_body(b, body, counts, spring_i, spring_f, voxel_i, rigid, fixed)
                    _load_state(b, body, st, state, spring_state)
                    _run_robot(b, first, n_env_steps, action_repeat, layout, body, st, tmp,
                               stored_state, status, action, history, terrain)
                    _save_state(b, body, st, state, spring_state)
            else:
                for k in range(first, first + n_env_steps):
                    for p in range(counts[b, 0]):
                        for d in ti.static(range(2)):
                            history[b, k, p, d] = stored_state[b, 0, p, d]


@ti.func
def _run_robot(b, first, n_env_steps, action_repeat, layout: ti.template(), body: ti.template(),
               st: ti.template(), tmp: ti.template(), stored_state: ti.template(),
               status: ti.template(), action: ti.template(), history: ti.template(),
               terrain: ti.template()):
    """A running robot's env steps of the call, on its structs (local, or views)."""
    n_points = body.n_points
    act = ti.Vector.zero(layout.real, layout.n_voxels)    # at most one per voxel
    for k in range(first, first + n_env_steps):
        if status[b, 0] == RUNNING and k % action_repeat == 0:
            for a in range(action.shape[2]):
                act[a] = action[b, k // action_repeat, a]
            apply_actions(body, st, act)
        if status[b, 0] == RUNNING:
            for _ in range(c.SUBSTEPS):
                if substep(body, st, tmp, terrain):
                    status[b, 0] = UNSTABLE
                    break
            if status[b, 0] == RUNNING:
                status[b, 1] += 1
                for p in range(n_points):
                    for d in ti.static(range(2)):
                        stored_state[b, 0, p, d] = st.x[p, d]
                        stored_state[b, 1, p, d] = st.v[p, d]
        for p in range(n_points):
            for d in ti.static(range(2)):
                history[b, k, p, d] = stored_state[b, 0, p, d]
