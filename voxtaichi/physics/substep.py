"""One EvoGym substep of one robot, on robot-local state (Taichi functions).

The fast driver copies a robot's body description and state into local structs (`body`, `st`,
`tmp`; see `voxtaichi.physics.layout`) once per kernel call and runs every substep on them:
locals cannot alias global fields, which makes this several times faster than field access.
Every function here takes those structs by reference (`ti.template()`).

Order of a substep (EvoGym's): contact forces from the substep's start, rest lengths, RK4,
length clamps, true velocity, instability check.

The terrain (EvoGym's fixed voxels, `voxtaichi.terrain`) is data: a `TerrainArgs` of the
kernel's terrain arrays, passed down to `collide` and `point_contact` like the robot structs.
It may hold several worlds (`voxtaichi.terrain.stack_worlds`); `body.world` picks the robot's.
"""

from typing import NamedTuple

import taichi as ti

from voxtaichi.physics import constants as c
from voxtaichi.physics import layout
from voxtaichi.physics.layout import VOXEL_BLOCK
from voxtaichi.physics.views import Rows
from voxtaichi.physics.formulas import (
    boxes_overlap, clamp_correction, contact_forces, driven_goal, free_point_force, line_distance,
    plane_force, point_in_voxel, relaxed_rest_length, segments_intersect, spring_force,
    surely_unclamped, voxel_box)

BOX_MARGIN = 1e-7


@ti.func
def row(m: ti.template(), i):
    return ti.Vector([m[i, 0], m[i, 1]])


@ti.func
def set_row(m: ti.template(), i, value):
    m[i, 0] = value[0]
    m[i, 1] = value[1]


@ti.func
def add_row(m: ti.template(), i, value):
    m[i, 0] += value[0]
    m[i, 1] += value[1]


class TerrainArgs(NamedTuple):
    """The terrain arrays of a kernel (`voxtaichi.terrain.TerrainArrays`: corners, surface,
    columns, bounds, owners, anchors), bundled at compile time with
    `ti.static(TerrainArgs(...))`."""
    corners: object
    surface: object
    columns: object
    bounds: object
    owners: object
    anchors: object


@ti.func
def terrain_corner(terrain: ti.template(), g, k):
    """Corner k (TL, TR, BR, BL) of terrain voxel g."""
    return ti.Vector([terrain.corners[g, k, 0], terrain.corners[g, k, 1]])


@ti.func
def terrain_box(terrain: ti.template(), g):
    """Box (min x, min y, max x, max y) of terrain voxel g, whose corners are axis-aligned."""
    return ti.Vector([terrain.corners[g, 0, 0], terrain.corners[g, 3, 1], terrain.corners[g, 1, 0],
                      terrain.corners[g, 0, 1]])


@ti.func
def terrain_side(terrain: ti.template(), g, e):
    """Side e (top, right, bottom, left) of terrain voxel g: (start, end, is_surface, start
    corner, end corner). Surface sides are oriented outward as robot sides are (bottom BR->BL,
    left BL->TL); interior ones keep EvoGym's orientation (bottom BL->BR, left TL->BL)."""
    surface = terrain.surface[g, e] != 0
    start, stop = e, (e + 1) % 4
    if not surface and e >= 2:
        start, stop = stop, start
    return terrain_corner(terrain, g, start), terrain_corner(terrain, g, stop), surface, start, stop


@ti.func
def terrain_point(body: ti.template(), terrain: ti.template(), g, k):
    """The body's point at corner k of terrain voxel g (a fixed point of the scene's soft
    terrain), or -1."""
    p = -1
    if body.anchor_base >= 0:
        if terrain.anchors[g, k] >= 0:
            p = body.anchor_base + terrain.anchors[g, k]
    return p


@ti.func
def is_terrain_corner(body: ti.template(), terrain: ti.template(), p, g) -> bool:
    """Whether body point p is a corner of terrain voxel g (soft terrain's fixed points are)."""
    local = p - body.anchor_base
    found = False
    if body.anchor_base >= 0 and local >= 0:
        for k in ti.static(range(4)):
            if terrain.anchors[g, k] == local:
                found = True
    return found


@ti.func
def hold_fixed_points(body: ti.template(), st: ti.template()):
    """EvoGym's fixed points (soft terrain's, on its fixed voxels) keep their place and zero
    velocity: the integrator's update and the length clamps leave them alone."""
    for i in range(body.n_fixed):
        p = body.fixed[i]
        for d in ti.static(range(2)):
            st.x[p, d] = st.x_prev[p, d]
            st.v[p, d] = 0.0


@ti.func
def terrain_near(terrain: ti.template(), w, box):
    """(first, last) voxel of terrain world w that may overlap `box`: those of the columns the
    box spans, one more on each side against round-off (last < first: none)."""
    lo, hi = 0, -1
    if box[1] <= terrain.bounds[w, 3] and box[3] >= terrain.bounds[w, 1] \
            and box[2] >= terrain.bounds[w, 0] and box[0] <= terrain.bounds[w, 2]:
        n_cols = terrain.columns.shape[1] - 1
        c_lo = ti.max(ti.cast(ti.floor(box[0] / c.VOXEL_SIZE), ti.i32) - 1, 0)
        c_hi = ti.min(ti.cast(ti.floor(box[2] / c.VOXEL_SIZE), ti.i32) + 1, n_cols - 1)
        lo, hi = terrain.columns[w, c_lo], terrain.columns[w, c_hi + 1] - 1
    return lo, hi


@ti.func
def apply_actions(body: ti.template(), st: ti.template(), action: ti.template()):
    """Goal length of each actuated side: mean clipped action (actuator order) x rest length."""
    for s in range(body.n_springs):
        i0, i1 = body.act[s, 0], body.act[s, 1]
        if i0 >= 0:
            st.goal[s] = driven_goal(action[i0], action[ti.max(i1, 0)], i1 >= 0, body.rest0[s])


@ti.func
def substep(body: ti.template(), st: ti.template(), tmp: ti.template(),
            terrain: ti.template()) -> bool:
    """Advance the robot by one substep on `terrain` (a `TerrainArgs`); returns True where
    EvoGym reports instability (or the state is no longer finite)."""
    return recorded_substep(body, st, tmp, None, terrain)


# Phase order of a substep (EvoGym's): contact forces, rest lengths, RK4 (per stage: spring
# forces, then points), soft length clamp, rigid clamp, true velocity and instability. It is
# written twice, in substep.recorded_substep (fast driver) and DiffSimulator._substep (autodiff
# driver), because Taichi cannot share it: the fast driver runs a robot's phases as serial
# loops on robot-local structs inside one parallel loop over robots (runtime RK4 stage loop,
# early exit on instability), while reverse-mode autodiff needs every phase as its own
# top-level loop of a kernel over time-indexed global fields (each element written once per
# loop), and one ti.func cannot be both. The formulas are shared (formulas.py); the order is
# guarded by tests/test_grad.py::test_forward_equals_forward_driver_bit_for_bit.
@ti.func
def recorded_substep(body: ti.template(), st: ti.template(), tmp: ti.template(),
                     rec: ti.template(), terrain: ti.template()) -> bool:
    """`substep`, also listing the substep's contacts in `rec` unless it is None (see
    `collide`)."""
    crowded = collide(body, st, tmp, rec, terrain)
    relax_rest_lengths(body, st, tmp)
    integrate(body, st, tmp)
    hold_fixed_points(body, st)
    clamp_lengths(body, st, tmp)
    hold_fixed_points(body, st)
    for p in range(ti.static(st.x.n)):         # padding points too: independent, vectorized
        for d in ti.static(range(2)):
            st.v_true[p, d] = (st.x[p, d] - st.x_prev[p, d]) / c.DT
            st.x_prev[p, d] = st.x[p, d]
    finite = True
    for p in range(body.n_points):
        if not (ti.abs(st.x[p, 0]) < c.DIVERGED and ti.abs(st.x[p, 1]) < c.DIVERGED
                and ti.abs(st.v[p, 0]) < c.DIVERGED and ti.abs(st.v[p, 1]) < c.DIVERGED):
            finite = False
    return crowded or not finite


# ------------------------------------------------------------------ RK4
# Loops whose iterations are independent are kept apart from the sums into shared points, so
# that LLVM's loop vectorizer packs them (AVX2/AVX-512 on this CPU: packed IEEE operations round
# exactly as scalar ones, and nothing is reassociated); the sums stay serial, in EvoGym's order.
# Loops over points run over the padding too (a compile-time trip count, no remainder loop):
# padding points have no springs and no contacts, and nothing reads them.
@ti.func
def relax_rest_lengths(body: ti.template(), st: ti.template(), tmp: ti.template()):
    """Every rest length moves towards its goal from the current length; the first RK4 stage's
    spring forces (same positions, same lengths) are computed on the way, into tmp.spring_f."""
    for s in range(body.n_springs):            # independent: vectorized
        ia, ib = body.a[s], body.b[s]
        u = ti.Vector([st.x[ia, 0] - st.x[ib, 0], st.x[ia, 1] - st.x[ib, 1]])
        d = ti.sqrt(u[0] * u[0] + u[1] * u[1])
        rest = relaxed_rest_length(d, st.goal[s])
        st.rest[s] = rest
        set_row(tmp.spring_f, s, spring_force(u, d, rest, body.k[s]))


@ti.func
def compute_spring_forces(body: ti.template(), st: ti.template(), tmp: ti.template()):
    """Each spring's force on its endpoint b at the stage positions tmp.xs, into tmp.spring_f."""
    for s in range(body.n_springs):            # independent: vectorized
        ia, ib = body.a[s], body.b[s]
        u = ti.Vector([tmp.xs[ia, 0] - tmp.xs[ib, 0], tmp.xs[ia, 1] - tmp.xs[ib, 1]])
        d = ti.sqrt(u[0] * u[0] + u[1] * u[1])
        set_row(tmp.spring_f, s, spring_force(u, d, st.rest[s], body.k[s]))


@ti.func
def sum_spring_forces(body: ti.template(), tmp: ti.template()):
    """tmp.force (zero on entry) += the forces of tmp.spring_f, in EvoGym's order: spring by
    spring, endpoint a (which receives -f) then b."""
    for s in range(body.n_springs):            # serial
        f = row(tmp.spring_f, s)
        add_row(tmp.force, body.a[s], -f)
        add_row(tmp.force, body.b[s], f)


@ti.func
def stage_acceleration(body: ti.template(), tmp: ti.template()):
    """Accelerations at the stage state (tmp.xs, tmp.vs) into tmp.accel; tmp.force is zeroed
    for the next stage."""
    for p in range(ti.static(tmp.xs.n)):       # independent: vectorized
        set_row(tmp.accel, p, free_point_force(row(tmp.force, p), row(tmp.vs, p),
                                               row(tmp.contact, p)))
        set_row(tmp.force, p, ti.Vector([0.0, 0.0]))
    for p in range(body.n_points):             # rare: the analytic plane y = 0
        if tmp.xs[p, 1] < 0.0:
            set_row(tmp.accel, p, plane_force(row(tmp.accel, p), row(tmp.vs, p), tmp.xs[p, 1]))


@ti.func
def stage_update(st: ti.template(), tmp: ti.template(), stage):
    """k = dt * (v, a) of a stage into the running sums (((k1 + 2 k2) + 2 k3) + k4), and the
    next stage's state x + k / 2 (x + k after the third stage)."""
    first = stage == 0
    weight = 2.0 if stage == 1 or stage == 2 else 1.0
    half = 0.5 if stage < 2 else 1.0
    for p in range(ti.static(tmp.xs.n)):       # independent, branch-free: vectorized
        for d in ti.static(range(2)):
            kx = tmp.vs[p, d] * c.DT
            kv = tmp.accel[p, d] * c.DT
            tmp.sum_x[p, d] = ti.select(first, kx, tmp.sum_x[p, d] + weight * kx)
            tmp.sum_v[p, d] = ti.select(first, kv, tmp.sum_v[p, d] + weight * kv)
            tmp.xs[p, d] = st.x[p, d] + kx * half
            tmp.vs[p, d] = st.v[p, d] + kv * half


@ti.func
def integrate(body: ti.template(), st: ti.template(), tmp: ti.template()):
    """Classic RK4 on (x, v): update = (((k1 + 2 k2) + 2 k3) + k4) / 6. The first stage's
    spring forces come from `relax_rest_lengths`."""
    for p in range(ti.static(tmp.xs.n)):
        for d in ti.static(range(2)):
            tmp.xs[p, d] = st.x[p, d]
            tmp.vs[p, d] = st.v[p, d]
            tmp.force[p, d] = 0.0
    for stage in range(4):
        if stage > 0:
            compute_spring_forces(body, st, tmp)
        sum_spring_forces(body, tmp)
        stage_acceleration(body, tmp)
        stage_update(st, tmp, stage)
    for p in range(ti.static(tmp.xs.n)):       # independent: vectorized
        for d in ti.static(range(2)):
            st.x[p, d] = st.x[p, d] + tmp.sum_x[p, d] / 6.0
            st.v[p, d] = st.v[p, d] + tmp.sum_v[p, d] / 6.0


# ------------------------------------------------------------------ length clamps
@ti.func
def clamp_lengths(body: ti.template(), st: ti.template(), tmp: ti.template()):
    """EvoGym's edge-length constraints: all springs at once, then rigid sides in sequence."""
    any_active = False
    for s in range(body.n_springs):
        u = row(st.x, body.a[s]) - row(st.x, body.b[s])
        q = u[0] * u[0] + u[1] * u[1]
        corr, active = ti.Vector([0.0, 0.0]), False
        if not surely_unclamped(q, body.rest0[s], c.SOFT_CLAMP_LO, c.SOFT_CLAMP_HI):
            corr, active = clamp_correction(u, ti.sqrt(q), body.rest0[s], c.SOFT_CLAMP_LO,
                                            c.SOFT_CLAMP_HI, True)
        set_row(tmp.spring_corr, s, corr * c.SOFT_CLAMP_GAIN)
        if active:
            any_active = True
    if any_active:
        for s in range(body.n_springs):
            add_row(st.x, body.a[s], -row(tmp.spring_corr, s))
        for s in range(body.n_springs):
            add_row(st.x, body.b[s], row(tmp.spring_corr, s))
    for i in range(body.n_rigid):
        s = body.rigid[i]
        ia, ib = body.a[s], body.b[s]
        u = row(st.x, ia) - row(st.x, ib)
        q = u[0] * u[0] + u[1] * u[1]
        if not surely_unclamped(q, body.rest0[s], c.RIGID_CLAMP_LO, c.RIGID_CLAMP_HI):
            corr, active = clamp_correction(u, ti.sqrt(q), body.rest0[s], c.RIGID_CLAMP_LO,
                                            c.RIGID_CLAMP_HI, False)
            if active:
                corr = corr * c.RIGID_CLAMP_GAIN
                add_row(st.x, ia, -corr)
                add_row(st.x, ib, corr)


# ------------------------------------------------------------------ contacts
@ti.func
def corner(body: ti.template(), st: ti.template(), v, k):
    return row(st.x, body.corner[v, k])


@ti.func
def is_corner_of(body: ti.template(), p, v) -> bool:
    return (body.corner[v, 0] == p or body.corner[v, 1] == p or body.corner[v, 2] == p
            or body.corner[v, 3] == p)


# `near_box`'s box, for the order of its comparisons (which stop at the first that fails):
# surface voxels run row-major from the robot's top row down, so in a pair the later voxel lies
# below or to the right of the earlier one
ANY_BOX = 0        # any point against any box: x before y
LATER_BOX = 1      # an earlier voxel's corner against a later voxel's box: top and left first
EARLIER_BOX = 2    # a later voxel's corner against an earlier voxel's box: bottom and right first


@ti.func
def near_box(x, box, box_of: ti.template() = ANY_BOX) -> bool:
    """Cheap pre-filter of the inside test: x lies in the box grown by BOX_MARGIN. A point
    farther out is outside the voxel by a margin no round-off can bridge. `box_of` (compile
    time) orders the comparisons so that the likeliest to fail comes first."""
    near = False
    if ti.static(box_of == ANY_BOX):
        near = (box[0] - BOX_MARGIN <= x[0] and x[0] <= box[2] + BOX_MARGIN
                and box[1] - BOX_MARGIN <= x[1] and x[1] <= box[3] + BOX_MARGIN)
    elif ti.static(box_of == LATER_BOX):
        near = (x[1] <= box[3] + BOX_MARGIN and box[0] - BOX_MARGIN <= x[0]
                and x[0] <= box[2] + BOX_MARGIN and box[1] - BOX_MARGIN <= x[1])
    else:
        near = (box[1] - BOX_MARGIN <= x[1] and x[0] <= box[2] + BOX_MARGIN
                and box[0] - BOX_MARGIN <= x[0] and x[1] <= box[3] + BOX_MARGIN)
    return near


def recording(rec) -> bool:
    """Compile-time switch of `collide`: None only applies forces, a record struct also lists
    the contacts."""
    return rec is not None


@ti.func
def collide(body: ti.template(), st: ti.template(), tmp: ti.template(), rec: ti.template(),
            terrain: ti.template()) -> bool:
    """This substep's contact forces into tmp.contact. Every overlapping pair of surface-voxel
    boxes is processed: pairs of one object (the robot, or a passive body of the scene) in both
    orders (self contacts count twice, as in EvoGym), pairs of two objects and pairs with the
    terrain once. Returns EvoGym's crowding test: more overlapping non-neighbouring pairs of the
    robot's surface voxels than surface voxels.

    With a record struct `rec` (`n`, `ids`: see `record_contact`) instead of None, the contacts
    are also listed in the order their forces are applied, for the differentiable driver."""
    return collide_pairs(body, st, tmp, rec, True, terrain)


@ti.func
def collide_pairs(body: ti.template(), st: ti.template(), tmp: ti.template(), rec: ti.template(),
                  broad_phase: ti.template(), terrain: ti.template()) -> bool:
    """`collide`, with or without (`broad_phase`, compile time) its broad phase: robot-robot
    pairs none of whose corner tests can pass are skipped, by bit masks of the points near
    each surface voxel's box (`near_points`, small robots) or of the pair's own corners near
    the other's box (`near_corners`, larger ones), and the crowding test's pairs are read off
    `body.far`. The contacts found, their order, the forces and the crowding test are the same
    either way (tests/test_contacts.py)."""
    n_surf = body.n_surface
    for p in range(ti.static(st.x.n)):
        set_row(tmp.contact, p, ti.Vector([0.0, 0.0]))
    n_robot_surf = 0                       # the robot's surface voxels come first
    for i in range(n_surf):
        v = body.surface_voxel[i]
        if body.obj[v] == 0:
            n_robot_surf += 1
        box = voxel_box(corner(body, st, v, 0), corner(body, st, v, 1), corner(body, st, v, 2),
                        corner(body, st, v, 3))
        for d in ti.static(range(4)):
            tmp.box[i, d] = box[d]
        if ti.static(broad_phase and use_corner_masks(st)):
            for k in ti.static(range(4)):     # what near_corners reads, side by side
                x = corner(body, st, v, k)
                tmp.corner_x[i, k], tmp.corner_y[i, k] = x[0], x[1]
    if ti.static(broad_phase and use_point_masks(st)):
        for j in range(n_surf):            # the points that may lie in j, its corners excepted
            tmp.near[j] = near_points(body, st, row4(tmp.box, j)) & ~body.surface_corners[j]
    if ti.static(broad_phase and voxel_blocks(tmp) > 0):
        voxel_block_boxes(body, tmp)
    if ti.static(broad_phase and use_height_cutoff(st, tmp)):
        highest = -ti.math.inf             # the highest box top of surface voxels t.. on
        for k in range(n_surf):            # (a box not finite: +inf, no cutoff above it)
            top = tmp.box[n_surf - 1 - k, 3]
            highest = ti.select(top == top, ti.max(highest, top), ti.math.inf)
            tmp.highest_after[n_surf - 1 - k] = highest
    crowding = 0
    for i in range(n_surf):
        vi = body.surface_voxel[i]
        box_i = ti.Vector([tmp.box[i, 0], tmp.box[i, 1], tmp.box[i, 2], tmp.box[i, 3]])
        # partners of voxel i: the later surface voxels, then the terrain voxels near its box
        g_lo, g_hi = terrain_near(terrain, body.world, box_i)
        end = n_surf + ti.max(0, g_hi - g_lo + 1)
        if ti.static(broad_phase and voxel_blocks(tmp) > 0):
            t = i + 1                      # the same partners, in order, less whole blocks of
            while t < end:                 # surface voxels whose box misses voxel i's
                if t < n_surf and t % VOXEL_BLOCK == 0 and not boxes_overlap(
                        box_i, row4(tmp.voxel_block_box, t // VOXEL_BLOCK)):
                    t = ti.min(t + VOXEL_BLOCK, n_surf)
                else:
                    crowding += collide_pair(body, st, tmp, rec, broad_phase, terrain, i, vi,
                                             box_i, t, g_lo)
                    t += 1
        elif ti.static(broad_phase and use_height_cutoff(st, tmp)):
            for t in range(i + 1, n_surf):     # the same partners, in order, until every later
                if tmp.highest_after[t] < box_i[1]:   # surface voxel lies below voxel i
                    break
                crowding += collide_pair(body, st, tmp, rec, broad_phase, terrain, i, vi, box_i,
                                         t, g_lo)
            for t in range(n_surf, end):
                crowding += collide_pair(body, st, tmp, rec, broad_phase, terrain, i, vi, box_i,
                                         t, g_lo)
        else:
            for t in range(i + 1, end):
                crowding += collide_pair(body, st, tmp, rec, broad_phase, terrain, i, vi, box_i,
                                         t, g_lo)
    return crowding > n_robot_surf


@ti.func
def collide_pair(body: ti.template(), st: ti.template(), tmp: ti.template(), rec: ti.template(),
                 broad_phase: ti.template(), terrain: ti.template(), i, vi, box_i, t, g_lo):
    """Surface voxel i (voxel vi, box box_i) against partner t: the later surface voxel t, or
    for t >= n_surface terrain voxel g_lo + t - n_surface. Returns the pair's count towards
    EvoGym's crowding test."""
    n_surf = body.n_surface
    crowding = 0
    on_terrain = t >= n_surf
    vj, g = -1, -1
    box_j = ti.Vector([0.0, 0.0, 0.0, 0.0])
    if on_terrain:
        g = g_lo + t - n_surf
        box_j = terrain_box(terrain, g)
    else:
        vj = body.surface_voxel[t]
        box_j = ti.Vector([tmp.box[t, 0], tmp.box[t, 1], tmp.box[t, 2], tmp.box[t, 3]])
    if boxes_overlap(box_i, box_j):
        # one object's pair (EvoGym visits both orders: self contacts count twice; soft
        # terrain and its own fixed voxels are one object), or a pair of two objects of
        # the scene, or of a voxel and the terrain (once)
        own = False
        if on_terrain:
            own = terrain.owners[g] == body.obj[vi]
        else:
            own = body.obj[vi] == body.obj[vj]
        if not on_terrain:                # the robot's ordered pairs (i, j) and (j, i)
            far = False
            if ti.static(broad_phase and use_far_masks(body)):
                far = ((body.far[i] >> t) & 1) != 0
            else:
                far = crowding_pair(body, vi, vj)
            crowding = 2 if far else 0
        # broad phase: skip the pair when none of its corner tests below can pass
        visit = True
        if ti.static(broad_phase and use_point_masks(st)):
            if not on_terrain:
                visit = ((tmp.near[t] & body.surface_corners[i])
                         | (tmp.near[i] & body.surface_corners[t])) != 0
        elif ti.static(broad_phase and use_corner_masks(st)):
            if not on_terrain:
                visit = near_corners(body, tmp, i, t, box_i, box_j) != 0
        # corners of i inside j, then corners of j inside i; robot-robot contacts are
        # applied twice since EvoGym visits both orders of the pair
        for direction in range(2 if visit else 0):
            for k in range(4):
                main_v, main_g, ref_v, ref_g, ref_box = vi, -1, vj, g, box_j
                if direction == 1:
                    main_v, main_g, ref_v, ref_g, ref_box = vj, g, vi, -1, box_i
                p = -1
                x = ti.Vector([0.0, 0.0])
                if main_v >= 0:
                    p = body.corner[main_v, k]
                    x = row(st.x, p)
                else:
                    x = terrain_corner(terrain, main_g, k)
                    p = terrain_point(body, terrain, main_g, k)
                if near_box(x, ref_box):
                    shared = False            # a corner of both voxels is not tested
                    if p >= 0:
                        if ref_v >= 0:
                            shared = is_corner_of(body, p, ref_v)
                        else:
                            shared = is_terrain_corner(body, terrain, p, ref_g)
                    if not shared:
                        point_contact(body, st, tmp, rec, terrain, p, x, main_v, k,
                                      main_g, ref_v, ref_g, 2 if own else 1)
    return crowding


# Broad phase of `collide` by robot size: robots of at most MASK_POINTS points mask each surface
# voxel's near points once per substep (one vectorized scan of the points per voxel); larger
# ones, up to BIT_POINTS, test each overlapping pair's own corners (work per pair, not per
# point and voxel). docs/tasks.md gives the instruction counts of each.
MASK_POINTS = 24
BIT_POINTS = 64         # points a bit mask (i64) holds


def use_point_masks(st) -> bool:
    return st.x.n <= MASK_POINTS


def use_far_masks(body) -> bool:
    """Robots on local structs of at most 64 voxels read the crowding test's pairs off
    `body.far` (`far_pairs`), computed once per load of the body."""
    return hasattr(body, "far") and body.far.n <= BIT_POINTS


@ti.func
def crowding_pair(body: ti.template(), vi, vj) -> bool:
    """Voxels vi and vj count towards EvoGym's crowding test when their boxes overlap: both
    the robot's, and not neighbours."""
    return (body.obj[vi] == 0 and body.obj[vj] == 0
            and (ti.abs(body.cell[vi, 0] - body.cell[vj, 0]) >= 2
                 or ti.abs(body.cell[vi, 1] - body.cell[vj, 1]) >= 2))


@ti.func
def far_pairs(body: ti.template()):
    """body.far[i]: bit mask of the surface voxels t for which surface voxels i and t are a
    `crowding_pair`."""
    for i in range(body.n_surface):
        bits = ti.cast(0, ti.i64)
        for t in range(body.n_surface):
            pair = crowding_pair(body, body.surface_voxel[i], body.surface_voxel[t])
            bits |= ti.select(pair, ti.cast(1, ti.i64) << t, 0)
        body.far[i] = bits


def use_body_corner_masks(body) -> bool:
    """Robots on local structs of at most BIT_POINTS points (`body.fixed` has a slot per
    point) read their surface voxels' corner bits off the body (`corner_masks`), computed once
    per load of the body."""
    return hasattr(body, "surface_corners") and body.fixed.n <= BIT_POINTS


@ti.func
def corner_masks(body: ti.template()):
    """body.surface_corners[i]: bit mask of surface voxel i's four corner points;
    body.surface_corner_bit[i, k]: its corner k's."""
    for i in range(body.n_surface):
        v = body.surface_voxel[i]
        bits = ti.cast(0, ti.i64)
        for k in ti.static(range(4)):
            bit = corner_bit(body, v, k)
            body.surface_corner_bit[i, k] = bit
            bits |= bit
        body.surface_corners[i] = bits


def use_corner_masks(st) -> bool:
    return MASK_POINTS < st.x.n <= BIT_POINTS


@ti.func
def row4(m: ti.template(), i):
    return ti.Vector([m[i, 0], m[i, 1], m[i, 2], m[i, 3]])


@ti.func
def corner_bit(body: ti.template(), v, k):
    """Bit mask of corner k of voxel v."""
    return ti.cast(1, ti.i64) << body.corner[v, k]


def voxel_blocks(tmp) -> int:
    """Blocks of VOXEL_BLOCK consecutive surface voxels (compile time; 0: none). Scenes too
    large for local structs (`physics.views`: a scene's objects hold consecutive surface
    voxels) skip a block whose box misses a voxel's; on robots of up to 10x10 it did not pay."""
    return layout.voxel_blocks(tmp.box.n) if isinstance(tmp.box, Rows) else 0


@ti.func
def voxel_block_boxes(body: ti.template(), tmp: ti.template()):
    """Box of each block of VOXEL_BLOCK consecutive surface voxels (`tmp.box`)."""
    for k in range(ti.static(voxel_blocks(tmp))):
        box = ti.Vector([ti.math.inf, ti.math.inf, -ti.math.inf, -ti.math.inf])
        for j in range(k * VOXEL_BLOCK, ti.min(k * VOXEL_BLOCK + VOXEL_BLOCK, body.n_surface)):
            box = ti.Vector([ti.min(box[0], tmp.box[j, 0]), ti.min(box[1], tmp.box[j, 1]),
                             ti.max(box[2], tmp.box[j, 2]), ti.max(box[3], tmp.box[j, 3])])
        for d in ti.static(range(4)):
            tmp.voxel_block_box[k, d] = box[d]


def use_height_cutoff(st, tmp) -> bool:
    """Robots on local structs stop a voxel's partner search once every later surface voxel's
    box lies below its own (a robot's surface voxels run row-major from its top row down, so
    that is two rows on; a scene's passive bodies come after the robot's, and the bound holds
    whatever the order)."""
    return voxel_blocks(tmp) == 0


@ti.func
def near_points(body: ti.template(), st: ti.template(), box):
    """Bit mask of the robot points that pass `near_box` for `box`: every point slot is tested
    (a compile-time count: vectorized), the padding masked off."""
    bits = ti.cast(0, ti.i64)
    for p in range(ti.static(st.x.n)):
        if near_box(row(st.x, p), box):
            bits |= ti.cast(1, ti.i64) << p
    return bits & ((ti.cast(1, ti.i64) << body.n_points) - 1)


@ti.func
def near_corners(body: ti.template(), tmp: ti.template(), i, t, box_i, box_j):
    """Bit mask of the corners of surface voxel i that pass `near_box` for box_j and of t's
    that pass it for box_i, their shared corners excepted (and not tested): the pair's corner
    tests that may pass, as `near_points` masks give them. Read from the corners' own copies
    (side by side, no index into the points) and their bits off the body (`corner_masks`)."""
    shared = body.surface_corners[i] & body.surface_corners[t]
    bits = ti.cast(0, ti.i64)
    for k in ti.static(range(4)):          # nested ifs: fewer instructions than one `and`
        bit_i = body.surface_corner_bit[i, k]
        if (bit_i & shared) == 0:
            if near_box(ti.Vector([tmp.corner_x[i, k], tmp.corner_y[i, k]]), box_j, LATER_BOX):
                bits |= bit_i
        bit_t = body.surface_corner_bit[t, k]
        if (bit_t & shared) == 0:
            if near_box(ti.Vector([tmp.corner_x[t, k], tmp.corner_y[t, k]]), box_i, EARLIER_BOX):
                bits |= bit_t
    return bits


@ti.func
def voxel_corner(body: ti.template(), st: ti.template(), terrain: ti.template(), v, g, k):
    """Corner k (TL, TR, BR, BL) of robot voxel v, or of terrain voxel g when v < 0."""
    x = ti.Vector([0.0, 0.0])
    if v >= 0:
        x = row(st.x, body.corner[v, k])
    else:
        x = terrain_corner(terrain, g, k)
    return x


@ti.func
def voxel_side(body: ti.template(), st: ti.template(), terrain: ti.template(), v, g, e):
    """Side e (top, right, bottom, left) of robot voxel v, or of terrain voxel g when v < 0:
    (start, end, is_surface, start index, end index), terrain points having index -1 (but
    soft terrain's fixed points their own). Surface sides are oriented so that rotating them
    by +90 degrees points outward; interior sides keep EvoGym's orientation."""
    ia, ib = -1, -1
    surface = True
    ea = ti.Vector([0.0, 0.0])
    eb = ti.Vector([0.0, 0.0])
    if v >= 0:
        s = body.side[v, e]
        ia, ib = body.a[s], body.b[s]
        ea, eb = row(st.x, ia), row(st.x, ib)
        surface = body.surf[v, e] != 0
    else:
        ea, eb, surface, ka, kb = terrain_side(terrain, g, e)
        ia, ib = terrain_point(body, terrain, g, ka), terrain_point(body, terrain, g, kb)
    return ea, eb, surface, ia, ib


@ti.func
def point_contact(body: ti.template(), st: ti.template(), tmp: ti.template(), rec: ti.template(),
                  terrain: ti.template(), p, x, main_v, k, main_g, ref_v, ref_g, repeat):
    """EvoGym's contact of corner k (robot point p, or a terrain point at x when p < 0) of a
    main voxel (robot voxel main_v, or terrain voxel main_g when main_v < 0) with a reference
    voxel (robot voxel ref_v, or terrain voxel ref_g when ref_v < 0).

    If x is inside the reference voxel, the reference's surface sides that cross one of the
    two main-voxel sides meeting at x are candidates; the nearest (first on ties) carries the
    contact force. Forces go to robot points only, `repeat` times; a record struct `rec` also
    receives the contact.
    """
    if point_in_voxel(x, voxel_corner(body, st, terrain, ref_v, ref_g, 0),
                      voxel_corner(body, st, terrain, ref_v, ref_g, 1),
                      voxel_corner(body, st, terrain, ref_v, ref_g, 2),
                      voxel_corner(body, st, terrain, ref_v, ref_g, 3)):
        side1 = 0 if k < 2 else 2                 # the two main sides meeting at corner k
        side2 = 3 if k == 0 or k == 3 else 1
        m1a, m1b, _s1, _a1, _b1 = voxel_side(body, st, terrain, main_v, main_g, side1)
        m2a, m2b, _s2, _a2, _b2 = voxel_side(body, st, terrain, main_v, main_g, side2)
        best = -1
        best_d = 0.0
        for e in range(4):
            ea, eb, surface, _ia, _ib = voxel_side(body, st, terrain, ref_v, ref_g, e)
            if surface and (segments_intersect(m1a, m1b, ea, eb)
                            or segments_intersect(m2a, m2b, ea, eb)):
                d = line_distance(x, ea, eb)
                if best < 0 or d < best_d:
                    best, best_d = e, d
        if best >= 0:
            ea, eb, _s, ia, ib = voxel_side(body, st, terrain, ref_v, ref_g, best)
            if ti.static(recording(rec)):
                record_contact(rec, p, main_g * 4 + k, ia, ib, ref_g * 4 + best, repeat)
            zero = ti.Vector([0.0, 0.0])
            vp, va, vb = zero, zero, zero
            if p >= 0:
                vp = row(st.v_true, p)
            if ia >= 0:
                va = row(st.v_true, ia)
            if ib >= 0:
                vb = row(st.v_true, ib)
            to_p, to_a, to_b, fr = contact_forces(x, vp, ea, eb, va, vb, best_d)
            for _rep in range(repeat):
                if p >= 0:
                    add_row(tmp.contact, p, to_p)
                if ia >= 0:
                    add_row(tmp.contact, ia, -to_a)
                if ib >= 0:
                    add_row(tmp.contact, ib, -to_b)
                if p >= 0:
                    add_row(tmp.contact, p, fr)
                if ia >= 0:
                    add_row(tmp.contact, ia, -fr / 2.0)
                if ib >= 0:
                    add_row(tmp.contact, ib, -fr / 2.0)


CONTACT_INTS = 6         # a recorded contact: see record_contact


@ti.func
def record_contact(rec: ti.template(), p, terrain_point, ia, ib, terrain_side_id, repeat):
    """Append a contact to rec.ids (rec.n counts past the capacity, so overflow is visible):
    (point p or -1, terrain corner 4 * voxel + corner or negative; reference side endpoints ia,
    ib, each -1 unless a point, terrain side 4 * voxel + side or negative; repeat count). A
    terrain corner or side takes its place from the terrain, its points (soft terrain's fixed
    points, else -1) their forces. Identifiers only: positions, depth and forces are
    re-evaluated from them."""
    if rec.n < rec.ids.n:
        rec.ids[rec.n, 0], rec.ids[rec.n, 1] = p, terrain_point
        rec.ids[rec.n, 2], rec.ids[rec.n, 3] = ia, ib
        rec.ids[rec.n, 4], rec.ids[rec.n, 5] = terrain_side_id, repeat
    rec.n += 1
