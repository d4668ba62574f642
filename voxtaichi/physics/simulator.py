"""Batched EvoGym physics: many robots of different bodies stepped in parallel by Taichi.

One kernel call advances every running robot by whole env steps (30 substeps each); robots are
independent (one parallel loop over robots, substeps serial inside), so a robot's trajectory
never depends on its batch neighbours. No reward, observation or termination logic lives here.
"""


import numpy as np
import taichi as ti

from voxtaichi import runtime
from voxtaichi.bodies import Bodies
from voxtaichi.physics import constants as c
from voxtaichi.physics.formulas import (
    boxes_overlap, clamp_correction, contact_forces, line_distance, point_force,
    point_in_voxel, relaxed_rest_length, segments_intersect, spring_force, voxel_box)

RUNNING, UNSTABLE, STOPPED = 0, 1, 2

# Sides (top, right, bottom, left) meeting at each corner (TL, TR, BR, BL).
_CORNER_SIDES = ((0, 3), (0, 1), (2, 1), (2, 3))


@ti.func
def _ground_corner(g, k):
    """Corner k (TL, TR, BR, BL) of ground cell g, computed as EvoGym computes it."""
    col = g + (1 if k == 1 or k == 2 else 0)
    y = 0.1 - (1.0 if k >= 2 else 0.0) * c.VOXEL_SIZE
    return ti.Vector([0.0 + ti.cast(col, float) * c.VOXEL_SIZE, y])


@ti.data_oriented
class Simulator:
    """EvoGym Walker-v0 physics for a padded batch of up to `n_robots` robots.

    Fields are sized once (kernels compile per instance); `load` swaps in new bodies.

    Args:
        n_robots, max_points, max_springs, max_voxels: capacity of the batch.
        precision: "f64" (default; EvoGym parity) or "f32".
        arch: Taichi arch name: "cpu" (default), "cuda", "vulkan", "metal".
        max_steps_per_call: most env steps one `step` call may record.
        max_actions: most actuators per robot.
    """

    def __init__(self, n_robots: int, max_points: int, max_springs: int, max_voxels: int,
                 precision: str = "f64", arch: str = "cpu", max_steps_per_call: int = 5,
                 max_actions: int = 9):
        self.generation = runtime.ensure(arch, precision)
        self.precision, self.arch = precision, arch
        real = runtime.real_type(precision)
        self.np_real = np.float64 if precision == "f64" else np.float32
        n, n_pts, n_spr, n_vox = n_robots, max_points, max_springs, max_voxels
        self.n, self.dims = n, (n_pts, n_spr, n_vox)
        self.max_steps_per_call, self.n_actions = max_steps_per_call, max_actions
        self.n_loaded = 0
        vec2 = ti.types.vector(2, real)
        ivec4 = ti.types.vector(4, ti.i32)

        # static description
        self.n_points = ti.field(ti.i32, n)
        self.n_springs = ti.field(ti.i32, n)
        self.n_surface = ti.field(ti.i32, n)
        self.n_rigid = ti.field(ti.i32, n)
        self.spring_a = ti.field(ti.i32, (n, n_spr))
        self.spring_b = ti.field(ti.i32, (n, n_spr))
        self.rest0 = ti.field(real, (n, n_spr))
        self.stiffness = ti.field(real, (n, n_spr))
        self.spring_act = ti.Vector.field(2, ti.i32, (n, n_spr))
        self.corners = ivec4.field(shape=(n, n_vox))
        self.sides = ivec4.field(shape=(n, n_vox))
        self.surface_side = ivec4.field(shape=(n, n_vox))
        self.cell = ti.Vector.field(2, ti.i32, (n, n_vox))
        self.surface_voxel = ti.field(ti.i32, (n, n_vox))
        self.rigid_side = ti.field(ti.i32, (n, 4 * n_vox))
        self.initial = vec2.field(shape=(n, n_pts))
        # dynamic state
        self.pos = vec2.field(shape=(n, n_pts))
        self.vel = vec2.field(shape=(n, n_pts))
        self.pos_prev = vec2.field(shape=(n, n_pts))
        self.vel_true = vec2.field(shape=(n, n_pts))
        self.stored_pos = vec2.field(shape=(n, n_pts))
        self.stored_vel = vec2.field(shape=(n, n_pts))
        self.rest = ti.field(real, (n, n_spr))
        self.goal = ti.field(real, (n, n_spr))
        self.status = ti.field(ti.i32, n)
        self.time = ti.field(ti.i32, n)
        self.action = ti.field(real, (n, self.n_actions))
        self.history = vec2.field(shape=(n, max_steps_per_call, n_pts))
        # per-substep scratch
        self.contact = vec2.field(shape=(n, n_pts))
        self.force = vec2.field(shape=(n, n_pts))
        self.start_pos = vec2.field(shape=(n, n_pts))
        self.start_vel = vec2.field(shape=(n, n_pts))
        self.stage_pos = vec2.field(shape=(n, n_pts))
        self.stage_vel = vec2.field(shape=(n, n_pts))
        self.sum_pos = vec2.field(shape=(n, n_pts))
        self.sum_vel = vec2.field(shape=(n, n_pts))
        self.spring_vec = vec2.field(shape=(n, n_spr))
        self.box = ti.Vector.field(4, real, (n, n_vox))


    @classmethod
    def for_bodies(cls, bodies: Bodies, **kwargs) -> "Simulator":
        """A simulator sized exactly for `bodies`, loaded and reset."""
        sim = cls(bodies.size, bodies.max_points, bodies.max_springs, bodies.max_voxels,
                  max_actions=max(1, int(bodies.n_actuators.max())), **kwargs)
        sim.load(bodies)
        return sim

    # ------------------------------------------------------------------ host side
    def _check_live(self):
        if runtime.generation != self.generation:
            raise RuntimeError("this Simulator's Taichi runtime was re-initialised (another "
                               "precision or arch was requested since); create a new Simulator")

    def load(self, bodies: Bodies):
        """Put `bodies` in slots 0..len-1 (slots beyond hold no robot) and reset."""
        self._check_live()
        n_pts, n_spr, n_vox = self.dims
        if bodies.size > self.n or bodies.max_points > n_pts or bodies.max_springs > n_spr \
                or bodies.max_voxels > n_vox or int(bodies.n_actuators.max()) > self.n_actions:
            raise ValueError(f"bodies do not fit this simulator: {bodies.size} robots of up to "
                             f"{bodies.max_points} points (capacity {self.n} x {n_pts})")

        def fit(a, width, fill=0):
            out = np.full((self.n, width) + a.shape[2:], fill, dtype=a.dtype)
            out[:a.shape[0], :a.shape[1]] = a
            return out

        def count(a):
            out = np.zeros(self.n, np.int32)
            out[:len(a)] = a
            return out

        self.bodies, self.n_loaded = bodies, bodies.size
        self.n_points.from_numpy(count(bodies.n_points))
        self.n_springs.from_numpy(count(bodies.n_springs))
        self.n_surface.from_numpy(count(bodies.n_surface))
        self.n_rigid.from_numpy(count(bodies.n_rigid_sides))
        self.spring_a.from_numpy(fit(np.ascontiguousarray(bodies.spring_ends[..., 0]), n_spr))
        self.spring_b.from_numpy(fit(np.ascontiguousarray(bodies.spring_ends[..., 1]), n_spr))
        self.rest0.from_numpy(fit(bodies.rest_lengths, n_spr, 1.0).astype(self.np_real))
        self.stiffness.from_numpy(fit(bodies.stiffness, n_spr).astype(self.np_real))
        self.spring_act.from_numpy(fit(bodies.spring_actuators, n_spr, -1))
        self.corners.from_numpy(fit(bodies.voxel_corners, n_vox))
        self.sides.from_numpy(fit(bodies.voxel_sides, n_vox))
        self.surface_side.from_numpy(fit(bodies.voxel_surface.astype(np.int32), n_vox))
        self.cell.from_numpy(fit(bodies.voxel_cells, n_vox))
        self.surface_voxel.from_numpy(fit(bodies.surface_voxels, n_vox))
        self.rigid_side.from_numpy(fit(bodies.rigid_sides, 4 * n_vox))
        self.initial.from_numpy(fit(bodies.positions, n_pts).astype(self.np_real))
        self.reset()

    def reset(self):
        """Restore every robot to its initial state (EvoGym's reset is complete)."""
        self._check_live()
        self._reset()

    def set_actions(self, actions: np.ndarray):
        """Set each robot's actuator actions, float [N, A] in row-major actuator order.

        Entries past a robot's actuator count are ignored; values are clipped to [0.6, 1.6]
        when applied, as EvoGym does.
        """
        self._check_live()
        actions = np.asarray(actions, dtype=np.float64)
        if actions.ndim != 2 or actions.shape[0] != self.n_loaded or actions.shape[1] > self.n_actions:
            raise ValueError(f"actions must have shape ({self.n_loaded}, <= {self.n_actions}), "
                             f"got {actions.shape}")
        full = np.zeros((self.n, self.n_actions), dtype=self.np_real)
        full[:actions.shape[0], :actions.shape[1]] = actions
        self.action.from_numpy(full)

    def step(self, n_env_steps: int = 1) -> np.ndarray:
        """Advance every running robot by `n_env_steps` env steps under the current actions.

        Returns:
            float [N, n_env_steps, P, 2]: each robot's stored point positions after each env
            step (a robot that went unstable or was stopped repeats its last stored state).
        """
        self._check_live()
        if not 1 <= n_env_steps <= self.max_steps_per_call:
            raise ValueError(f"n_env_steps must be in 1..{self.max_steps_per_call}, got {n_env_steps}")
        self._advance(n_env_steps)
        return self.history.to_numpy()[:self.n_loaded, :n_env_steps]

    def stop(self, mask: np.ndarray):
        """Freeze the robots where `mask` is true (a task ended their episode)."""
        status = self.status.to_numpy()
        stop = np.zeros(self.n, bool)
        stop[:self.n_loaded] = np.asarray(mask, dtype=bool)
        status[stop & (status == RUNNING)] = STOPPED
        self.status.from_numpy(status)

    def stored(self) -> tuple[np.ndarray, np.ndarray]:
        """(positions, velocities) float [N, P, 2] as EvoGym stores them after each env step."""
        m = self.n_loaded
        return self.stored_pos.to_numpy()[:m], self.stored_vel.to_numpy()[:m]

    def status_and_time(self) -> tuple[np.ndarray, np.ndarray]:
        """Per robot: status (RUNNING, UNSTABLE, STOPPED) and env steps completed."""
        m = self.n_loaded
        return self.status.to_numpy()[:m], self.time.to_numpy()[:m]

    def get_state(self) -> dict:
        """The stored state (what EvoGym reports) plus the internal substep state."""
        self._check_live()
        return dict(pos=self.stored_pos.to_numpy(), vel=self.stored_vel.to_numpy(),
                    sim_pos=self.pos.to_numpy(), sim_vel=self.vel.to_numpy(),
                    pos_prev=self.pos_prev.to_numpy(), vel_true=self.vel_true.to_numpy(),
                    rest=self.rest.to_numpy(), goal=self.goal.to_numpy(),
                    status=self.status.to_numpy(), time=self.time.to_numpy())

    def set_state(self, state: dict):
        """Restore a state returned by `get_state`."""
        self._check_live()
        for name, f in (("pos", self.stored_pos), ("vel", self.stored_vel), ("sim_pos", self.pos),
                        ("sim_vel", self.vel), ("pos_prev", self.pos_prev),
                        ("vel_true", self.vel_true), ("rest", self.rest), ("goal", self.goal),
                        ("status", self.status), ("time", self.time)):
            f.from_numpy(np.asarray(state[name]))

    # ------------------------------------------------------------------ kernels
    @ti.kernel
    def _reset(self):
        for b, p in self.pos:
            self.pos[b, p] = self.initial[b, p]
            self.vel[b, p] = ti.Vector([0.0, 0.0])
            self.pos_prev[b, p] = self.initial[b, p]
            self.vel_true[b, p] = ti.Vector([0.0, 0.0])
            self.stored_pos[b, p] = self.initial[b, p]
            self.stored_vel[b, p] = ti.Vector([0.0, 0.0])
        for b, s in self.rest:
            self.rest[b, s] = self.rest0[b, s]
            self.goal[b, s] = self.rest0[b, s]
        for b in self.status:
            self.status[b] = RUNNING if self.n_points[b] > 0 else STOPPED
            self.time[b] = 0

    @ti.kernel
    def _advance(self, n_env_steps: ti.i32):
        for b in range(self.n):
            if self.status[b] == RUNNING:
                self._apply_actions(b)
            for k in range(n_env_steps):
                if self.status[b] == RUNNING:
                    for _ in range(c.SUBSTEPS):
                        if self._substep(b):
                            self.status[b] = UNSTABLE
                            break
                    if self.status[b] == RUNNING:
                        self.time[b] += 1
                        for p in range(self.n_points[b]):
                            self.stored_pos[b, p] = self.pos[b, p]
                            self.stored_vel[b, p] = self.vel[b, p]
                for p in range(self.n_points[b]):
                    self.history[b, k, p] = self.stored_pos[b, p]

    @ti.func
    def _apply_actions(self, b):
        """Goal lengths of actuated sides: mean clipped action (in actuator order) x rest."""
        for s in range(self.n_springs[b]):
            acts = self.spring_act[b, s]
            if acts[0] >= 0:
                total = 0.0
                count = 0
                for j in ti.static(range(2)):
                    if acts[j] >= 0:
                        total += ti.min(ti.max(self.action[b, acts[j]], c.ACTION_LOW), c.ACTION_HIGH)
                        count += 1
                self.goal[b, s] = total * (self.rest0[b, s] / count)

    @ti.func
    def _substep(self, b) -> bool:
        crowded = self._collide(b)
        for s in range(self.n_springs[b]):
            u = self.pos[b, self.spring_a[b, s]] - self.pos[b, self.spring_b[b, s]]
            d = ti.sqrt(u[0] * u[0] + u[1] * u[1])
            self.rest[b, s] = relaxed_rest_length(d, self.goal[b, s])
        self._integrate(b)
        self._clamp_lengths(b)
        finite = True
        for p in range(self.n_points[b]):
            x = self.pos[b, p]
            self.vel_true[b, p] = (x - self.pos_prev[b, p]) / c.DT
            self.pos_prev[b, p] = x
            v = self.vel[b, p]
            if not (ti.abs(x[0]) < 1e30 and ti.abs(x[1]) < 1e30 and ti.abs(v[0]) < 1e30
                    and ti.abs(v[1]) < 1e30):
                finite = False
        return crowded or not finite

    # -------------------------------------------------------------- RK4
    @ti.func
    def _accelerations(self, b):
        """force[b, :] = acceleration at the stage state (stage_pos, stage_vel)."""
        for s in range(self.n_springs[b]):
            self.spring_vec[b, s] = spring_force(self.stage_pos[b, self.spring_a[b, s]],
                                                 self.stage_pos[b, self.spring_b[b, s]],
                                                 self.rest[b, s], self.stiffness[b, s])
        for p in range(self.n_points[b]):
            self.force[b, p] = ti.Vector([0.0, 0.0])
        for s in range(self.n_springs[b]):
            self.force[b, self.spring_a[b, s]] -= self.spring_vec[b, s]
        for s in range(self.n_springs[b]):
            self.force[b, self.spring_b[b, s]] += self.spring_vec[b, s]
        for p in range(self.n_points[b]):
            self.force[b, p] = point_force(self.force[b, p], self.stage_vel[b, p],
                                           self.contact[b, p], self.stage_pos[b, p][1])

    @ti.func
    def _integrate(self, b):
        for p in range(self.n_points[b]):
            self.start_pos[b, p] = self.pos[b, p]
            self.start_vel[b, p] = self.vel[b, p]
            self.stage_pos[b, p] = self.pos[b, p]
            self.stage_vel[b, p] = self.vel[b, p]
            self.sum_pos[b, p] = ti.Vector([0.0, 0.0])
            self.sum_vel[b, p] = ti.Vector([0.0, 0.0])
        for stage in ti.static(range(4)):
            self._accelerations(b)
            weight = 2.0 if stage == 1 or stage == 2 else 1.0
            for p in range(self.n_points[b]):
                kp = self.stage_vel[b, p] * c.DT
                kv = self.force[b, p] * c.DT
                if ti.static(stage == 0):
                    self.sum_pos[b, p] = kp
                    self.sum_vel[b, p] = kv
                else:
                    self.sum_pos[b, p] = self.sum_pos[b, p] + weight * kp
                    self.sum_vel[b, p] = self.sum_vel[b, p] + weight * kv
                if ti.static(stage < 2):
                    self.stage_pos[b, p] = self.start_pos[b, p] + kp * 0.5
                    self.stage_vel[b, p] = self.start_vel[b, p] + kv * 0.5
                elif ti.static(stage == 2):
                    self.stage_pos[b, p] = self.start_pos[b, p] + kp
                    self.stage_vel[b, p] = self.start_vel[b, p] + kv
        for p in range(self.n_points[b]):
            self.pos[b, p] = self.start_pos[b, p] + self.sum_pos[b, p] / 6.0
            self.vel[b, p] = self.start_vel[b, p] + self.sum_vel[b, p] / 6.0

    # -------------------------------------------------------------- length clamps
    @ti.func
    def _clamp_lengths(self, b):
        any_active = False
        for s in range(self.n_springs[b]):
            pa, pb = self.pos[b, self.spring_a[b, s]], self.pos[b, self.spring_b[b, s]]
            u = pa - pb
            d = ti.sqrt(u[0] * u[0] + u[1] * u[1])
            corr, active = clamp_correction(u, d, self.rest0[b, s], c.SOFT_CLAMP_LO,
                                            c.SOFT_CLAMP_HI, True)
            self.spring_vec[b, s] = corr * c.SOFT_CLAMP_GAIN
            if active:
                any_active = True
        if any_active:
            for s in range(self.n_springs[b]):
                self.pos[b, self.spring_a[b, s]] -= self.spring_vec[b, s]
            for s in range(self.n_springs[b]):
                self.pos[b, self.spring_b[b, s]] += self.spring_vec[b, s]
        for i in range(self.n_rigid[b]):
            s = self.rigid_side[b, i]
            ia, ib = self.spring_a[b, s], self.spring_b[b, s]
            u = self.pos[b, ia] - self.pos[b, ib]
            d = ti.sqrt(u[0] * u[0] + u[1] * u[1])
            corr, active = clamp_correction(u, d, self.rest0[b, s], c.RIGID_CLAMP_LO,
                                            c.RIGID_CLAMP_HI, False)
            if active:
                corr = corr * c.RIGID_CLAMP_GAIN
                self.pos[b, ia] -= corr
                self.pos[b, ib] += corr

    # -------------------------------------------------------------- contacts
    @ti.func
    def _collide(self, b) -> bool:
        """Contact forces of this substep into contact[b, :]; returns EvoGym's crowding test
        (more overlapping non-neighbouring surface-voxel pairs than surface voxels)."""
        n_surf = self.n_surface[b]
        for p in range(self.n_points[b]):
            self.contact[b, p] = ti.Vector([0.0, 0.0])
        for i in range(n_surf):
            q = self.corners[b, self.surface_voxel[b, i]]
            self.box[b, i] = voxel_box(self.pos[b, q[0]], self.pos[b, q[1]], self.pos[b, q[2]],
                                       self.pos[b, q[3]])
        crowding = 0
        for i in range(n_surf):
            vi = self.surface_voxel[b, i]
            for j in range(n_surf):
                if i != j and boxes_overlap(self.box[b, i], self.box[b, j]):
                    vj = self.surface_voxel[b, j]
                    gap = ti.abs(self.cell[b, vi] - self.cell[b, vj])
                    if gap[0] >= 2 or gap[1] >= 2:
                        crowding += 1
                    self._voxel_pair(b, vi, vj)
        self._ground_contacts(b)
        return crowding > n_surf

    @ti.func
    def _voxel_pair(self, b, vi, vj):
        """Corners of robot voxel vi inside robot voxel vj (self contacts count twice)."""
        qi, qj = self.corners[b, vi], self.corners[b, vj]
        for k in ti.static(range(4)):
            p = qi[k]
            if p != qj[0] and p != qj[1] and p != qj[2] and p != qj[3]:
                x = self.pos[b, p]
                if point_in_voxel(x, self.pos[b, qj[0]], self.pos[b, qj[1]], self.pos[b, qj[2]],
                                  self.pos[b, qj[3]]):
                    s1, s2 = self.sides[b, vi][_CORNER_SIDES[k][0]], self.sides[b, vi][_CORNER_SIDES[k][1]]
                    self._contact_robot_edge(b, x, self.vel_true[b, p], p,
                                             self.pos[b, self.spring_a[b, s1]],
                                             self.pos[b, self.spring_b[b, s1]],
                                             self.pos[b, self.spring_a[b, s2]],
                                             self.pos[b, self.spring_b[b, s2]], vj, 2)

    @ti.func
    def _contact_robot_edge(self, b, x, v, p, m1a, m1b, m2a, m2b, vj, repeat: ti.template()):
        """Point x (robot point p, or p < 0 for a ground point) against robot voxel vj, whose
        surface sides crossing the main edges (m1a->m1b, m2a->m2b) are the candidates."""
        best = -1
        best_d = 0.0
        sides, surf = self.sides[b, vj], self.surface_side[b, vj]
        for e in ti.static(range(4)):
            if surf[e]:
                s = sides[e]
                a2, b2 = self.pos[b, self.spring_a[b, s]], self.pos[b, self.spring_b[b, s]]
                if segments_intersect(m1a, m1b, a2, b2) or segments_intersect(m2a, m2b, a2, b2):
                    d = line_distance(x, a2, b2)
                    if best < 0 or d < best_d:
                        best, best_d = s, d
        if best >= 0:
            ia, ib = self.spring_a[b, best], self.spring_b[b, best]
            to_p, to_a, to_b, fr = contact_forces(x, v, self.pos[b, ia], self.pos[b, ib],
                                                  self.vel_true[b, ia], self.vel_true[b, ib],
                                                  best_d)
            for _ in ti.static(range(repeat)):
                if p >= 0:
                    self.contact[b, p] += to_p
                self.contact[b, ia] -= to_a
                self.contact[b, ib] -= to_b
                if p >= 0:
                    self.contact[b, p] += fr
                self.contact[b, ia] -= fr / 2.0
                self.contact[b, ib] -= fr / 2.0

    @ti.func
    def _ground_contacts(self, b):
        """Robot surface voxels against the ground cells their boxes overlap (both directions)."""
        for i in range(self.n_surface[b]):
            box = self.box[b, i]
            if box[1] <= 0.1 and box[3] >= 0.0 and box[2] >= 0.0 and box[0] <= c.GROUND_CELLS * c.VOXEL_SIZE:
                g_lo = ti.max(ti.cast(ti.floor(box[0] / c.VOXEL_SIZE), ti.i32) - 1, 0)
                g_hi = ti.min(ti.cast(ti.floor(box[2] / c.VOXEL_SIZE), ti.i32) + 1, c.GROUND_CELLS - 1)
                vi = self.surface_voxel[b, i]
                for g in range(g_lo, g_hi + 1):
                    gtl, gtr = _ground_corner(g, 0), _ground_corner(g, 1)
                    gbr, gbl = _ground_corner(g, 2), _ground_corner(g, 3)
                    if boxes_overlap(box, ti.Vector([gtl[0], gbl[1], gtr[0], gtl[1]])):
                        self._robot_in_ground(b, vi, g, gtl, gtr, gbr, gbl)
                        self._ground_in_robot(b, vi, g, gtl, gtr, gbr, gbl)

    @ti.func
    def _robot_in_ground(self, b, vi, g, gtl, gtr, gbr, gbl):
        q = self.corners[b, vi]
        for k in ti.static(range(4)):
            p = q[k]
            x = self.pos[b, p]
            if point_in_voxel(x, gtl, gtr, gbr, gbl):
                s1, s2 = self.sides[b, vi][_CORNER_SIDES[k][0]], self.sides[b, vi][_CORNER_SIDES[k][1]]
                m1a, m1b = self.pos[b, self.spring_a[b, s1]], self.pos[b, self.spring_b[b, s1]]
                m2a, m2b = self.pos[b, self.spring_a[b, s2]], self.pos[b, self.spring_b[b, s2]]
                best_a, best_b = gtl, gtr
                found = False
                best_d = 0.0
                # ground sides in order top, right, bottom, left (surface ones only)
                for e in ti.static(range(4)):
                    is_surface = True
                    ea, eb = gtl, gtr
                    if ti.static(e == 1):
                        ea, eb = gtr, gbr
                        is_surface = g == c.GROUND_CELLS - 1
                    elif ti.static(e == 2):
                        ea, eb = gbr, gbl
                    elif ti.static(e == 3):
                        ea, eb = gbl, gtl
                        is_surface = g == 0
                    if is_surface:
                        if segments_intersect(m1a, m1b, ea, eb) or segments_intersect(m2a, m2b, ea, eb):
                            d = line_distance(x, ea, eb)
                            if not found or d < best_d:
                                found, best_d, best_a, best_b = True, d, ea, eb
                if found:
                    zero = ti.Vector([0.0, 0.0])
                    to_p, _, _, fr = contact_forces(x, self.vel_true[b, p], best_a, best_b, zero,
                                                    zero, best_d)
                    self.contact[b, p] += to_p
                    self.contact[b, p] += fr

    @ti.func
    def _ground_in_robot(self, b, vi, g, gtl, gtr, gbr, gbl):
        q = self.corners[b, vi]
        tl, tr = self.pos[b, q[0]], self.pos[b, q[1]]
        br, bl = self.pos[b, q[2]], self.pos[b, q[3]]
        zero = ti.Vector([0.0, 0.0])
        for k in ti.static(range(4)):
            x = gtl
            if ti.static(k == 1):
                x = gtr
            elif ti.static(k == 2):
                x = gbr
            elif ti.static(k == 3):
                x = gbl
            if point_in_voxel(x, tl, tr, br, bl):
                # main edges of the ground cell at this corner, in the ground's orientation
                top_a, top_b = gtl, gtr
                bot_a, bot_b = gbr, gbl
                right_a, right_b = gtr, gbr
                left_a, left_b = gtl, gbl
                if g == 0:
                    left_a, left_b = gbl, gtl
                m1a, m1b, m2a, m2b = top_a, top_b, left_a, left_b
                if ti.static(k == 1):
                    m1a, m1b, m2a, m2b = top_a, top_b, right_a, right_b
                elif ti.static(k == 2):
                    m1a, m1b, m2a, m2b = bot_a, bot_b, right_a, right_b
                elif ti.static(k == 3):
                    m1a, m1b, m2a, m2b = bot_a, bot_b, left_a, left_b
                self._contact_robot_edge(b, x, zero, -1, m1a, m1b, m2a, m2b, vi, 1)
