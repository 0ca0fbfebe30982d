"""Collider: exact primitive geometry, swept-sphere test, distances against closed forms."""

import numpy as np
import pytest

from mavca import paper
from mavca.collide import Collider
from mavca.worlds.primitives import Primitive, World, rpy_to_matrix

R = 0.3  # MAV radius used throughout


def world_of(*prims: Primitive) -> World:
    return World("test", tuple(prims), ((-20, -20, -20), (20, 20, 20)), 10.0)


def box_distance(p, centre, half, rot, radius=R):
    """Closed form: sphere surface to an oriented box, for p outside the box."""
    local = rot.T @ (np.asarray(p, float) - centre)
    return float(np.linalg.norm(local - np.clip(local, -half, half)) - radius)


def cylinder_distance(p, centre, r_cyl, half_height, rot, radius=R):
    """Closed form: sphere surface to a cylinder (axis local z), for p outside it."""
    local = rot.T @ (np.asarray(p, float) - centre)
    radial, axial = np.hypot(local[0], local[1]), abs(local[2])
    return float(np.hypot(max(radial - r_cyl, 0.0), max(axial - half_height, 0.0)) - radius)


UNIT_BOX = Primitive("box", (2.0, 0.0, 0.0), (0.5, 0.5, 0.5))


def test_sphere_just_outside_box_is_free_just_inside_collides():
    c = Collider(world_of(UNIT_BOX), R)
    face = 1.5  # the box's -x face
    assert not c.collides([face - R - 1e-3, 0.0, 0.0])
    assert c.collides([face - R + 1e-3, 0.0, 0.0])
    assert not c.collides([2.0, 0.5 + R + 1e-3, 0.0])  # beside the +y face
    assert c.collides([2.0, 0.5 + R - 1e-3, 0.0])


def test_default_radius_is_the_paper_constant():
    assert Collider(world_of(UNIT_BOX)).radius == paper.MAV_RADIUS


def test_fast_mav_cannot_tunnel_through_a_thin_plate():
    """3.5 m/s at dt = 0.2 s: 0.7 m between samples; a 2 cm plate between them is found."""
    plate = Primitive("box", (0.35, 0.0, 0.0), (0.01, 2.0, 2.0))
    c = Collider(world_of(plate), R)
    step = 3.5 * paper.DT
    assert step == pytest.approx(0.7)
    assert not c.collides([0.0, 0.0, 0.0]) and not c.collides([step, 0.0, 0.0])  # both samples free
    hit, point = c.sweep(np.array([[0.0, 0.0, 0.0], [step, 0.0, 0.0]]))
    assert hit
    np.testing.assert_allclose(point, [0.34, 0.0, 0.0], atol=2e-3)  # first touch on the near face
    # the same step cut into the env's sub-steps
    path = np.linspace([0.0, 0.0, 0.0], [step, 0.0, 0.0], paper.COLLISION_SUBSTEPS + 1)
    assert c.sweep(path)[0]


def test_sweep_passing_beside_a_box_is_free_grazing_it_hits():
    c = Collider(world_of(UNIT_BOX), R)
    y_free, y_hit = 0.5 + R + 1e-3, 0.5 + R - 1e-3
    assert c.sweep(np.array([[0.0, y_free, 0.0], [4.0, y_free, 0.0]])) == (False, None)
    hit, point = c.sweep(np.array([[0.0, y_hit, 0.0], [4.0, y_hit, 0.0]]))
    assert hit
    assert 1.5 - 1e-3 <= point[0] <= 1.5 + 2e-2 and point[1] == pytest.approx(0.5, abs=2e-3)


def test_sweep_reports_the_first_segment_that_hits():
    near = Primitive("box", (3.0, 0.0, 0.0), (0.1, 1.0, 1.0))
    far = Primitive("box", (6.0, 0.0, 0.0), (0.1, 1.0, 1.0))
    c = Collider(world_of(near, far), R)
    hit, point = c.sweep(np.array([[0.0, 0, 0], [2.0, 0, 0], [4.0, 0, 0], [8.0, 0, 0]]))
    assert hit and point[0] == pytest.approx(2.9, abs=2e-3)
    # a path that starts past the near box meets the far one
    hit, point = c.sweep(np.array([[4.0, 0, 0], [8.0, 0, 0]]))
    assert hit and point[0] == pytest.approx(5.9, abs=2e-3)


def test_sweep_degenerate_inputs():
    c = Collider(world_of(UNIT_BOX), R)
    assert c.sweep(np.array([[2.0, 0.0, 0.0]]))[0]  # one point: a sphere test
    assert not c.sweep(np.array([[0.0, 0.0, 0.0]]))[0]
    assert c.sweep(np.array([[1.4, 0.0, 0.0], [1.4, 0.0, 0.0]]))[0]  # zero-length segment
    for bad in (np.zeros((0, 3)), np.zeros((3, 2)), np.zeros(3), np.array([[np.nan, 0, 0]] * 2)):
        with pytest.raises(ValueError, match="points"):
            c.sweep(bad)
    with pytest.raises(ValueError, match="radius"):
        Collider(world_of(UNIT_BOX), 0.0)


def test_distance_sphere_to_box_matches_closed_form():
    c = Collider(world_of(UNIT_BOX), R)
    assert c.distance([0.0, 0.0, 0.0]) == pytest.approx(1.5 - R, abs=1e-6)  # face
    assert c.distance([0.5, 1.0, 0.0]) == pytest.approx(np.hypot(1.0, 0.5) - R, abs=1e-6)  # edge
    corner = np.linalg.norm([1.0, 1.2, 0.9] - np.array([1.5, 0.5, 0.5])) - R
    assert c.distance([1.0, 1.2, 0.9]) == pytest.approx(corner, abs=1e-6)
    rng = np.random.default_rng(0)
    half = np.array([0.5, 0.5, 0.5])
    for p in rng.uniform(-2.0, 6.0, size=(50, 3)):
        exact = box_distance(p, np.array(UNIT_BOX.position), half, np.eye(3))
        if exact > 1e-3:
            assert c.distance(p) == pytest.approx(exact, abs=1e-6)


def test_distance_to_rotated_box_matches_closed_form():
    rpy = (0.3, -0.4, np.pi / 4)
    box = Primitive("box", (1.0, 2.0, 0.5), (1.0, 0.2, 0.6), rpy=rpy)
    c = Collider(world_of(box), R)
    rot, centre, half = rpy_to_matrix(*rpy), np.array(box.position), np.array(box.size)
    # straight out of the rotated +y face
    p = centre + rot @ np.array([0.0, 0.2 + 1.0, 0.0])
    assert c.distance(p) == pytest.approx(1.0 - R, abs=1e-6)
    rng = np.random.default_rng(1)
    checked = 0
    for p in rng.uniform(-3.0, 5.0, size=(80, 3)):
        exact = box_distance(p, centre, half, rot)
        if exact > 1e-3:
            assert c.distance(p) == pytest.approx(exact, abs=1e-6)
            checked += 1
        elif exact < -1e-3:
            assert c.collides(p) and c.distance(p) <= 0.0
    assert checked > 40


def test_distance_to_rotated_cylinder_matches_closed_form():
    rpy = (np.pi / 2, 0.0, 0.6)  # axis tipped over into the horizontal plane
    cyl = Primitive("cylinder", (0.0, 0.0, 1.0), (0.4, 1.5), rpy=rpy)
    c = Collider(world_of(cyl), R)
    rot, centre = rpy_to_matrix(*rpy), np.array(cyl.position)
    axis = rot[:, 2]
    # beyond the end cap along the axis, and beside the middle
    assert c.distance(centre + axis * 2.5) == pytest.approx(2.5 - 1.5 - R, abs=1e-6)
    side = np.cross(axis, [0.0, 0.0, 1.0])
    side /= np.linalg.norm(side)
    assert c.distance(centre + side * 1.4) == pytest.approx(1.4 - 0.4 - R, abs=1e-6)
    rng = np.random.default_rng(2)
    checked = 0
    for p in rng.uniform(-3.0, 3.0, size=(80, 3)):
        exact = cylinder_distance(p, centre, 0.4, 1.5, rot)
        if exact > 1e-3:
            assert c.distance(p) == pytest.approx(exact, abs=1e-6)
            checked += 1
        elif exact < -1e-3:
            assert c.collides(p)
    assert checked > 40


def test_sphere_primitive_and_nearest_of_several():
    ball = Primitive("sphere", (0.0, 3.0, 0.0), (0.5,))
    c = Collider(world_of(ball, UNIT_BOX), R)
    assert c.distance([0.0, 0.0, 0.0]) == pytest.approx(min(3.0 - 0.5, 1.5) - R, abs=1e-6)
    assert c.distance([0.0, 1.8, 0.0]) == pytest.approx(1.2 - 0.5 - R, abs=1e-6)
    assert c.collides([0.0, 2.3, 0.0]) and not c.collides([0.0, 2.1, 0.0])


def test_distance_is_not_positive_when_touching_and_inf_in_an_empty_world():
    c = Collider(world_of(UNIT_BOX), R)
    assert c.distance([1.3, 0.0, 0.0]) < 0.0  # overlapping by 0.1 m
    assert c.distance([2.0, 0.0, 0.0]) == pytest.approx(-(0.5 + R), abs=1e-3)  # centre inside
    empty = Collider(world_of(), R)
    assert empty.distance([0.0, 0.0, 0.0]) == float("inf")
    assert not empty.collides([0.0, 0.0, 0.0])
    assert empty.sweep(np.array([[0.0, 0, 0], [1.0, 0, 0]])) == (False, None)


def test_broad_phase_agrees_with_brute_force():
    """Many random oriented boxes: the AABB-tree answers equal the per-box closed forms."""
    rng = np.random.default_rng(3)
    prims = [
        Primitive(
            "box",
            tuple(rng.uniform(-10.0, 10.0, 3)),
            tuple(rng.uniform(0.1, 1.0, 3)),
            rpy=tuple(rng.uniform(-np.pi, np.pi, 3)),
        )
        for _ in range(150)
    ]
    c = Collider(world_of(*prims), R)
    for p in rng.uniform(-10.0, 10.0, size=(150, 3)):
        d = [box_distance(p, np.array(q.position), np.array(q.size), q.rotation()) for q in prims]
        nearest = min(d)
        if abs(nearest) > 1e-3:
            assert c.collides(p) == (nearest < 0.0)
        if nearest > 1e-3:
            assert c.distance(p) == pytest.approx(nearest, abs=1e-6)


def test_reused_probes_follow_each_query():
    """The capsule probe is resized per segment: a short free sweep must not leave a stale
    bound that hides a long one, nor a long hit leave a bound that fakes a short one."""
    c = Collider(world_of(Primitive("box", (9.0, 0.0, 0.0), (0.1, 1.0, 1.0))), R)
    assert not c.sweep(np.array([[0.0, 0, 0], [0.01, 0, 0]]))[0]
    assert c.sweep(np.array([[0.0, 0, 0], [10.0, 0, 0]]))[0]
    assert not c.sweep(np.array([[0.0, 0, 0], [0.01, 0, 0]]))[0]
    assert c.collides([8.8, 0.0, 0.0]) and not c.collides([8.0, 0.0, 0.0])


@pytest.mark.slow
def test_sweeps_do_not_grow_memory():
    """python-fcl leaks 32 bytes per CollisionObject freed; sweeps reuse their probes."""

    def rss_mb():
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * 4096 / 1e6

    c = Collider(world_of(UNIT_BOX), R)
    path = np.linspace([0.0, 2.0, 0.0], [0.7, 2.0, 0.0], 5)
    for _ in range(500):
        c.sweep(path)
    before = rss_mb()
    for _ in range(10_000):
        c.sweep(path)
    assert rss_mb() - before < 0.5  # rebuilding 4 capsules per sweep: 1.3 MB


def test_recycled_shapes_take_the_new_world_geometry():
    """Shapes of a dropped Collider are reused (python-fcl leaks freed objects): resized and
    re-posed, they must answer for the new world only."""
    big = Collider(world_of(Primitive("box", (0.0, 0.0, 0.0), (3.0, 3.0, 3.0))), R)
    assert big.collides([2.5, 0.0, 0.0])
    del big
    for kind, size in (("box", (0.5, 0.5, 0.5)), ("cylinder", (0.5, 0.5)), ("sphere", (0.5,))):
        small = Collider(world_of(Primitive(kind, (10.0, 0.0, 0.0), size)), R)
        assert not small.collides([2.5, 0.0, 0.0]) and not small.collides([0.0, 0.0, 0.0])
        assert small.collides([10.0, 0.0, 0.7]) and not small.collides([10.0, 0.0, 0.9])
        assert small.distance([10.0, 0.0, 2.0]) == pytest.approx(1.5 - R, abs=1e-6)
        del small


@pytest.mark.slow
def test_rebuilding_colliders_does_not_grow_memory():
    def rss_mb():
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * 4096 / 1e6

    rng = np.random.default_rng(4)
    prims = [
        Primitive("box", tuple(rng.uniform(-10, 10, 3)), tuple(rng.uniform(0.1, 1.0, 3)))
        for _ in range(700)
    ]
    world = world_of(*prims)
    for _ in range(3):
        Collider(world, R)
    before = rss_mb()
    for _ in range(60):
        Collider(world, R)
    assert rss_mb() - before < 0.5  # unpooled: 700 x 32 B x 60 = 1.3 MB
