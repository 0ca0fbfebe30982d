"""Camera geometry (mavca.camera): closed forms, back-projection, frustum; no renderer needed."""

import math
import subprocess
import sys

import numpy as np
import pytest

from mavca import paper
from mavca.camera import (
    backproject,
    camera_frame,
    camera_intrinsics,
    check_image_size,
    frustum_planes,
    vertical_fov_deg,
)
from mavca.worlds.primitives import rpy_to_matrix


def test_intrinsics_of_the_paper_camera():
    fx, fy, cx, cy = camera_intrinsics(paper.IMAGE_SIZE, paper.FOV_DEG)
    assert (fx, fy, cx, cy) == pytest.approx((128.0, 128.0, 128.0, 72.0))
    assert vertical_fov_deg(paper.IMAGE_SIZE, 90.0) == pytest.approx(
        math.degrees(2 * math.atan(144 / 256))
    )
    with pytest.raises(ValueError, match="fov_deg"):
        camera_intrinsics((144, 256), 180.0)
    for bad in [(0, 64), (36.5, 64), (36,), "36x64"]:
        with pytest.raises(ValueError, match="image_size"):
            check_image_size(bad)
    assert check_image_size([36, 64]) == (36, 64)


def test_backproject_drops_far_pixels_and_keeps_geometry():
    depth = np.full((4, 8), paper.CAMERA_FAR, dtype=np.float32)
    depth[1, 2] = 3.0
    depth[2, 5] = 25.0
    assert len(backproject(depth, np.zeros(3), np.eye(3), 90.0)) == 2
    (p,) = backproject(depth, np.zeros(3), np.eye(3), 90.0, max_depth=20.0)
    fx, fy, cx, cy = camera_intrinsics((4, 8), 90.0)
    np.testing.assert_allclose(p, [3.0, -(2.5 - cx) / fx * 3.0, -(1.5 - cy) / fy * 3.0])
    with pytest.raises(ValueError, match="depth"):
        backproject(np.zeros(5), np.zeros(3), np.eye(3), 90.0)


def test_backprojected_points_reproject_onto_their_pixels():
    """Back-projection inverts the pinhole model of camera_intrinsics, for any pose."""
    rng = np.random.default_rng(0)
    size = (6, 10)
    depth = rng.uniform(1.0, 30.0, size)
    position, rot = np.array([1.0, -2.0, 0.5]), rpy_to_matrix(0.2, -0.3, 1.1)
    for body_fixed in (True, False):
        points = backproject(depth, position, rot, 90.0, body_fixed=body_fixed)
        eye, f, up = camera_frame(position, rot, body_fixed)
        left = np.cross(up, f)
        d = points - eye
        fx, fy, cx, cy = camera_intrinsics(size, 90.0)
        u = cx - fx * (d @ left) / (d @ f)
        v = cy - fy * (d @ up) / (d @ f)
        rows, cols = np.mgrid[0 : size[0], 0 : size[1]]
        np.testing.assert_allclose(u, cols.ravel() + 0.5, atol=1e-9)
        np.testing.assert_allclose(v, rows.ravel() + 0.5, atol=1e-9)
        np.testing.assert_allclose(d @ f, depth.ravel(), atol=1e-9)  # z-depth


def test_level_gimbal_keeps_only_the_yaw():
    rot = rpy_to_matrix(0.4, -0.3, 0.7)
    _, f, up = camera_frame(np.zeros(3), rot, body_fixed=False)
    np.testing.assert_allclose(f, [math.cos(0.7), math.sin(0.7), 0.0], atol=1e-12)
    np.testing.assert_allclose(up, [0.0, 0.0, 1.0])
    _, f, up = camera_frame(np.zeros(3), rot, body_fixed=True)
    np.testing.assert_allclose(f, rot[:, 0])
    np.testing.assert_allclose(up, rot[:, 2])


def test_frustum_contains_exactly_the_points_in_view():
    size, fov, near, far = (36, 64), 90.0, 0.5, 40.0
    eye, f, up = camera_frame(np.array([2.0, 1.0, 0.0]), rpy_to_matrix(0.1, 0.2, -0.5))
    normals, offsets = frustum_planes(eye, f, up, size, fov, near, far)
    left = np.cross(up, f)
    th = math.tan(math.radians(fov) / 2)
    tv = math.tan(math.radians(vertical_fov_deg(size, fov)) / 2)
    rng = np.random.default_rng(1)
    x, y, z = rng.uniform([-5, -60, -40], [60, 60, 40], (5000, 3)).T  # camera frame
    points = eye + np.outer(x, f) + np.outer(y, left) + np.outer(z, up)
    inside = np.all(points @ normals.T + offsets >= 0, axis=1)
    expected = (x >= near) & (x <= far) & (np.abs(y) <= th * x) & (np.abs(z) <= tv * x)
    np.testing.assert_array_equal(inside, expected)
    assert 100 < inside.sum() < 4900


def test_camera_module_does_not_import_the_renderer():
    code = "import sys, mavca.camera, mavca.baseline; print('pybullet' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
