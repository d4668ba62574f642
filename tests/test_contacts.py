"""The contact search's broad phase changes nothing: on recorded states, the same contacts in the
same order, the same forces and the same crowding test as the exhaustive search."""

import numpy as np
import pytest
import taichi as ti

from voxtaichi.bodies import compile_bodies
from voxtaichi.morphology import bodies_from_ids, enumerate_viable
from voxtaichi.physics import simulator as sim_module
from voxtaichi.physics.substep import CONTACT_INTS, TerrainArgs, collide_pairs
from voxtaichi.physics.cache import thread_cache

from conftest import DATA

MAX_CONTACTS = 64
nd = ti.types.ndarray()


def _contacts_kernel(layout, max_contacts=MAX_CONTACTS):
    record_type = ti.types.struct(n=ti.i32, ids=ti.types.matrix(max_contacts, CONTACT_INTS, ti.i32))

    @ti.kernel
    def contacts(robot: nd, counts: nd, spring_i: nd, spring_f: nd, voxel_i: nd, rigid: nd,
                 fixed: nd, state: nd, n_rec: nd, ids: nd, force: nd, crowded: nd, t_corners: nd,
                 t_surface: nd, t_columns: nd, t_bounds: nd, t_owners: nd, t_anchors: nd):
        terrain = ti.static(TerrainArgs(t_corners, t_surface, t_columns, t_bounds, t_owners,
                                        t_anchors))
        for m in range(state.shape[0]):
            body = layout.body_type()
            st = layout.state_type()
            tmp = layout.scratch_type()
            sim_module._load_body(robot[m], body, counts, spring_i, spring_f, voxel_i, rigid, fixed)
            for p in range(body.n_points):
                for d in ti.static(range(2)):
                    st.x[p, d], st.v_true[p, d] = state[m, 0, p, d], state[m, 3, p, d]
            for variant in ti.static(range(2)):          # 0: with the broad phase, 1: without
                rec = record_type(n=0)
                crowded[m, variant] = ti.cast(collide_pairs(body, st, tmp, rec, variant == 0,
                                                            terrain), ti.i32)
                n_rec[m, variant] = rec.n
                for r in range(ti.min(rec.n, max_contacts)):
                    for j in ti.static(range(CONTACT_INTS)):
                        ids[m, variant, r, j] = rec.ids[r, j]
                for p in range(body.n_points):
                    for d in ti.static(range(2)):
                        force[m, variant, p, d] = tmp.contact[p, d]
    return contacts


def _recorded_states(grids, actions, every=1):
    """Simulator states [M, 4, P, 2] after every `every`-th env step of open-loop episodes
    (actions in row-major cell order, one per control step of 5 env steps), and the robot
    slot of each; a robot's states end with its episode, with the state one substep after
    EvoGym's crowding test stopped it."""
    batch = compile_bodies(grids)
    sim = thread_cache().simulator(batch, steps_per_call=5)
    cells = np.where(batch.actuator_cells >= 0, batch.actuator_cells, 0)
    states, robots = [], []
    status = np.zeros(batch.size, np.int32)
    for t in range(actions.shape[1] * 5):
        sim.set_actions(np.take_along_axis(actions[:, t // 5], cells, axis=1))
        sim.step(1)
        before, (status, steps) = status, sim.status_and_time()
        stopped = (status == sim_module.UNSTABLE) & (before != sim_module.UNSTABLE)
        live = np.flatnonzero(((steps == t + 1) & (t % every == 0)) | stopped)
        states.append(sim.state.to_numpy()[live])
        robots.append(live)
    return sim, np.concatenate(states), np.concatenate(robots).astype(np.int32)


def _compare(sim, states, robots, max_contacts=MAX_CONTACTS):
    m, n_pts = len(states), sim.dims[0]
    n_rec = np.zeros((m, 2), np.int32)
    ids = np.zeros((m, 2, max_contacts, CONTACT_INTS), np.int32)
    force = np.zeros((m, 2, n_pts, 2), sim.np_real)
    crowded = np.zeros((m, 2), np.int32)
    _contacts_kernel(sim.layout, max_contacts)(
        robots, sim.counts, sim.spring_i, sim.spring_f, sim.voxel_i, sim.rigid, sim.fixed, states,
        n_rec, ids, force, crowded, *sim.terrain_arrays)
    assert n_rec.max() <= max_contacts
    np.testing.assert_array_equal(n_rec[:, 0], n_rec[:, 1])
    np.testing.assert_array_equal(ids[:, 0], ids[:, 1])
    np.testing.assert_array_equal(crowded[:, 0], crowded[:, 1])
    # bit for bit, signs of zero included
    np.testing.assert_array_equal(force[:, 0].view(np.uint64 if force.itemsize == 8 else np.uint32),
                                  force[:, 1].view(np.uint64 if force.itemsize == 8 else np.uint32))
    valid = np.arange(max_contacts)[None, :] < n_rec[:, :1]
    contacts = ids[:, 0][valid]
    return contacts, crowded[:, 0]


def test_broad_phase_finds_the_same_contacts_on_evogym_recordings(openloop_ref):
    d = openloop_ref
    n = int(d["n"])
    grids = np.stack([d[f"b{j}_body"] for j in range(n)])
    actions = np.zeros((n, 100, 9))
    for j in range(n):
        actions[j][:, np.flatnonzero(grids[j].reshape(-1) >= 3)] = d[f"b{j}_actions"]
    sim, states, robots = _recorded_states(grids, actions, every=3)
    contacts, _ = _compare(sim, states, robots)
    ground = contacts[:, 2] < 0
    assert ground.sum() > 1000 and (~ground).sum() > 0      # ground and self contacts occur


def test_broad_phase_finds_the_same_contacts_under_bang_bang_actions():
    """Random bodies driven to extremes (many self contacts), and the self-colliding body that
    EvoGym's crowding test stops."""
    rng = np.random.default_rng(5)
    grids = bodies_from_ids(rng.choice(enumerate_viable((3, 3)), 40), (3, 3))
    actions = np.where(rng.random((len(grids), 40, 9)) < 0.5, 0.6, 1.6)
    sim, states, robots = _recorded_states(grids, actions)
    contacts, _ = _compare(sim, states, robots)
    assert (contacts[:, 2] >= 0).sum() > 100
    # self contacts are rare in real motion: jittered copies of the same states make voxels
    # overlap everywhere
    jittered = np.concatenate([states] * 3)
    for k, scale in enumerate((0.02, 0.05, 0.1)):
        part = jittered[k * len(states):(k + 1) * len(states), 0]
        part += rng.normal(0.0, scale, part.shape)
    contacts, crowded = _compare(sim, jittered, np.tile(robots, 3))
    robot_robot = (contacts[:, 0] >= 0) & (contacts[:, 2] >= 0)
    assert robot_robot.sum() > 10000 and crowded.any()
    oracle = np.load(DATA / "oracle_unstable.npz")
    _, crowded = _compare(*_recorded_states(oracle["body"][None], oracle["actions"][None]))
    assert crowded.any()


def test_broad_phase_finds_the_same_contacts_on_large_bodies():
    """5x5 bodies (EvoGym's sampling), whose broad phase tests each overlapping pair's own
    corners (`substep.near_corners`) and stops a voxel's partner search by height: the same
    contacts, in the same order, under bang-bang actions and on jittered copies of those
    states."""
    from voxtaichi.morphology import sample_bodies
    from voxtaichi.physics.substep import BIT_POINTS, MASK_POINTS

    rng = np.random.default_rng(8)
    grids = sample_bodies((5, 5), 32, rng)
    actions = np.where(rng.random((len(grids), 16, 25)) < 0.5, 0.6, 1.6)
    sim, states, robots = _recorded_states(grids, actions, every=2)
    assert MASK_POINTS < sim.dims[0] <= BIT_POINTS           # pairs' corner masks at work
    contacts, _ = _compare(sim, states, robots, max_contacts=512)
    assert (contacts[:, 2] >= 0).sum() > 20
    jittered = np.concatenate([states] * 2)
    for k, scale in enumerate((0.005, 0.02)):
        part = jittered[k * len(states):(k + 1) * len(states), 0]
        part += rng.normal(0.0, scale, part.shape)
    contacts, crowded = _compare(sim, jittered, np.tile(robots, 2), max_contacts=512)
    assert ((contacts[:, 0] >= 0) & (contacts[:, 2] >= 0)).sum() > 500


@pytest.mark.parametrize("precision", ["f32"])
def test_broad_phase_in_f32(precision):
    rng = np.random.default_rng(6)
    grids = bodies_from_ids(rng.choice(enumerate_viable((3, 3)), 16), (3, 3))
    actions = np.where(rng.random((16, 20, 9)) < 0.5, 0.6, 1.6)
    batch = compile_bodies(grids)
    sim = thread_cache().simulator(batch, precision, steps_per_call=5)
    cells = np.where(batch.actuator_cells >= 0, batch.actuator_cells, 0)
    states, robots = [], []
    for k in range(20):
        sim.set_actions(np.take_along_axis(actions[:, k], cells, axis=1))
        sim.step(5)
        live = np.flatnonzero(sim.status_and_time()[0] == sim_module.RUNNING)
        states.append(sim.state.to_numpy()[live])
        robots.append(live)
    _compare(sim, np.concatenate(states), np.concatenate(robots).astype(np.int32))
