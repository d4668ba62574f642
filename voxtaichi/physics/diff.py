"""Differentiable driver: EvoGym substeps over time-indexed Taichi fields, for reverse-mode AD.

The forward driver (`voxtaichi.physics.simulator`) keeps each robot in local structs, which
Taichi cannot tape. This driver evaluates the same formulas (`voxtaichi.physics.formulas`) in
the difftaichi style: a segment of `env_steps` env steps (one control step: one action) lives
in fields with a leading substep axis (x[t, b, p], ...); each substep is one kernel whose
phases (top-level loops) read slot t and write slot t + 1, every element written once or only
accumulated (Taichi's global data access rules), and every sum taken in the forward driver's
order, so the two drivers give bit-identical trajectories (tests/test_grad.py).

What is differentiated and what is taken as given (discrete decisions, no gradient):
  * contacts: which points touch which sides, and which side is the reference, is decided by
    the forward driver's own code (`substep.recorded_substep`, run once per segment by
    `_record`, lists every substep's contacts); the forces of that contact set are
    differentiable functions of positions and true velocities;
  * length clamps: which springs are clamped is piecewise constant; the corrections are
    differentiable. The rigid-side clamp is sequential (Gauss-Seidel over rigid sides): every
    step writes its two endpoints to slots of their own, so the chain is taped exactly;
  * EvoGym's instability test (and non-finite states) stop a robot, as in the forward driver;
    later substeps copy its state;
  * soft terrain's fixed points never move (their gradient flows only to their own input).

Scenes, soft terrain and several worlds per batch run as in the forward driver; robots of more
than RECORD_LOCAL_POINTS points are recorded on views of global fields (`physics.views`).

Memory: one segment's slots (about 16 KB per robot and substep in f64, gradients included)
serve every segment; a long horizon keeps only segment-boundary states (`voxtaichi.autograd`)
and the backward pass of a segment re-runs its forward under the tape.
"""

import contextlib

import numpy as np
import taichi as ti

from voxtaichi import runtime
from voxtaichi.bodies import Bodies
from voxtaichi.physics import constants as c
from voxtaichi.physics.formulas import (
    clamp_correction, contact_forces, driven_goal, line_distance, point_force,
    relaxed_rest_length, spring_force)
from voxtaichi.physics.layout import voxel_blocks
from voxtaichi.physics.simulator import RUNNING, STOPPED, Simulator, _load_body, local_layout
from voxtaichi.physics.substep import (
    CONTACT_INTS, TerrainArgs, apply_actions, recorded_substep, terrain_corner, terrain_side)
from voxtaichi.physics.views import (SCRATCH_POINTS, SCRATCH_SPRINGS, body_view, scratch_view,
                                     state_view)
from voxtaichi.terrain import FLAT, Terrain, world_arrays

STAGES = 4               # RK4
RECORD_LOCAL_POINTS = 64  # larger robots are recorded on views (`DiffSimulator._record`)
SERIAL_BELOW = 128       # on the CPU, smaller batches run each phase on the calling thread


_TAICHI_TYPES = {np.dtype(np.int32): ti.i32, np.dtype(np.float32): ti.f32, np.dtype(np.float64): ti.f64}
# the differentiable driver's room for its worlds: voxels, columns of one world, worlds
TERRAIN_VOXELS, TERRAIN_COLUMNS, TERRAIN_WORLDS = 1024, 512, 8


@contextlib.contextmanager
def _quiet_compile():
    """Silence Taichi's warnings while adjoint kernels compile: Taichi 1.7 reports "Loading
    variable ... before anything is stored" for adjoints of vector locals assigned in branches
    (point_force, contact_forces); those loads read zero-initialised adjoints, and the gradients
    agree with finite differences (tests/test_grad.py)."""
    level = next((lv for lv in ("trace", "debug", "info", "warn", "error")
                  if ti._logging.is_logging_effective(lv)), "critical")
    ti.set_logging_level(ti.ERROR)
    try:
        yield
    finally:
        ti.set_logging_level(level)


def rigid_chain(bodies: Bodies, n_robots: int, n_points: int, n_steps: int):
    """Where each rigid-clamp step reads its endpoints, and where each point ends up.

    The rigid clamp visits rigid sides in order, each step moving its two endpoints from their
    latest positions. Step i writes slots 2i (endpoint a) and 2i + 1 (endpoint b).

    Returns:
        (src int32 [N, 4V, 2]: slot holding the latest position of step i's endpoints before
        step i, -1 for the soft-clamped position; last int32 [N, P]: slot of each point's final
        position, -1 if no rigid step moves it).
    """
    src = np.full((n_robots, n_steps, 2), -1, np.int32)
    last = np.full((n_robots, n_points), -1, np.int32)
    for b in range(bodies.size):
        latest = last[b]
        for i in range(bodies.n_rigid_sides[b]):
            ends = bodies.spring_ends[b, bodies.rigid_sides[b, i]]
            for j in range(2):
                src[b, i, j] = latest[ends[j]]
            for j in range(2):
                latest[ends[j]] = 2 * i + j
    return src, last


def contact_capacity(max_points: int) -> int:
    """Contacts one robot may record in a substep: four per point, the ratio of the 64 that 3x3
    bodies (16 points) always had, and never fewer than 64."""
    return max(64, 4 * max_points)


@ti.data_oriented
class DiffSimulator:
    """Differentiable EvoGym physics for a padded batch of robots (scenes of any task, each on
    its world), one segment at a time.

    A segment is `env_steps` env steps driven by one action per robot (the paper's control step:
    `voxtaichi.tasks.walker.ACTION_REPEAT` env steps). Robot state between segments is
    (x, v, vt): internal positions, RK4 velocities and true velocities, float [N, P, 2]
    (EvoGym's `x_prev` always equals x between substeps).

    Args:
        n_robots, max_points, max_springs, max_voxels, max_actions: capacity and padding, as
            for `Simulator`.
        precision: "f64" or "f32"; arch: Taichi arch name.
        env_steps: env steps per segment.
        max_contacts: most contacts one robot may have in one substep (more raise an error;
            default ``contact_capacity(max_points)``).
        terrain: the world's fixed voxels (default: Walker-v0's flat ground), or several
            worlds (a sequence of `Terrain`, as for `Simulator`); `set_terrain` changes it.
    """

    def __init__(self, n_robots: int, max_points: int, max_springs: int, max_voxels: int,
                 precision: str = "f64", arch: str = "cpu", *, env_steps: int,
                 max_actions: int | None = None, max_contacts: int | None = None,
                 terrain: Terrain = FLAT):
        max_actions = max_voxels if max_actions is None else max_actions
        max_contacts = contact_capacity(max_points) if max_contacts is None else max_contacts
        self.fast = Simulator(n_robots, max_points, max_springs, max_voxels, precision=precision,
                              arch=arch, max_steps_per_call=env_steps, max_actions=max_actions,
                              terrain=terrain)
        self.generation = self.fast.generation
        self.precision, self.np_real = precision, self.fast.np_real
        self.n, self.dims, self.n_actions = n_robots, (max_points, max_springs, max_voxels), max_actions
        self.env_steps, self.n_substeps, self.max_contacts = env_steps, env_steps * c.SUBSTEPS, max_contacts
        self.layout = local_layout(max_points, max_springs, max_voxels, precision)
        self.record_type = ti.types.struct(n=ti.i32, ids=ti.types.matrix(max_contacts, CONTACT_INTS, ti.i32))
        real = runtime.real_type(precision)
        n, n_pts, n_spr, n_vox = n_robots, max_points, max_springs, max_voxels
        n_t = self.n_substeps

        def vec(*shape):
            return ti.Vector.field(2, real, shape=shape, needs_grad=True)

        def scalar(*shape, dtype=real):
            return ti.field(dtype, shape=shape, needs_grad=dtype == real)

        # static description: the forward driver's packed arrays, as fields
        self.counts = ti.field(ti.i32, (n, self.fast.counts.shape[1]))
        self.fixed = ti.field(ti.i32, (n, n_pts))
        self.held = ti.field(ti.i32, (n, n_pts))       # 1 for EvoGym's fixed points
        self.spring_i = ti.field(ti.i32, (n, n_spr, 4))
        self.spring_f = ti.field(real, (n, n_spr, 2))
        self.voxel_i = ti.field(ti.i32, (n, n_vox, self.fast.voxel_i.shape[2]))
        self.rigid = ti.field(ti.i32, (n, 4 * n_vox))
        self.chain_src = ti.field(ti.i32, (n, 4 * n_vox, 2))
        self.chain_last = ti.field(ti.i32, (n, n_pts))
        # inputs and per-segment constants
        self.x_in, self.v_in, self.vt_in = vec(n, n_pts), vec(n, n_pts), vec(n, n_pts)
        self.action = scalar(n, max_actions)
        self.goal = scalar(n, n_spr)
        self.running = ti.field(ti.i32, n)
        # state per substep slot and intermediates per substep
        self.x, self.v, self.vt = vec(n_t + 1, n, n_pts), vec(n_t + 1, n, n_pts), vec(n_t + 1, n, n_pts)
        self.length, self.rest = scalar(n_t, n, n_spr), scalar(n_t, n, n_spr)
        self.contact = vec(n_t, n, n_pts)
        self.force = vec(n_t, STAGES, n, n_pts)
        self.sum_x, self.sum_v = vec(n_t, STAGES - 1, n, n_pts), vec(n_t, STAGES - 1, n, n_pts)
        self.xs, self.vs = vec(n_t, STAGES - 1, n, n_pts), vec(n_t, STAGES - 1, n, n_pts)
        self.x_rk, self.x_soft = vec(n_t, n, n_pts), vec(n_t, n, n_pts)
        self.corr = vec(n_t, n, n_spr)
        self.rig = vec(n_t, n, 4 * n_vox, 2)
        # discrete decisions of the forward pass
        self.run = ti.field(ti.i32, (n_t + 1, n))
        self.soft_any = ti.field(ti.i32, (n_t, n))
        self.n_rec = ti.field(ti.i32, (n_t, n))
        self.rec = ti.Vector.field(CONTACT_INTS, ti.i32, (n_t, n, max_contacts))
        # the tape's scalar: upstream gradients dotted with the segment's outputs
        self.loss = scalar()
        self.seed_x = ti.Vector.field(2, real, (env_steps, n, n_pts))
        self.seed_v, self.seed_vt = ti.Vector.field(2, real, (n, n_pts)), ti.Vector.field(2, real, (n, n_pts))
        self._accumulators = (self.contact, self.force, self.x_soft, self.soft_any, self.n_rec, self.loss)
        self._with_grad = tuple(f for f in self._fields() if f.snode.ptr.has_adjoint())
        self.n_loaded = 0
        # CPU threads pay only for large batches: waking them costs more than a phase's work
        self.serial = arch == "cpu" and n_robots < SERIAL_BELOW
        self._record_untaped = ti.ad.no_grad(self._record)     # discrete decisions: no adjoint
        # robots of more than RECORD_LOCAL_POINTS points are recorded on views of global fields:
        # local structs that large, with their contact list, take LLVM minutes to compile
        self.record_on_views = max_points > RECORD_LOCAL_POINTS
        g = (n, n_pts, n_spr, n_vox) if self.record_on_views else (1, 1, 1, 1)
        self.rec_state = (ti.field(real, (g[0], 4, g[1], 2)), ti.field(real, (g[0], g[2], 2)))
        self.rec_scratch = (ti.field(real, (g[0], len(SCRATCH_POINTS), g[1], 2)),
                            ti.field(real, (g[0], len(SCRATCH_SPRINGS), g[2], 2)),
                            ti.field(real, (g[0], g[3], 4)), ti.field(ti.i64, (g[0], g[3])),
                            ti.field(real, (g[0], voxel_blocks(g[3]), 4)))
        # the terrain as fields, not the forward driver's ndarrays: Taichi's checker of taped
        # kernels (ti.ad.Tape(validation=True)) handles field loads only. They are allocated
        # once, with room for terrains of up to TERRAIN_VOXELS voxels and TERRAIN_COLUMNS columns.
        arrays = world_arrays(terrain, self.np_real)
        self.terrain_fields = TerrainArgs(*(
            ti.field(_TAICHI_TYPES[getattr(arrays, name).dtype], shape)
            for name, shape in zip(TerrainArgs._fields, self._terrain_capacity(arrays))))
        self._fill_terrain(arrays)

    # ------------------------------------------------------------------ host side
    @property
    def terrain(self) -> Terrain:
        return self.fast.terrain

    def set_terrain(self, terrain):
        """Load the world's fixed voxels, or several worlds' (a sequence of `Terrain`), into both
        drivers.

        Raises:
            ValueError: for worlds larger than this simulator's room for them (its fields are
                allocated once: make a DiffSimulator with them).
        """
        arrays = world_arrays(terrain, self.np_real)
        room = self.terrain_fields.corners.shape[0], *self.terrain_fields.columns.shape
        if len(arrays.corners) > room[0] or arrays.columns.shape[0] > room[1] \
                or arrays.columns.shape[1] > room[2]:
            raise ValueError(f"{arrays.columns.shape[0]} worlds of {len(arrays.corners)} voxels over "
                             f"{arrays.columns.shape[1] - 1} columns exceed this DiffSimulator's room "
                             f"({room[1]} worlds, {room[0]} voxels, {room[2] - 1} columns): create "
                             "one with terrain= set to them")
        self.fast.set_terrain(terrain)
        self._fill_terrain(arrays)

    @staticmethod
    def _terrain_capacity(arrays) -> tuple:
        """The fields' shapes: room for TERRAIN_VOXELS voxels, TERRAIN_WORLDS worlds of
        TERRAIN_COLUMNS columns each, or the worlds' own sizes where larger."""
        voxels = max(len(arrays.corners), TERRAIN_VOXELS)
        worlds = max(arrays.columns.shape[0], TERRAIN_WORLDS)
        return ((voxels, 4, 2), (voxels, 4), (worlds, max(arrays.columns.shape[1], TERRAIN_COLUMNS + 1)),
                (worlds, 4), (voxels,), (voxels, 4))

    def _fill_terrain(self, arrays):
        """The terrain's arrays into the fields, padded: voxels beyond its own are never read,
        and columns beyond its own hold none (their index ranges are empty), so every search
        visits the voxels the forward driver visits, in its order."""
        for name, field in zip(TerrainArgs._fields, self.terrain_fields):
            values = getattr(arrays, name)
            pad = [(0, size - have) for size, have in zip(field.shape, values.shape)]
            field.from_numpy(np.pad(values, pad, mode="edge" if name == "columns" else "constant"))

    def load(self, bodies: Bodies, worlds=None):
        """Put `bodies` in slots 0..len-1 (the forward driver's packing, mirrored in fields);
        `worlds` int [N]: each robot's world among `set_terrain`'s (default: the first)."""
        self._check_live()
        self.fast.load(bodies, worlds)
        self.bodies, self.n_loaded = bodies, bodies.size
        for name in ("counts", "spring_i", "spring_f", "voxel_i", "rigid", "fixed"):
            getattr(self, name).from_numpy(getattr(self.fast, name).to_numpy())
        held = np.zeros(self.held.shape, np.int32)
        for b, (points, n_fixed) in enumerate(zip(bodies.fixed_points, bodies.n_fixed)):
            held[b, points[:n_fixed]] = 1
        self.held.from_numpy(held)
        src, last = rigid_chain(bodies, self.n, self.dims[0], self.chain_src.shape[1])
        self.chain_src.from_numpy(src)
        self.chain_last.from_numpy(last)
        self._spring_state = self.fast.spring_state.to_numpy()     # passive goals = rest lengths

    def _fields(self) -> list:
        return [f for f in vars(self).values() if isinstance(f, ti.Field)]

    def nbytes(self) -> int:
        """Bytes of this simulator's Taichi fields, gradients included (independent of the
        horizon: every segment reuses them)."""
        total = 0
        for field in self._fields():
            size = np.dtype(ti.lang.util.to_numpy_type(field.dtype)).itemsize * int(np.prod(field.shape))
            size *= getattr(field, "n", 1) * getattr(field, "m", 1)
            total += size * (2 if field.snode.ptr.has_adjoint() else 1)
        return total

    def initial_state(self):
        """(x, v, vt) [N, P, 2] of the loaded robots after reset (EvoGym's initial state; P is
        this simulator's point padding)."""
        x = self._pad(self.bodies.positions, self.dims[0], (2,))[:self.n_loaded]
        return x, np.zeros_like(x), np.zeros_like(x)

    def _check_live(self):
        if runtime.generation != self.generation:
            raise RuntimeError("this DiffSimulator's Taichi runtime was re-initialised; create a new one")

    def _pad(self, a, width, tail=()):
        """A loaded-robots array [n_loaded, <= width, *tail] zero-padded to [N, width, *tail]."""
        a = np.asarray(a, dtype=self.np_real)
        if a.shape[0] != self.n_loaded or a.ndim < 2 or a.shape[1] > width or a.shape[2:] != tail:
            raise ValueError(f"expected shape ({self.n_loaded}, <= {width}"
                             f"{''.join(', ' + str(t) for t in tail)}), got {a.shape}")
        out = np.zeros((self.n, width) + tail, self.np_real)
        out[:a.shape[0], :a.shape[1]] = a
        return out

    def _inputs(self, x, v, vt, action, running):
        """(x, v, vt, action, running) padded to the capacity, in this simulator's precision."""
        run = np.zeros(self.n, np.int32)
        run[:self.n_loaded] = True if running is None else np.asarray(running, dtype=bool)
        n_pts = self.dims[0]
        return (self._pad(x, n_pts, (2,)), self._pad(v, n_pts, (2,)), self._pad(vt, n_pts, (2,)),
                self._pad(action, self.n_actions), run)

    def forward_fast(self, x, v, vt, action, running=None):
        """One segment by the fast forward driver (the one `voxtaichi.rollout` uses); no
        gradient, and bit for bit the trajectory of `forward`.

        Args:
            x, v, vt: float [N, P, 2] state (positions, RK4 velocities, true velocities).
            action: float [N, A] actions in actuator order, held for the whole segment.
            running: bool [N], robots to simulate (default all); the others do not move.

        Returns:
            (x_env float [N, R, P, 2] positions after each env step (meaningful where
            completed), v_end [N, P, 2], vt_end [N, P, 2], completed bool [N, R]: env step r ran
            to its end, i.e. the robot was running and EvoGym's instability test did not stop it).
        """
        self._check_live()
        x, v, vt, action, run = self._inputs(x, v, vt, action, running)
        nl = self.n_loaded
        status = np.zeros((self.n, 2), np.int32)
        status[:, 0] = np.where(run > 0, RUNNING, STOPPED)
        self.fast.set_state(dict(state=np.stack([x, v, x, vt], axis=1), stored_state=np.stack([x, v], axis=1),
                                 spring_state=self._spring_state, status=status))
        self.fast.set_actions(action[:nl])
        x_env = self.fast.step(self.env_steps, self.env_steps)
        state = self.fast.state.to_numpy()[:nl]
        # robots run on views integrate their padding points too: report them as `forward` does
        padding = np.arange(self.dims[0])[None, :] >= self.bodies.n_points[:, None]
        state = np.where(padding[:, None, :, None], 0.0, state)
        completed = np.arange(self.env_steps)[None, :] < self.fast.status_and_time()[1][:, None]
        return x_env, state[:, 1], state[:, 3], completed

    def forward(self, x, v, vt, action, running=None):
        """One segment by this differentiable driver (same arguments and results as
        `forward_fast`)."""
        self._check_live()
        self._run(*self._inputs(x, v, vt, action, running))
        return self._outputs()

    def vjp(self, x, v, vt, action, grad_x_env, grad_v_end, grad_vt_end, running=None,
            validation: bool = False):
        """Gradients of sum(grad_x_env * x_env) + sum(grad_v_end * v_end) + sum(grad_vt_end * vt_end)
        with respect to (x, v, vt, action), re-running the segment under `ti.ad.Tape`.

        Returns:
            (grad_x, grad_v, grad_vt float [N, P, 2], grad_action float [N, A]).
        """
        self._check_live()
        inputs = self._inputs(x, v, vt, action, running)
        nl, n_pts = self.n_loaded, self.dims[0]
        seed_x = self._pad(grad_x_env, self.env_steps, (n_pts, 2))
        self.seed_x.from_numpy(np.ascontiguousarray(np.swapaxes(seed_x, 0, 1)))
        self.seed_v.from_numpy(self._pad(grad_v_end, n_pts, (2,)))
        self.seed_vt.from_numpy(self._pad(grad_vt_end, n_pts, (2,)))
        with runtime.first_call("differentiable", (self.precision, self.fast.arch, self.dims,
                                                   self.env_steps)):
            self._run(*inputs, tape=True, validation=validation)
        return (self.x_in.grad.to_numpy()[:nl], self.v_in.grad.to_numpy()[:nl],
                self.vt_in.grad.to_numpy()[:nl], self.action.grad.to_numpy()[:nl])

    def _run(self, x, v, vt, action, run, tape=False, validation=False):
        self._clear(tape)
        for field, value in ((self.x_in, x), (self.v_in, v), (self.vt_in, vt), (self.action, action),
                             (self.running, run)):
            field.from_numpy(value)
        if tape:
            with _quiet_compile(), ti.ad.Tape(loss=self.loss, clear_gradients=False, validation=validation):
                self._segment()
                self._seed_loss()
        else:
            self._segment()
        if self.n_rec.to_numpy().max(initial=0) > self.max_contacts:
            raise RuntimeError(f"more than max_contacts={self.max_contacts} contacts in one substep; "
                               "create the DiffSimulator with a larger max_contacts")

    def _segment(self):
        self._record_untaped()
        self._begin()
        substep = self._substep
        for t in range(self.n_substeps):
            substep(t)

    def _outputs(self):
        nl, n_t = self.n_loaded, self.n_substeps
        ends = np.arange(1, self.env_steps + 1) * c.SUBSTEPS
        x_env = np.swapaxes(self.x.to_numpy()[ends, :nl], 0, 1)
        completed = self.run.to_numpy()[ends, :nl].T > 0
        return x_env, self.v.to_numpy()[n_t, :nl], self.vt.to_numpy()[n_t, :nl], completed

    # ------------------------------------------------------------------ kernels
    @ti.kernel
    def _clear(self, grads: ti.template()):
        """Zero the accumulators (and, before a tape, this simulator's gradients) in one launch."""
        for field in ti.static(self._accumulators):
            ti.loop_config(serialize=self.serial)
            for I in ti.grouped(ti.ndrange(*field.shape)):
                field[I] = 0
        if ti.static(grads):
            for field in ti.static(self._with_grad):
                ti.loop_config(serialize=self.serial)
                for I in ti.grouped(ti.ndrange(*field.shape)):
                    field.grad[I] = ti.zero(field.grad[I])

    @ti.kernel
    def _begin(self):
        """Slot 0 from the inputs; goal lengths from the segment's action."""
        ti.loop_config(serialize=self.serial)
        for b, p in ti.ndrange(self.n, self.dims[0]):
            self.x[0, b, p] = self.x_in[b, p]
            self.v[0, b, p] = self.v_in[b, p]
            self.vt[0, b, p] = self.vt_in[b, p]
        ti.loop_config(serialize=self.serial)
        for b, s in ti.ndrange(self.n, self.dims[1]):
            i0, i1 = self.spring_i[b, s, 2], self.spring_i[b, s, 3]
            goal = self.spring_f[b, s, 0]
            if i0 >= 0:
                goal = driven_goal(self.action[b, i0], self.action[b, ti.max(i1, 0)], i1 >= 0, goal)
            self.goal[b, s] = goal

    @ti.kernel
    def _record(self):
        """The forward driver's own substeps, listing every substep's contacts and which
        substeps run (a robot stops after the substep EvoGym reports unstable, as in
        `Simulator.step`): on robot-local structs, or on views of global fields for robots too
        large for them (as the forward driver runs them)."""
        terrain = ti.static(self.terrain_fields)
        ti.loop_config(serialize=self.serial)
        for b in range(self.n):
            run = self.running[b]
            self.run[0, b] = run
            if ti.static(self.record_on_views):
                n_pts = ti.static(self.dims[0])
                self._record_robot(
                    b, run, body_view(b, self.counts, self.spring_i, self.spring_f, self.voxel_i,
                                      self.rigid, self.fixed),
                    state_view(b, *self.rec_state, n_pts),
                    scratch_view(b, *self.rec_scratch, n_pts, ti.static(self.dims[2])),
                    terrain)
            else:
                body = self.layout.body_type()
                st = self.layout.state_type()
                tmp = self.layout.scratch_type()
                if run > 0:
                    _load_body(b, body, self.counts, self.spring_i, self.spring_f, self.voxel_i,
                               self.rigid, self.fixed)
                self._record_robot(b, run, body, st, tmp, terrain)

    @ti.func
    def _record_robot(self, b, run, body: ti.template(), st: ti.template(), tmp: ti.template(),
                      terrain: ti.template()):
        if run > 0:
            for p in range(body.n_points):
                for d in ti.static(range(2)):
                    st.x[p, d], st.v[p, d] = self.x_in[b, p][d], self.v_in[b, p][d]
                    st.x_prev[p, d], st.v_true[p, d] = self.x_in[b, p][d], self.vt_in[b, p][d]
            act = ti.Vector.zero(self.layout.real, self.layout.n_voxels)
            for a in range(self.n_actions):
                act[a] = self.action[b, a]
            for s in range(body.n_springs):
                st.goal[s] = body.rest0[s]
            apply_actions(body, st, act)
        for t in range(self.n_substeps):
            if run > 0:
                rec = self.record_type(n=0)
                if recorded_substep(body, st, tmp, rec, terrain):
                    run = 0
                self.n_rec[t, b] = rec.n
                for r in range(ti.min(rec.n, self.max_contacts)):
                    for j in ti.static(range(CONTACT_INTS)):
                        self.rec[t, b, r][j] = rec.ids[r, j]
            self.run[t + 1, b] = run

    @ti.func
    def _stage_state(self, t, stage: ti.template(), b, p):
        """Positions and velocities at which RK4 stage `stage` evaluates point p."""
        xs, vs = self.x[t, b, p], self.v[t, b, p]
        if ti.static(stage > 0):
            xs, vs = self.xs[t, stage - 1, b, p], self.vs[t, stage - 1, b, p]
        return xs, vs

    # Phase order of a substep (EvoGym's): contact forces, rest lengths, RK4 (per stage: spring
    # forces, then points), soft length clamp, rigid clamp, true velocity and instability. It is
    # written twice, in substep.recorded_substep (fast driver) and DiffSimulator._substep (autodiff
    # driver), because Taichi cannot share it: the fast driver runs a robot's phases as serial
    # loops on robot-local structs inside one parallel loop over robots (runtime RK4 stage loop,
    # early exit on instability), while reverse-mode autodiff needs every phase as its own
    # top-level loop of a kernel over time-indexed global fields (each element written once per
    # loop), and one ti.func cannot be both. The formulas are shared (formulas.py); the order is
    # guarded by tests/test_grad.py::test_forward_equals_forward_driver_bit_for_bit.
    @ti.kernel
    def _substep(self, t: ti.i32):
        """One substep, slot t -> t + 1, in EvoGym's order; each loop is one phase."""
        terrain = ti.static(self.terrain_fields)
        # contact forces of the recorded contacts, summed in the forward driver's order
        ti.loop_config(serialize=self.serial)
        for b in range(self.n):
            for r in range(self.max_contacts):
                if r < self.n_rec[t, b]:
                    self._contact(t, b, self.rec[t, b, r], terrain)
        # rest lengths relax towards their goals
        ti.loop_config(serialize=self.serial)
        for b, s in ti.ndrange(self.n, self.dims[1]):
            if s < self.counts[b, 1]:
                u = self.x[t, b, self.spring_i[b, s, 0]] - self.x[t, b, self.spring_i[b, s, 1]]
                d = ti.sqrt(u[0] * u[0] + u[1] * u[1])
                self.length[t, b, s] = d
                self.rest[t, b, s] = relaxed_rest_length(d, self.goal[b, s])
        # RK4: spring forces at the stage positions (summed in spring order), then the stage
        for stage in ti.static(range(STAGES)):
            ti.loop_config(serialize=self.serial)
            for b in range(self.n):
                for s in range(self.dims[1]):
                    if s < self.counts[b, 1]:
                        self._spring(t, stage, b, s)
            ti.loop_config(serialize=self.serial)
            for b, p in ti.ndrange(self.n, self.dims[0]):
                if p < self.counts[b, 0]:
                    self._stage(t, stage, b, p)
        # length clamps: all springs at once ...
        ti.loop_config(serialize=self.serial)
        for b, s in ti.ndrange(self.n, self.dims[1]):
            if s < self.counts[b, 1]:
                u = self.x_rk[t, b, self.spring_i[b, s, 0]] - self.x_rk[t, b, self.spring_i[b, s, 1]]
                corr, active = clamp_correction(u, ti.sqrt(u[0] * u[0] + u[1] * u[1]), self.spring_f[b, s, 0],
                                                c.SOFT_CLAMP_LO, c.SOFT_CLAMP_HI, True)
                self.corr[t, b, s] = corr * c.SOFT_CLAMP_GAIN
                if active:
                    self.soft_any[t, b] = 1
        ti.loop_config(serialize=self.serial)
        for b, p in ti.ndrange(self.n, self.dims[0]):
            if p < self.counts[b, 0]:
                self.x_soft[t, b, p] += self.x_rk[t, b, p]
        ti.loop_config(serialize=self.serial)
        for b in range(self.n):
            for s in range(self.dims[1]):
                if s < self.counts[b, 1] and self.soft_any[t, b] > 0:
                    self.x_soft[t, b, self.spring_i[b, s, 0]] += -self.corr[t, b, s]
        ti.loop_config(serialize=self.serial)
        for b in range(self.n):
            for s in range(self.dims[1]):
                if s < self.counts[b, 1] and self.soft_any[t, b] > 0:
                    self.x_soft[t, b, self.spring_i[b, s, 1]] += self.corr[t, b, s]
        # ... then rigid sides in sequence, each step in its own slot
        ti.loop_config(serialize=self.serial)
        for b in range(self.n):
            for i in range(self.rigid.shape[1]):
                if i < self.counts[b, 3]:
                    self._rigid_step(t, b, i)
        # new positions and true velocities; a stopped robot keeps its state
        ti.loop_config(serialize=self.serial)
        for b, p in ti.ndrange(self.n, self.dims[0]):
            if p < self.counts[b, 0]:
                x_new = self.x_soft[t, b, p]
                slot = self.chain_last[b, p]
                if slot >= 0:
                    x_new = self.rig[t, b, slot // 2, slot % 2]
                if self.held[b, p] > 0:                # EvoGym's fixed points never move
                    x_new = self.x[t, b, p]
                if self.run[t, b] > 0:
                    self.x[t + 1, b, p] = x_new
                    self.vt[t + 1, b, p] = (x_new - self.x[t, b, p]) / c.DT
                else:
                    self.x[t + 1, b, p] = self.x[t, b, p]
                    self.vt[t + 1, b, p] = self.vt[t, b, p]

    @ti.func
    def _stage(self, t, stage: ti.template(), b, p):
        """RK4 stage `stage` of point p: k = dt * (v, a), running sum (((k1 + 2 k2) + 2 k3) + k4),
        next stage's state; the last stage gives the unclamped positions and the velocities."""
        xs, vs = self._stage_state(t, stage, b, p)
        accel = point_force(self.force[t, stage, b, p], vs, self.contact[t, b, p], xs[1])
        kx, kv = vs * c.DT, accel * c.DT
        sx, sv = kx, kv
        if ti.static(stage > 0):
            weight = 2.0 if ti.static(stage < 3) else 1.0
            sx = self.sum_x[t, stage - 1, b, p] + weight * kx
            sv = self.sum_v[t, stage - 1, b, p] + weight * kv
        if ti.static(stage < 3):
            half = 0.5 if ti.static(stage < 2) else 1.0
            self.sum_x[t, stage, b, p], self.sum_v[t, stage, b, p] = sx, sv
            self.xs[t, stage, b, p] = self.x[t, b, p] + kx * half
            self.vs[t, stage, b, p] = self.v[t, b, p] + kv * half
        else:
            self.x_rk[t, b, p] = self.x[t, b, p] + sx / 6.0
            v_new = self.v[t, b, p]
            if self.run[t, b] > 0:
                v_new = self.v[t, b, p] + sv / 6.0
            if self.held[b, p] > 0:                    # as substep.hold_fixed_points
                self.x_rk[t, b, p] = self.x[t, b, p]
                v_new = ti.Vector([0.0, 0.0])
            self.v[t + 1, b, p] = v_new

    @ti.func
    def _contact(self, t, b, ids, terrain: ti.template()):
        """Add one recorded contact's forces (see `substep.record_contact` for `ids`). A terrain
        corner or side reads its place from the terrain (as the forward driver does), and its
        points that are soft terrain's fixed points take their share of the forces."""
        zero = ti.Vector([0.0, 0.0])
        p, ia, ib, repeat = ids[0], ids[2], ids[3], ids[5]
        xp, vp = zero, zero
        if p >= 0:
            xp, vp = self.x[t, b, p], self.vt[t, b, p]
        if ids[1] >= 0:
            xp = terrain_corner(terrain, ids[1] // 4, ids[1] % 4)
        ea, eb, va, vb = zero, zero, zero, zero
        if ids[4] >= 0:
            ea, eb, _surface, _ka, _kb = terrain_side(terrain, ids[4] // 4, ids[4] % 4)
        else:
            ea, eb = self.x[t, b, ia], self.x[t, b, ib]
        if ia >= 0:
            va = self.vt[t, b, ia]
        if ib >= 0:
            vb = self.vt[t, b, ib]
        to_p, to_a, to_b, fr = contact_forces(xp, vp, ea, eb, va, vb, line_distance(xp, ea, eb))
        for rep in ti.static(range(2)):
            if rep < repeat:
                if p >= 0:
                    self.contact[t, b, p] += to_p
                if ia >= 0:
                    self.contact[t, b, ia] += -to_a
                if ib >= 0:
                    self.contact[t, b, ib] += -to_b
                if p >= 0:
                    self.contact[t, b, p] += fr
                if ia >= 0:
                    self.contact[t, b, ia] += -fr / 2.0
                if ib >= 0:
                    self.contact[t, b, ib] += -fr / 2.0

    @ti.func
    def _spring(self, t, stage: ti.template(), b, s):
        """Accumulate spring s's force at RK4 stage `stage` into its endpoints."""
        ia, ib = self.spring_i[b, s, 0], self.spring_i[b, s, 1]
        xa, _va = self._stage_state(t, stage, b, ia)
        xb, _vb = self._stage_state(t, stage, b, ib)
        u = xa - xb
        d = self.length[t, b, s]
        if ti.static(stage > 0):
            d = ti.sqrt(u[0] * u[0] + u[1] * u[1])
        f = spring_force(u, d, self.rest[t, b, s], self.spring_f[b, s, 1])
        self.force[t, stage, b, ia] += -f
        self.force[t, stage, b, ib] += f

    @ti.func
    def _rigid_step(self, t, b, i):
        """Step i of the sequential rigid-side clamp, written to its own two slots."""
        s = self.rigid[b, i]
        xa = self._chain_read(t, b, i, 0, self.spring_i[b, s, 0])
        xb = self._chain_read(t, b, i, 1, self.spring_i[b, s, 1])
        u = xa - xb
        corr, active = clamp_correction(u, ti.sqrt(u[0] * u[0] + u[1] * u[1]), self.spring_f[b, s, 0],
                                        c.RIGID_CLAMP_LO, c.RIGID_CLAMP_HI, False)
        if active:
            corr = corr * c.RIGID_CLAMP_GAIN
            xa, xb = xa + (-corr), xb + corr
        self.rig[t, b, i, 0], self.rig[t, b, i, 1] = xa, xb

    @ti.func
    def _chain_read(self, t, b, i, j, point):
        """Latest position of endpoint j of rigid step i (soft-clamped, or an earlier step's)."""
        value = self.x_soft[t, b, point]
        slot = self.chain_src[b, i, j]
        if slot >= 0:
            value = self.rig[t, b, slot // 2, slot % 2]
        return value

    @ti.kernel
    def _seed_loss(self):
        ti.loop_config(serialize=self.serial)
        for r, b, p in ti.ndrange(self.env_steps, self.n, self.dims[0]):
            self.loss[None] += self.seed_x[r, b, p].dot(self.x[(r + 1) * c.SUBSTEPS, b, p])
        ti.loop_config(serialize=self.serial)
        for b, p in ti.ndrange(self.n, self.dims[0]):
            self.loss[None] += (self.seed_v[b, p].dot(self.v[self.n_substeps, b, p])
                                + self.seed_vt[b, p].dot(self.vt[self.n_substeps, b, p]))
