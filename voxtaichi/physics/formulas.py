"""EvoGym's per-element formulas as Taichi functions, shared by every simulator driver.

Each function takes and returns values (no field access), so the fast forward driver and the
differentiable driver evaluate the very same arithmetic, in EvoGym's operation order.
"""

import taichi as ti

from voxtaichi.physics import constants as c


@ti.func
def cross(u, v):
    return u[0] * v[1] - u[1] * v[0]


@ti.func
def point_in_voxel(p, tl, tr, br, bl) -> bool:
    """EvoGym's inside test of point p for a quad with corners TL, TR, BR, BL (boundary in)."""
    wtl, wtr, wbr, wbl = tl - p, tr - p, br - p, bl - p
    a = cross(wtl, wtr)
    b = cross(wtr, wbr)
    cc = cross(wbr, wtl)
    d = cross(wtl, wbl)
    e = cross(wbl, wbr)
    return (cc * a >= 0.0 and cc * b >= 0.0) or (cc * d >= 0.0 and cc * e >= 0.0)


@ti.func
def segments_intersect(a1, b1, a2, b2) -> bool:
    """Segment a1->b1 meets segment a2->b2; nearly parallel pairs (|det| < 1e-4) never do."""
    d1 = b1 - a1
    d2 = b2 - a2
    det = (-d1[0]) * d2[1] + d2[0] * d1[1]
    hit = False
    if ti.abs(det) >= c.PARALLEL_EPS:
        xd = a2[0] - a1[0]
        yd = a2[1] - a1[1]
        t = ((-d2[1]) * xd + d2[0] * yd) / det
        s = ((-d1[1]) * xd + d1[0] * yd) / det
        hit = 0.0 <= t and t <= 1.0 and 0.0 <= s and s <= 1.0
    return hit


@ti.func
def line_distance(p, a, b):
    """Distance from p to the infinite line through a and b (1000 for a degenerate edge)."""
    vb = b - a
    length = ti.sqrt(vb[0] * vb[0] + vb[1] * vb[1])
    dist = c.FAR_DISTANCE
    if length >= c.DEGENERATE_EDGE:
        vs = p - a
        dist = ti.abs(vb[0] * vs[1] - vs[0] * vb[1]) / length
    return dist


@ti.func
def boxes_overlap(p, q) -> bool:
    """Axis-aligned boxes (min_x, min_y, max_x, max_y) overlap; touching counts."""
    return not (p[0] > q[2] or p[2] < q[0] or p[1] > q[3] or p[3] < q[1])


@ti.func
def voxel_box(tl, tr, br, bl):
    return ti.Vector([ti.min(tl[0], tr[0], br[0], bl[0]), ti.min(tl[1], tr[1], br[1], bl[1]),
                      ti.max(tl[0], tr[0], br[0], bl[0]), ti.max(tl[1], tr[1], br[1], bl[1])])


@ti.func
def contact_forces(p, vp, a, b, va, vb, depth):
    """Penalty contact of point p against the outward edge a->b at distance `depth`.

    Returns (to_p, to_a, to_b, friction): p receives +to_p then +friction; a receives
    -to_a then -friction/2, b likewise with -to_b.
    """
    n = ti.Vector([-(b[1] - a[1]), b[0] - a[0]])
    z = n[0] * n[0] + n[1] * n[1]
    if z > 0.0:
        n = n / ti.sqrt(z)
    s = c.CONTACT_OFFSET + depth
    normal = (n * c.K_CONTACT) * s
    z = n[0] * n[0] + n[1] * n[1]
    u = n
    if z > 0.0:
        u = n / ti.sqrt(z)
    dp = u[0] * vp[0] + u[1] * vp[1]
    da = u[0] * va[0] + u[1] * va[1]
    db = u[0] * vb[0] + u[1] * vb[1]
    damp_p = ((u * -1.0) * dp) * c.CONTACT_DAMPING
    damp_a = ((u * 1.0) * da) * c.CONTACT_DAMPING
    damp_b = ((u * 1.0) * db) * c.CONTACT_DAMPING
    to_p = normal + damp_p
    to_a = normal / 2.0 + damp_a / 2.0
    to_b = normal / 2.0 + damp_b / 2.0
    t = ti.Vector([-u[1], u[0]])
    proj = t[0] * vp[0] + t[1] * vp[1]
    n_mag = ti.sqrt(normal[0] * normal[0] + normal[1] * normal[1])
    if proj < 0.0:
        proj = proj * -1.0
        t = t * -1.0
    th = ti.tanh(proj / (c.DYN_FRICTION * n_mag))
    friction = ((((c.FRICTION_SCALE * t) * -1.0) * c.DYN_FRICTION) * n_mag) * th
    return to_p, to_a, to_b, friction


@ti.func
def spring_force(u, d, rest, k):
    """Force on endpoint b of a spring with u = P_a - P_b, d = |u| (a receives its negative)."""
    return u * ((d - rest) * k / d)


@ti.func
def point_force(f_springs, v, contact, y):
    """Add drag, gravity, the substep's contact force and the analytic plane y = 0."""
    accel = free_point_force(f_springs, v, contact)
    if y < 0.0:
        accel = plane_force(accel, v, y)
    return accel


@ti.func
def free_point_force(f_springs, v, contact):
    """`point_force` without the analytic plane (branch-free, so loops over points vectorize)."""
    f = f_springs + v * (-c.VISCOUS_DRAG)
    f[1] += c.POINT_MASS * (-c.GRAVITY)
    f += contact
    return f / c.POINT_MASS


@ti.func
def plane_force(accel, v, y):
    """`free_point_force`'s result for a point below the analytic plane (y < 0): its stiff
    normal and Coulomb-like friction added. EvoGym adds them before dividing by the mass; with
    unit mass (the division is exact) the order makes no difference."""
    f = accel
    normal = y * (-c.K_PLANE)
    f[1] += normal
    f[0] += c.PLANE_FRICTION * (normal * ti.tanh((v[0] * normal) * c.DYN_FRICTION))
    return f


@ti.func
def driven_goal(a0, a1, two, rest0):
    """Goal length of a side driven by one actuator (action a0) or two (a0, then a1 when `two`):
    the mean of the actions clipped to [0.6, 1.6], times the rest length."""
    total = 0.0
    count = 1
    total += ti.min(ti.max(a0, c.ACTION_LOW), c.ACTION_HIGH)
    if two:
        total += ti.min(ti.max(a1, c.ACTION_LOW), c.ACTION_HIGH)
        count = 2
    return total * (rest0 / count)


@ti.func
def relaxed_rest_length(d, goal):
    """Rest length after one substep of convergence towards the goal length."""
    return d + (goal - d) * c.CONVERGENCE


CLAMP_SURE = 1e-4       # relative margin of `surely_unclamped`, far above round-off (f32 too)


@ti.func
def surely_unclamped(q, rest, lo, hi) -> bool:
    """A cheap exact pre-test of `clamp_correction`: True only if a spring with squared length
    q = u.u is inside [lo, hi] x rest by a relative margin no round-off of the sqrt, the
    division and the comparisons can bridge, so that `clamp_correction` would return no
    correction under either rule. False says nothing."""
    r_lo = rest * (lo * (1.0 + CLAMP_SURE))
    r_hi = rest * (hi * (1.0 - CLAMP_SURE))
    return r_lo * r_lo < q and q < r_hi * r_hi


@ti.func
def clamp_correction(u, d, rest, lo, hi, strict: ti.template()):
    """Length-clamp correction for a spring with vector u = P_a - P_b of length d.

    Returns (correction, active). `strict` selects EvoGym's soft rule (s > hi, s < lo);
    otherwise its rigid rule (s >= hi, s <= lo).
    """
    s = d / rest
    corr = ti.Vector([0.0, 0.0])
    active = False
    over = s > hi if ti.static(strict) else s >= hi
    under = s < lo if ti.static(strict) else s <= lo
    if over:
        corr = u * ((d - rest * hi) / (d * 2.0))
        active = True
    elif under:
        corr = u * ((d - rest * lo) / (d * 2.0))
        active = True
    return corr, active
