"""Robot b's rows of the simulator's global arrays, indexed as the robot-local structs are.

The fast driver copies a robot into local structs (`voxtaichi.physics.layout`), whose size is
fixed at compile time; LLVM's compile time grows with it, past minutes for scenes of a few
hundred points (soft terrain, Traverser's blocks). For those, `substep`'s functions run on views
instead: `st.x[p, d]` reads and writes `state[b, 0, p, d]`, `body.a[s]` reads
`spring_i[b, s, 0]`, and so on. The functions are the same Taichi code either way (they take
their structs by `ti.template()`); views are built while the kernel compiles.
"""

from __future__ import annotations

from taichi.lang import impl


def compile_time(func):
    """Marks `func` as plain Python that kernels call while they compile: Taichi warns about
    calls of functions it does not know, unless they carry this attribute (set to False, so
    that it still runs them as Python)."""
    func._is_taichi_function = False
    return func


class Rows:
    """`array[lead..., index..., column]`, or with `shift`, the last index shifted by it."""

    def __init__(self, array, lead: tuple, n: int | None = None, column=None, shift: int = 0):
        self.array, self.lead, self.n, self.column, self.shift = array, lead, n, column, shift

    def __getitem__(self, index):
        index = index if isinstance(index, tuple) else (index,)
        if self.shift:
            index = index[:-1] + (index[-1] + self.shift,)
        if self.column is not None:
            index = index + (self.column,)
        return impl.subscript(None, self.array, *self.lead, *index)


class View:
    """A struct-like bundle of `Rows` and scalars."""

    def __init__(self, **members):
        self.__dict__.update(members)


@compile_time
def body_view(b, counts, spring_i, spring_f, voxel_i, rigid, fixed) -> View:
    """Robot b's static description (the members of `LocalLayout.body_type`)."""
    from voxtaichi.physics.simulator import (COUNTS, VOXEL_CELL, VOXEL_CORNERS, VOXEL_OBJECT,
                                             VOXEL_SIDES, VOXEL_SURFACE, VOXEL_SURFACE_LIST)
    lead = (b,)
    count = [impl.subscript(None, counts, b, k) for k in range(COUNTS)]
    return View(
        n_points=count[0], n_springs=count[1], n_surface=count[2], n_rigid=count[3],
        n_fixed=count[4], anchor_base=count[5], world=count[6], fixed=Rows(fixed, lead),
        a=Rows(spring_i, lead, column=0), b=Rows(spring_i, lead, column=1),
        act=Rows(spring_i, lead, shift=2), rest0=Rows(spring_f, lead, column=0),
        k=Rows(spring_f, lead, column=1), corner=Rows(voxel_i, lead, shift=VOXEL_CORNERS),
        side=Rows(voxel_i, lead, shift=VOXEL_SIDES), surf=Rows(voxel_i, lead, shift=VOXEL_SURFACE),
        cell=Rows(voxel_i, lead, shift=VOXEL_CELL),
        surface_voxel=Rows(voxel_i, lead, column=VOXEL_SURFACE_LIST),
        obj=Rows(voxel_i, lead, column=VOXEL_OBJECT), rigid=Rows(rigid, lead))


@compile_time
def state_view(b, state, spring_state, n_points: int) -> View:
    """Robot b's persistent state (the members of `LocalLayout.state_type`)."""
    return View(x=Rows(state, (b, 0), n_points), v=Rows(state, (b, 1), n_points),
                x_prev=Rows(state, (b, 2), n_points), v_true=Rows(state, (b, 3), n_points),
                rest=Rows(spring_state, (b,), column=0), goal=Rows(spring_state, (b,), column=1))


SCRATCH_POINTS = ("contact", "force", "xs", "vs", "sum_x", "sum_v", "accel")
SCRATCH_SPRINGS = ("spring_f", "spring_corr")


@compile_time
def scratch_view(b, points, springs, boxes, near, block_boxes, n_points: int, n_voxels: int) -> View:
    """Robot b's per-substep intermediates (the members of `LocalLayout.scratch_type`), in
    global arrays [N, 7, P, 2] (`SCRATCH_POINTS`), [N, 2, S, 2] (`SCRATCH_SPRINGS`), [N, V, 4],
    [N, V] and [N, blocks of V, 4]."""
    members = {name: Rows(points, (b, k), n_points) for k, name in enumerate(SCRATCH_POINTS)}
    members.update({name: Rows(springs, (b, k)) for k, name in enumerate(SCRATCH_SPRINGS)})
    return View(box=Rows(boxes, (b,), n_voxels), near=Rows(near, (b,)),
                voxel_block_box=Rows(block_boxes, (b,)), **members)
