"""Camera geometry of the MAV camera, with no renderer attached: intrinsics, pose, back-projection.

Conventions: the camera sits at the MAV centre and looks along body x with body z up, so it
tilts with roll and pitch; `body_fixed=False` keeps only the yaw (a level gimbal). `fov_deg` is
the horizontal field of view; pixels are square. Depth is metres along the optical axis
(z-depth). Pixel (row v, column u) covers [u, u+1) x [v, v+1) and sees along the ray through
its centre. `mavca.render` draws images with these conventions; `mavca.baseline` back-projects
their depth without importing the renderer.
"""

from __future__ import annotations

import math

import numpy as np

from mavca import paper


def check_image_size(image_size: tuple[int, int]) -> tuple[int, int]:
    """(H, W) as two positive ints, or ValueError."""
    try:
        h, w = (int(v) for v in image_size)
    except (TypeError, ValueError):
        raise ValueError(f"image_size must be (H, W) positive ints, got {image_size!r}") from None
    if h <= 0 or w <= 0 or (h, w) != tuple(image_size):
        raise ValueError(f"image_size must be (H, W) positive ints, got {image_size!r}")
    return h, w


def vertical_fov_deg(image_size: tuple[int, int], fov_deg: float) -> float:
    """Vertical field of view of an (H, W) image with horizontal FoV fov_deg (square pixels)."""
    h, w = image_size
    return math.degrees(2.0 * math.atan(math.tan(math.radians(fov_deg) / 2.0) * h / w))


def camera_intrinsics(
    image_size: tuple[int, int], fov_deg: float
) -> tuple[float, float, float, float]:
    """(fx, fy, cx, cy) in pixels of an (H, W) image with horizontal FoV fov_deg.

    Pixel (row v, column u) covers [u, u+1) x [v, v+1); a camera-frame point (forward x, left y,
    up z) lands at u = cx - fx * y / x, v = cy - fy * z / x.
    """
    h, w = check_image_size(image_size)
    if not 0.0 < fov_deg < 180.0:
        raise ValueError(f"fov_deg must be in (0, 180), got {fov_deg}")
    fx = (w / 2.0) / math.tan(math.radians(fov_deg) / 2.0)
    return fx, fx, w / 2.0, h / 2.0


def camera_frame(
    position: np.ndarray, rotation: np.ndarray, body_fixed: bool = True
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Camera eye, forward and up unit vectors in the inertial frame.

    rotation is R (body -> inertial). Body-fixed: forward = body x, up = body z. Level gimbal:
    forward = the horizontal heading of body x, up = inertial z.
    """
    eye = np.asarray(position, dtype=float).reshape(3)
    r = np.asarray(rotation, dtype=float).reshape(3, 3)
    if body_fixed:
        forward, up = r[:, 0], r[:, 2]
    else:
        yaw = math.atan2(r[1, 0], r[0, 0])
        forward, up = np.array([math.cos(yaw), math.sin(yaw), 0.0]), np.array([0.0, 0.0, 1.0])
    return eye, forward / np.linalg.norm(forward), up / np.linalg.norm(up)


def backproject(
    depth: np.ndarray,
    position: np.ndarray,
    rotation: np.ndarray,
    fov_deg: float,
    body_fixed: bool = True,
    max_depth: float | None = None,
) -> np.ndarray:
    """Inertial points (N, 3) seen by the pixels of a z-depth image.

    Pixels at or beyond max_depth (default: 0.999 * the camera's far plane) are dropped; so are
    non-finite or non-positive depths.
    """
    d = np.asarray(depth, dtype=float)
    if d.ndim != 2:
        raise ValueError(f"depth must be a 2-D (H, W) array, got shape {d.shape}")
    fx, fy, cx, cy = camera_intrinsics(d.shape, fov_deg)
    limit = 0.999 * paper.CAMERA_FAR if max_depth is None else max_depth
    rows, cols = np.nonzero(np.isfinite(d) & (d > 0.0) & (d < limit))
    z = d[rows, cols]
    # camera frame: forward, left, up; pixel centres at +0.5
    left = -(cols + 0.5 - cx) / fx * z
    up = -(rows + 0.5 - cy) / fy * z
    eye, f, u = camera_frame(position, rotation, body_fixed)
    basis = np.stack([f, np.cross(u, f), u], axis=1)  # columns: forward, left, up
    return eye + np.stack([z, left, up], axis=1) @ basis.T


def frustum_planes(
    eye: np.ndarray,
    forward: np.ndarray,
    up: np.ndarray,
    image_size: tuple[int, int],
    fov_deg: float,
    near: float,
    far: float,
) -> tuple[np.ndarray, np.ndarray]:
    """A view frustum as plane normals (6, 3) and offsets (6,); inside: n.x + d >= 0."""
    left = np.cross(up, forward)
    th = math.tan(math.radians(fov_deg) / 2.0)
    tv = math.tan(math.radians(vertical_fov_deg(image_size, fov_deg)) / 2.0)
    normals = np.array(
        [
            forward * th - left,
            forward * th + left,
            forward * tv - up,
            forward * tv + up,
            forward,
            -forward,
        ]
    )
    offsets = -normals @ eye
    offsets[4] -= near
    offsets[5] += far
    return normals, offsets
