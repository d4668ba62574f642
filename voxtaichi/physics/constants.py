"""EvoGym 2.0 (simulator v2.2.5) constants, in simulator units (one voxel is 0.1 x 0.1).

Derived thresholds are written as the same expressions EvoGym evaluates, so that the rounded
double values agree bit for bit.
"""

VOXEL_SIZE = 0.1
DT = 1e-4
SUBSTEPS = 30                      # physics substeps per env step
POINT_MASS = 1.0

K_RIGID_SIDE = 300000000.0 / 3.5
K_RIGID_DIAG = K_RIGID_SIDE / 2.0
K_ACT_SIDE = 300000000.0 / 5
K_ACT_DIAG = K_ACT_SIDE / 2.0
K_SOFT_SIDE = 300000000.0 / 6
K_SOFT_DIAG = K_SOFT_SIDE / 4.0

VISCOUS_DRAG = 0.1
GRAVITY = 110.0
K_PLANE = 2000000.0 * 7            # analytic plane y = 0 (reached only off the ground object)
PLANE_FRICTION = -10 * 0.2         # coefficient of the plane's tangential law
K_CONTACT = 300000.0 * 7
CONTACT_DAMPING = 140.0
CONTACT_OFFSET = 0.005
DYN_FRICTION = 0.2
FRICTION_SCALE = 150.0 * 8
CONVERGENCE = 0.006                # rest length moves this fraction towards its goal per substep

SOFT_CLAMP_HI = 1 + 0.25           # all springs: length kept within [0.75, 1.25] x rest
SOFT_CLAMP_LO = 1 - 0.25
SOFT_CLAMP_GAIN = 0.8
RIGID_CLAMP_HI = 1 + 0.03          # sides of rigid voxels: within [0.97, 1.03] x rest
RIGID_CLAMP_LO = 1 - 0.03
RIGID_CLAMP_GAIN = 0.5

PARALLEL_EPS = 0.0001              # |det| below this: segments count as parallel
DEGENERATE_EDGE = 0.000001
FAR_DISTANCE = 1000.0
DIVERGED = 1e30                    # |x| or |v| not below this (or NaN): the state has diverged

ACTION_LOW, ACTION_HIGH = 0.6, 1.6  # actions are clipped to this range (the MLP's output is
                                    # ACTION_LOW + sigmoid, inside it)

# Walker-v0 world: a 100 x 1 ground of fixed voxels with its bottom-left at cell (0, 0) (built
# by `voxtaichi.terrain.Terrain.flat`; the simulator reads the terrain as data); the robot's
# body array has its bottom-left at cell (1, 1).
GROUND_CELLS = 100
ROBOT_CELL_X, ROBOT_CELL_Y = 1, 1
