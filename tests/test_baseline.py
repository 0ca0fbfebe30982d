"""APF-CATF (Sec. IV-B): the pure steps on hand cases, then the controller in the env."""

import numpy as np
import pytest

from mavca import baseline, paper

ORIGIN = np.zeros(3)
V_D = np.array([2.0, 0.0, 0.0])


def test_voxelise_merges_and_centres():
    pts = np.array([[0.01, 0.01, 0.01], [0.2, 0.2, 0.2], [0.26, 0.0, 0.0], [-0.01, 0.0, 0.0]])
    centres = baseline.voxelise(pts, 0.25)
    expected = [[-0.125, 0.125, 0.125], [0.125, 0.125, 0.125], [0.375, 0.125, 0.125]]
    np.testing.assert_allclose(centres, expected)
    assert baseline.voxelise(np.empty((0, 3))).shape == (0, 3)


def test_peripheral_distances():
    voxels = np.array([[2.0, 0.0, 0.0], [1.0, 1.0, 1.0], [0.0, 0.0, 0.0]])
    d, n = baseline.peripheral_distances(ORIGIN, voxels, voxel=0.25, radius=0.3)
    np.testing.assert_allclose(d, [1.875 - 0.3, 0.875 * np.sqrt(3) - 0.3, -0.3])
    np.testing.assert_allclose(n[0], [-1, 0, 0])
    np.testing.assert_allclose(n[1], -np.ones(3) / np.sqrt(3))
    # A centre inside a voxel: direction from the voxel centre, here undefined -> zero vector.
    np.testing.assert_allclose(n[2], 0.0)


def test_cushion_weight():
    w = baseline.cushion_weight(np.array([6.0, 5.0, 3.0, 1.0, 0.2, -1.0]), 1.0, 5.0)
    np.testing.assert_allclose(w, [0.0, 0.0, 0.5, 1.0, 1.0, 1.0])


def test_tracking_law():
    v = baseline.tracking_velocity([1.0, -2.0, 0.5], [2.0, 0.0, 0.0], V_D, k_p=0.1)
    np.testing.assert_allclose(v, [2.1, 0.2, -0.05])


def test_avcfff_cushions_the_approach():
    ahead = np.array([[-1.0, 0.0, 0.0]])  # a voxel straight ahead: n points back to the MAV
    # d = 3: s = 0.5, w = 0.5; a_n = -2: half the approach speed is cancelled.
    v = baseline.avcfff(ORIGIN, ORIGIN, V_D, np.array([3.0]), ahead)
    np.testing.assert_allclose(v, [1.0, 0.0, 0.0])
    # Inside delta_1 the approach is cancelled entirely and k_push (0.5 m in) pushes back.
    v = baseline.avcfff(ORIGIN, ORIGIN, V_D, np.array([0.5]), ahead)
    np.testing.assert_allclose(v, [-paper.APF_K_PUSH * 0.5, 0.0, 0.0])


def test_avcfff_keeps_tangential_and_receding_motion():
    for n in ([0.0, -1.0, 0.0], [1.0, 0.0, 0.0]):  # obstacle beside, obstacle behind
        v = baseline.avcfff(ORIGIN, ORIGIN, V_D, np.array([2.0]), np.array([n]))
        np.testing.assert_allclose(v, V_D)


def test_avcfff_sums_normals_and_saturates():
    # Two voxels ahead-left and ahead-right: the lateral parts cancel, n_bar = -x.
    n = np.array([[-1.0, 1.0, 0.0], [-1.0, -1.0, 0.0]]) / np.sqrt(2)
    v = baseline.avcfff(ORIGIN, ORIGIN, V_D, np.array([3.0, 3.0]), n)
    np.testing.assert_allclose(v, [1.0, 0.0, 0.0], atol=1e-12)
    # Far off the line the tracking law exceeds 1.5 |v_d| = 3 m/s and is scaled back.
    p = np.array([0.0, -40.0, 0.0])
    v = baseline.avcfff(p, ORIGIN, V_D, np.array([4.9]), np.array([[0.0, 0.0, 1.0]]))
    np.testing.assert_allclose(v, np.array([2.0, 4.0, 0.0]) * 3.0 / np.sqrt(20.0))


def test_cascade():
    u = baseline.cascade([2.0, 0.0, 0.0], [1.9, 0.0, 0.0], [0.0, 0.1, 0.0], k_v=1.0, k_a=3.0)
    np.testing.assert_allclose(u, [0.3, -0.3, 0.0])
    u = baseline.cascade([2.0, -2.0, 0.0], np.zeros(3), np.zeros(3))
    np.testing.assert_allclose(u, [paper.J_MAX, -paper.J_MAX, 0.0])


def test_act_needs_depth():
    with pytest.raises(ValueError, match="with_depth=True"):
        baseline.APFCATF().act({"image": np.zeros((8, 8, 3), np.uint8)}, {})
    with pytest.raises(ValueError, match="delta_1"):
        baseline.APFCATF(delta_1=6.0)
