"""Robot-local struct types of the fast driver, sized by the batch's padding.

`body` holds a robot's static description, `state` what persists between substeps and `scratch`
per-substep intermediates; sizes are compile-time constants, so Taichi keeps them in local
arrays that never alias global fields.
"""

import taichi as ti

# surface voxels per block of the contact broad phase of large scenes (`substep.collide_pairs`)
VOXEL_BLOCK = 8


def voxel_blocks(n_voxels: int) -> int:
    return (n_voxels + VOXEL_BLOCK - 1) // VOXEL_BLOCK


# Robots of more points than this run on views of the global arrays (`voxtaichi.physics.views`):
# local structs of a few hundred points take LLVM minutes to compile.
LOCAL_POINTS_MAX = 128


class LocalLayout:
    """Struct types for robots of at most `n_points` points, `n_springs` springs, `n_voxels`;
    `block_dim`: robots per block of the driver's parallel loop. `global_state`: the robots
    are too large for local structs (more than LOCAL_POINTS_MAX points) and run on views."""

    def __init__(self, n_points: int, n_springs: int, n_voxels: int, real, block_dim: int = 2):
        self.real, self.block_dim = real, block_dim
        self.n_points, self.n_voxels = n_points, n_voxels
        self.global_state = n_points > LOCAL_POINTS_MAX
        mat = ti.types.matrix
        vec = ti.types.vector
        self.body_type = ti.types.struct(
            n_points=ti.i32, n_springs=ti.i32, n_surface=ti.i32, n_rigid=ti.i32,
            n_fixed=ti.i32, anchor_base=ti.i32, world=ti.i32, fixed=vec(n_points, ti.i32),
            a=vec(n_springs, ti.i32), b=vec(n_springs, ti.i32), rest0=vec(n_springs, real),
            k=vec(n_springs, real), act=mat(n_springs, 2, ti.i32),
            corner=mat(n_voxels, 4, ti.i32), side=mat(n_voxels, 4, ti.i32),
            surf=mat(n_voxels, 4, ti.i32), cell=mat(n_voxels, 2, ti.i32),
            surface_voxel=vec(n_voxels, ti.i32), obj=vec(n_voxels, ti.i32),
            far=vec(n_voxels, ti.i64), surface_corners=vec(n_voxels, ti.i64),
            surface_corner_bit=mat(n_voxels, 4, ti.i64), rigid=vec(4 * n_voxels, ti.i32))
        self.state_type = ti.types.struct(
            x=mat(n_points, 2, real), v=mat(n_points, 2, real), x_prev=mat(n_points, 2, real),
            v_true=mat(n_points, 2, real), rest=vec(n_springs, real), goal=vec(n_springs, real))
        self.scratch_type = ti.types.struct(
            contact=mat(n_points, 2, real), force=mat(n_points, 2, real),
            xs=mat(n_points, 2, real), vs=mat(n_points, 2, real), sum_x=mat(n_points, 2, real),
            sum_v=mat(n_points, 2, real), accel=mat(n_points, 2, real),
            spring_f=mat(n_springs, 2, real), spring_corr=mat(n_springs, 2, real),
            box=mat(n_voxels, 4, real), near=vec(n_voxels, ti.i64),
            voxel_block_box=mat(voxel_blocks(n_voxels), 4, real),
            highest_after=vec(n_voxels, real),
            corner_x=mat(n_voxels, 4, real), corner_y=mat(n_voxels, 4, real))
