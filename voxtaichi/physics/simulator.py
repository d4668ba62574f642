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
from voxtaichi.physics.layout import LocalLayout
from voxtaichi.physics.substep import apply_actions, substep

RUNNING, UNSTABLE, STOPPED = 0, 1, 2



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
        self.layout = LocalLayout(n_pts, n_spr, n_vox, real)
        vec2 = ti.types.vector(2, real)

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
        self.corners = ti.field(ti.i32, (n, n_vox, 4))
        self.sides = ti.field(ti.i32, (n, n_vox, 4))
        self.surface_side = ti.field(ti.i32, (n, n_vox, 4))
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
        self.action = ti.field(real, (n, max_steps_per_call, self.n_actions))
        self.history = vec2.field(shape=(n, max_steps_per_call, n_pts))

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
        self._advance(n_env_steps, action_repeat or n_env_steps)
        return self.history.to_numpy()[:self.n_loaded, :n_env_steps]

    def stop(self, mask: np.ndarray):
        """Freeze the robots where `mask` is true (a task ended their episode)."""
        status = self.status.to_numpy()
        stop = np.zeros(self.n, bool)
        stop[:self.n_loaded] = np.asarray(mask, dtype=bool)
        status[stop & (status == RUNNING)] = STOPPED
        self.status.from_numpy(status)

    def stored(self) -> tuple[np.ndarray, np.ndarray]:
        """(positions, velocities) float [N, P, 2] as EvoGym stores them after each env step
        (P: this simulator's point capacity; entries past a robot's point count are padding)."""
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

    @ti.func
    def _load_body(self, b, body: ti.template()):
        body.n_points, body.n_springs = self.n_points[b], self.n_springs[b]
        body.n_surface, body.n_rigid = self.n_surface[b], self.n_rigid[b]
        for s in range(body.n_springs):
            body.a[s], body.b[s] = self.spring_a[b, s], self.spring_b[b, s]
            body.rest0[s], body.k[s] = self.rest0[b, s], self.stiffness[b, s]
            body.act[s, 0], body.act[s, 1] = self.spring_act[b, s][0], self.spring_act[b, s][1]
        for v in range(self.dims[2]):
            for j in ti.static(range(4)):
                body.corner[v, j] = self.corners[b, v, j]
                body.side[v, j] = self.sides[b, v, j]
                body.surf[v, j] = self.surface_side[b, v, j]
            body.cell[v, 0], body.cell[v, 1] = self.cell[b, v][0], self.cell[b, v][1]
            body.surface_voxel[v] = self.surface_voxel[b, v]
        for i in range(body.n_rigid):
            body.rigid[i] = self.rigid_side[b, i]

    @ti.func
    def _load_state(self, b, n_points, n_springs, st: ti.template()):
        for p in range(n_points):
            for d in ti.static(range(2)):
                st.x[p, d], st.v[p, d] = self.pos[b, p][d], self.vel[b, p][d]
                st.x_prev[p, d], st.v_true[p, d] = self.pos_prev[b, p][d], self.vel_true[b, p][d]
        for s in range(n_springs):
            st.rest[s], st.goal[s] = self.rest[b, s], self.goal[b, s]

    @ti.func
    def _save_state(self, b, n_points, n_springs, st: ti.template()):
        for p in range(n_points):
            self.pos[b, p] = ti.Vector([st.x[p, 0], st.x[p, 1]])
            self.vel[b, p] = ti.Vector([st.v[p, 0], st.v[p, 1]])
            self.pos_prev[b, p] = ti.Vector([st.x_prev[p, 0], st.x_prev[p, 1]])
            self.vel_true[b, p] = ti.Vector([st.v_true[p, 0], st.v_true[p, 1]])
        for s in range(n_springs):
            self.rest[b, s], self.goal[b, s] = st.rest[s], st.goal[s]

    @ti.kernel
    def _advance(self, n_env_steps: ti.i32, action_repeat: ti.i32):
        ti.loop_config(block_dim=2)      # small grains: robots differ widely in cost
        for b in range(self.n):
            if self.status[b] == RUNNING:
                body = self.layout.body_type()
                st = self.layout.state_type()
                tmp = self.layout.scratch_type()
                action = ti.Vector.zero(self.layout.real, self.n_actions)
                self._load_body(b, body)
                self._load_state(b, body.n_points, body.n_springs, st)
                for k in range(n_env_steps):
                    if self.status[b] == RUNNING and k % action_repeat == 0:
                        for a in range(self.n_actions):
                            action[a] = self.action[b, k // action_repeat, a]
                        apply_actions(body, st, action)
                    if self.status[b] == RUNNING:
                        for _ in range(c.SUBSTEPS):
                            if substep(body, st, tmp):
                                self.status[b] = UNSTABLE
                                break
                        if self.status[b] == RUNNING:
                            self.time[b] += 1
                            for p in range(body.n_points):
                                self.stored_pos[b, p] = ti.Vector([st.x[p, 0], st.x[p, 1]])
                                self.stored_vel[b, p] = ti.Vector([st.v[p, 0], st.v[p, 1]])
                    for p in range(body.n_points):
                        self.history[b, k, p] = self.stored_pos[b, p]
                self._save_state(b, body.n_points, body.n_springs, st)
            else:
                for k in range(n_env_steps):
                    for p in range(self.n_points[b]):
                        self.history[b, k, p] = self.stored_pos[b, p]
