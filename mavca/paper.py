"""Every constant of the study in one place.

The first block is what the paper states (Brilli et al., ICRA 2023; section and equation
numbers are the paper's). The second block is what the paper leaves open: each value there is a
reconstruction [R], its reason in the comment beside it and in docs/deviations.md ("What the paper
leaves open"). The SAC hyperparameters the paper states (Sec. IV-A.3: Adam, batch 256, 10^6
steps, MLPs 256-128-64, ResNet-34) live in the `paper` profile, mavca/profiles/paper.yaml.
"""

from __future__ import annotations

import math

# --- Stated by the paper ---------------------------------------------------------------
F_S = 5.0  # controller rate f_s [Hz] (Sec. IV-A.1)
DT = 1.0 / F_S  # control period [s]
J_MAX = 2.0  # jerk saturation j_max [m/s^3] (Sec. IV-A.1)
MASS = 1.0  # MAV mass m [kg] (Sec. IV-A.1)
GRAVITY = 9.8  # |g| [m/s^2] (eq. 2)
E_P_MAX = 25.0  # position-error threshold e_p,max [m] (Sec. IV-C)
V_D_TRAIN = 2.0  # requested speed during training [m/s] (Sec. IV-A.1)
EVAL_SPEEDS = (2.0, 3.0, 3.5)  # requested speeds in evaluation [m/s] (Sec. IV-A.2)
X_MAX_CORRIDOR = 180.0  # [m] (Sec. IV-A.1)
X_MAX_FP = 90.0  # football pitch [m] (Sec. IV-A.2)
X_MAX_PG = 35.0  # playground [m] (Sec. IV-A.2)
CORRIDOR_LENGTH = 200.0  # [m] (Sec. IV-A.1)
CORRIDOR_WIDTH = 16.0  # [m]
CORRIDOR_HEIGHT = 10.0  # [m]
IMAGE_SIZE = (144, 256)  # camera (H, W) [px] (Sec. IV-A)
FOV_DEG = 90.0  # horizontal field of view [deg] (Sec. IV-A)
N_TRIALS = 10  # N_tr (Sec. IV-C)
START_Y_VARIANCE = 3.0  # y_n ~ N(0, 3) (Sec. IV-C)
JERK_NOISE_VARIANCE = 0.01  # additive jerk noise N(0, 0.01) (Sec. IV-C)
# APF-CATF gains (Sec. IV-B)
K_P = 0.1
K_V = 1.0
K_A = 3.0
DELTA_2 = 5.0  # keep-out radius [m]

# --- Reconstructed [R]: the paper does not state these -----------------------------------
MAV_RADIUS = 0.3  # collision sphere of the MAV [m]
FLOOR_Z = -2.0  # the MAV starts 2 m above the floor [m]
CORRIDOR_X0 = -10.0  # corridor starts 10 m behind the start point [m]
START_Y_STD = math.sqrt(START_Y_VARIANCE)  # N's second argument read as a variance
JERK_NOISE_STD = math.sqrt(JERK_NOISE_VARIANCE)  # likewise
CAMERA_NEAR = 0.05  # near clipping plane [m]
CAMERA_FAR = 60.0  # far clipping plane [m]
CAMERA_BODY_FIXED = True  # camera tilts with the body (False: level gimbal)
COLLISION_SUBSTEPS = 4  # capsule segments per control step for the swept-sphere test
ATTITUDE_SUBSTEPS = 20  # substeps of R' = R[w]x per control period
# APF-CATF: the AVCFFF cushion field (cited, not given, by the paper; no public code exists).
# Only obstacles within DELTA_2 shape the command: farther depth pixels only cost voxels.
APF_DEPTH_MAX = 20.0  # depth pixels beyond this are dropped [m]
APF_VOXEL = 0.25  # voxel size of V(t_i), finer than the MAV radius [m]
APF_DELTA_1 = 1.0  # inner radius of the cushion [m]
APF_K_PUSH = 1.5  # push-out gain inside delta_1 [m/s]
APF_V_MAX_FACTOR = 1.5  # |v_ref| <= factor * |v_d|
# S-DOD optimal path (eq. 12): the paper names an optimal path without its cost. Dijkstra on the
# ground-truth grid (obstacles inflated by the MAV radius, 26-connected), p_r(t_0) to p_r(T_max).
DOD_VOXEL = 0.5  # grid resolution: a 200 m corridor stays solvable once per scenario [m]
DOD_LAMBDA = 10.0  # edge cost = length * (1 + lambda * distance to the line): stay near the line
DOD_FLOOR = 0.01  # S-DOD uses max(d, floor) for d_opt and d_n; matters only where d_opt = 0 [m]
DOD_RATIO_MAX = 1.0  # S-DOD ratio clipped here: the paper calls 1.0 its maximum (eq. 12)
# Worlds (Sec. IV-A gives the corridor's size only): generator parameters of the scenes
WALL_THICKNESS = 0.5  # walls, floor and ceiling slabs, just outside the flyable region [m]
PANEL_SIZE = 5.0  # slabs split into ~5 m panels: pybullet maps a texture once per box face [m]
N_OBJECTS = (40, 70)  # objects per corridor, inclusive range: the line is blocked many times
OBJECT_SCALE = (0.7, 1.4)  # size scale of corridor objects: varied sizes from one catalog
LINE_FRACTION = 1.0 / 3.0  # at least this share of objects meets the line: avoidance is needed
LINE_MARGIN = 1.0  # "intersects the line" = comes within this distance of a point (x, 0, 0) [m]
START_CLEAR_X = 6.0  # no object closer than this to the start along x [m]
CORRIDOR_OBJECTS_X_END = 185.0  # no corridor object beyond this x [m]
PASSAGE_MIN = 2.0  # at every x a free gap in y at least this wide is left between objects [m]


def i_max_for(x_max: float, v_d: float) -> int:
    """Smallest integer i_max >= f_s * T_max with T_max = x_max / |v_d| (eq. 7)."""
    return math.ceil(F_S * x_max / v_d - 1e-9)
