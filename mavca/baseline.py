"""APF-CATF: the paper's modular baseline (Sec. IV-B, Fig. 4).

Three cascaded modules turn the current ground-truth depth image into a jerk command:

1. obstacle layer (eq. 9): the depth image is back-projected into the inertial frame and
   voxelised into V(t_i); with dist_min the distance from the MAV sphere to the nearest occupied
   voxel, the reference velocity is the tracking law -K_p (p - p_r) + v_d when dist_min > delta_2,
   else the AVCFFF cushion field `avcfff` (reconstructed: the paper cites it without giving it);
2. velocity layer (eq. 10): a_ref = K_v (v_ref - v);
3. acceleration layer (eq. 11): u = K_a (a_ref - a), clipped to +-j_max.

The voxel grid has no memory: it is rebuilt from every frame, as the paper writes V(t_i).
Every pure step (`depth_to_voxels`, `voxelise`, `peripheral_distances`, `cushion_weight`,
`avcfff`, `tracking_velocity`, `cascade`) works without an env; `tracking_action` is the
cascade without avoidance, from the env's state alone.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from mavca import paper
from mavca.camera import backproject

_DENSE_VOXELS = 8_000_000  # voxelise's dense-array path up to this many cells (8 MB)


# --- Perception: V(t_i) ------------------------------------------------------------------------
def voxelise(points: np.ndarray, voxel: float = paper.APF_VOXEL) -> np.ndarray:
    """Centres (M, 3) of the distinct voxels of edge `voxel` that contain at least one point."""
    pts = np.asarray(points, float).reshape(-1, 3)
    if len(pts) == 0:
        return np.empty((0, 3))
    keys = np.floor(pts / voxel).astype(np.int64)
    lo = keys.min(axis=0)
    span = keys.max(axis=0) - lo + 1
    flat = np.ravel_multi_index((keys - lo).T, span)
    size = int(np.prod(span))
    if size <= _DENSE_VOXELS:  # a dense occupancy array beats sorting (same, sorted, result)
        occupied = np.zeros(size, dtype=bool)
        occupied[flat] = True
        flat = np.flatnonzero(occupied)
    else:
        flat = np.unique(flat)
    return (np.stack(np.unravel_index(flat, span), axis=1) + lo + 0.5) * voxel


def depth_to_voxels(
    depth: np.ndarray,
    position: np.ndarray,
    rotation: np.ndarray,
    fov_deg: float = paper.FOV_DEG,
    voxel: float = paper.APF_VOXEL,
    max_depth: float = paper.APF_DEPTH_MAX,
    body_fixed: bool = paper.CAMERA_BODY_FIXED,
) -> np.ndarray:
    """V(t_i): back-project a depth image into the inertial frame, drop pixels beyond
    `max_depth`, and voxelise. Returns the occupied voxel centres (M, 3)."""
    d = np.asarray(depth, dtype=np.float32)
    points = backproject(d, position, rotation, fov_deg, body_fixed=body_fixed, max_depth=max_depth)
    return voxelise(points, voxel)


def peripheral_distances(
    position: np.ndarray,
    voxels: np.ndarray,
    voxel: float = paper.APF_VOXEL,
    radius: float = paper.MAV_RADIUS,
) -> tuple[np.ndarray, np.ndarray]:
    """Distance d_j from the MAV sphere surface to each voxel cube's surface, and the unit
    vectors n_j from each voxel to the MAV.

    n_j points from the voxel's closest point to the MAV centre (the face normal when the MAV
    faces a face); for a centre inside the cube it falls back to the voxel-centre direction.
    d_j is negative when the sphere overlaps the voxel.
    """
    p = np.asarray(position, float)
    delta = p - np.asarray(voxels, float).reshape(-1, 3)
    outside = np.sign(delta) * np.maximum(np.abs(delta) - voxel / 2.0, 0.0)
    gap = np.linalg.norm(outside, axis=1)
    inside = gap == 0.0
    outside[inside] = delta[inside]
    norm = np.linalg.norm(outside, axis=1, keepdims=True)
    n = np.divide(outside, norm, out=np.zeros_like(outside), where=norm > 0)
    return gap - radius, n


# --- Obstacle layer (eq. 9) --------------------------------------------------------------------
def cushion_weight(
    d: np.ndarray | float, delta_1: float = paper.APF_DELTA_1, delta_2: float = paper.DELTA_2
) -> np.ndarray:
    """Smoothstep w = 3s^2 - 2s^3 with s = clip((delta_2 - d) / (delta_2 - delta_1), 0, 1):
    0 at the keep-out radius delta_2, 1 inside the inner radius delta_1."""
    s = np.clip((delta_2 - np.asarray(d, float)) / (delta_2 - delta_1), 0.0, 1.0)
    return 3.0 * s**2 - 2.0 * s**3


def tracking_velocity(
    position: np.ndarray, reference: np.ndarray, v_d: np.ndarray, k_p: float = paper.K_P
) -> np.ndarray:
    """Eq. 9, first case: -K_p (p - p_r) + v_d."""
    return -k_p * (np.asarray(position, float) - reference) + np.asarray(v_d, float)


def avcfff(
    position: np.ndarray,
    reference: np.ndarray,
    v_d: np.ndarray,
    d: np.ndarray,
    n: np.ndarray,
    k_p: float = paper.K_P,
    delta_1: float = paper.APF_DELTA_1,
    delta_2: float = paper.DELTA_2,
    k_push: float = paper.APF_K_PUSH,
    v_max_factor: float = paper.APF_V_MAX_FACTOR,
) -> np.ndarray:
    """The cushion field v_avcfff(p, V) of eq. 9, second case, reconstructed: the paper cites
    AVCFFF without giving it, and no public code exists.

    With w_j the cushion weight of voxel j (peripheral distance d_j, unit vector n_j voxel->MAV),
    n_bar = normalise(sum_j w_j n_j), w_bar = w(dist_min), v_nom the tracking law and
    a_n = n_bar . v_nom:
        v = v_nom - w_bar min(a_n, 0) n_bar + k_push max(0, (delta_1 - dist_min) / delta_1) n_bar,
    then saturated to |v| <= v_max_factor |v_d|. The approach component is cancelled
    progressively, the tangential one kept, and inside delta_1 the MAV is pushed out.
    """
    v_nom = tracking_velocity(position, reference, v_d, k_p)
    d = np.asarray(d, float).reshape(-1)
    if len(d) == 0:
        return v_nom
    weights = cushion_weight(d, delta_1, delta_2)
    total = (weights[:, None] * np.asarray(n, float).reshape(-1, 3)).sum(axis=0)
    norm = np.linalg.norm(total)
    if norm == 0.0:  # no voxel inside delta_2, or their pushes cancel exactly
        return _saturate(v_nom, v_max_factor * np.linalg.norm(v_d))
    n_bar = total / norm
    dist_min = float(d.min())
    w_bar = float(cushion_weight(dist_min, delta_1, delta_2))
    a_n = float(n_bar @ v_nom)
    push = k_push * max(0.0, (delta_1 - dist_min) / delta_1)
    v = v_nom - w_bar * min(a_n, 0.0) * n_bar + push * n_bar
    return _saturate(v, v_max_factor * np.linalg.norm(v_d))


def _saturate(v: np.ndarray, v_max: float) -> np.ndarray:
    speed = np.linalg.norm(v)
    return v * (v_max / speed) if speed > v_max else v


# --- Velocity and acceleration layers (eq. 10, 11) ---------------------------------------------
def cascade(
    v_ref: np.ndarray,
    velocity: np.ndarray,
    acceleration: np.ndarray,
    k_v: float = paper.K_V,
    k_a: float = paper.K_A,
    j_max: float = paper.J_MAX,
) -> np.ndarray:
    """Eq. 10 then eq. 11: a_ref = K_v (v_ref - v); u = K_a (a_ref - a), clipped to +-j_max."""
    a_ref = k_v * (np.asarray(v_ref, float) - velocity)
    return np.clip(k_a * (a_ref - np.asarray(acceleration, float)), -j_max, j_max)


def tracking_action(
    state: np.ndarray,
    k_p: float = paper.K_P,
    k_v: float = paper.K_V,
    k_a: float = paper.K_A,
    j_max: float = paper.J_MAX,
) -> np.ndarray:
    """The tracking cascade without avoidance (eq. 9 first case, 10, 11) from the env's 12-d
    state [e_p, e_v, v, a], as an action u / j_max in [-1, 1]^3.

    Relative to the moving reference (e_p = p - p_r, e_v = v - v_d) the tracking law is
    v_ref - v_d = -K_p e_p, and eq. 10 needs only v_ref - v = (v_ref - v_d) - e_v.
    """
    s = np.asarray(state, float)
    e_p, e_v, a = s[0:3], s[3:6], s[9:12]
    v_ref_rel = tracking_velocity(e_p, np.zeros(3), np.zeros(3), k_p)
    return cascade(v_ref_rel, e_v, a, k_v, k_a, j_max) / j_max


# --- The controller ----------------------------------------------------------------------------
class APFCATF:
    """APF-CATF (Sec. IV-B): depth -> V(t_i) -> eq. 9 (tracking or AVCFFF) -> eq. 10 -> eq. 11.

    Needs an env made with `with_depth=True`. `act(obs, info)` reads the depth image from `obs`
    and position, reference, v_d, velocity, acceleration, rotation and fov_deg from `info`, and
    returns the action u / j_max in [-1, 1]^3. The paper's gains (K_p, K_v, K_a, delta_2) and the
    reconstructed constants (the rest) are constructor arguments.

    After each call, `last` holds the step's diagnostics: dist_min, mode ("track" | "avcfff"),
    n_voxels, v_ref, u.
    """

    def __init__(
        self,
        k_p: float = paper.K_P,
        k_v: float = paper.K_V,
        k_a: float = paper.K_A,
        delta_2: float = paper.DELTA_2,
        delta_1: float = paper.APF_DELTA_1,
        k_push: float = paper.APF_K_PUSH,
        v_max_factor: float = paper.APF_V_MAX_FACTOR,
        voxel: float = paper.APF_VOXEL,
        max_depth: float = paper.APF_DEPTH_MAX,
        radius: float = paper.MAV_RADIUS,
        j_max: float = paper.J_MAX,
        body_fixed: bool = paper.CAMERA_BODY_FIXED,
    ) -> None:
        if not 0.0 < delta_1 < delta_2:
            raise ValueError(
                f"need 0 < delta_1 < delta_2, got delta_1={delta_1}, delta_2={delta_2}"
            )
        self.k_p, self.k_v, self.k_a, self.j_max = k_p, k_v, k_a, j_max
        self.delta_1, self.delta_2 = delta_1, delta_2
        self.k_push, self.v_max_factor = k_push, v_max_factor
        self.voxel, self.max_depth, self.radius = voxel, max_depth, radius
        self.body_fixed = body_fixed
        self.last: dict = {}

    def reset(self) -> None:
        """Forget the last step's diagnostics (the controller itself is memoryless)."""
        self.last = {}

    def act(self, obs: Mapping[str, np.ndarray], info: Mapping) -> np.ndarray:
        """One control step: the action u / j_max in [-1, 1]^3 (float32)."""
        if "depth" not in obs:
            raise ValueError(
                "APFCATF needs the depth image: make the env with with_depth=True "
                f"(observation keys: {sorted(obs)})"
            )
        p = np.asarray(info["position"], float)
        voxels = depth_to_voxels(
            obs["depth"],
            p,
            info["rotation"],
            info.get("fov_deg", paper.FOV_DEG),
            self.voxel,
            self.max_depth,
            self.body_fixed,
        )
        d, n = peripheral_distances(p, voxels, self.voxel, self.radius)
        dist_min = float(d.min()) if len(d) else np.inf
        if dist_min > self.delta_2:
            mode = "track"
            v_ref = tracking_velocity(p, info["reference"], info["v_d"], self.k_p)
        else:
            mode = "avcfff"
            near = d <= self.delta_2
            v_ref = avcfff(
                p,
                info["reference"],
                info["v_d"],
                d[near],
                n[near],
                self.k_p,
                self.delta_1,
                self.delta_2,
                self.k_push,
                self.v_max_factor,
            )
        u = cascade(v_ref, info["velocity"], info["acceleration"], self.k_v, self.k_a, self.j_max)
        self.last = dict(dist_min=dist_min, mode=mode, n_voxels=len(voxels), v_ref=v_ref, u=u)
        return (u / self.j_max).astype(np.float32)
