"""APF-CATF (Sec. IV-B): the pure steps on hand cases, then the controller in the env."""

import gymnasium as gym
import numpy as np
import pytest

import mavca  # noqa: F401  (registers the env)
from mavca import baseline, paper
from mavca.worlds.primitives import Primitive, World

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


def test_tracking_action_from_hover_accelerates_along_x():
    state = np.zeros(12, np.float32)
    state[3] = -2.0  # e_v = v - v_d at rest
    np.testing.assert_allclose(baseline.tracking_action(state), [1.0, 0.0, 0.0])
    state = np.zeros(12, np.float32)
    state[1] = 1.0  # 1 m to the left of the line, moving at v_d
    np.testing.assert_allclose(baseline.tracking_action(state), [0.0, -0.15, 0.0])


def test_tracking_action_is_the_controllers_law_without_obstacles():
    rng = np.random.default_rng(0)
    for _ in range(20):
        p, p_r, v, a = rng.normal(0, 2, (4, 3))
        v_d = np.array([rng.uniform(1, 4), 0.0, 0.0])
        u = baseline.cascade(baseline.tracking_velocity(p, p_r, v_d), v, a)
        state = np.concatenate([p - p_r, v - v_d, v, a])
        np.testing.assert_allclose(baseline.tracking_action(state), u / paper.J_MAX, atol=1e-12)


def test_act_needs_depth():
    with pytest.raises(ValueError, match="with_depth=True"):
        baseline.APFCATF().act({"image": np.zeros((8, 8, 3), np.uint8)}, {})
    with pytest.raises(ValueError, match="delta_1"):
        baseline.APFCATF(delta_1=6.0)


# --- In the env ---------------------------------------------------------------------------------
SIZE = (36, 64)


def corridor_world(*objects: Primitive, x_max: float = 40.0) -> World:
    """A 16 m x 10 m corridor (floor 2 m below the start) with the given objects."""
    cx, half = 90.0, 100.0
    shell = (
        Primitive("box", (cx, -8.5, 3.0), (half, 0.5, 5.5), label="wall"),
        Primitive("box", (cx, 8.5, 3.0), (half, 0.5, 5.5), label="wall"),
        Primitive("box", (cx, 0.0, -2.5), (half, 9.0, 0.5), label="floor"),
        Primitive("box", (cx, 0.0, 8.5), (half, 9.0, 0.5), label="ceiling"),
    )
    return World("hand", shell + objects, ((-10.0, -8.0, -2.0), (190.0, 8.0, 8.0)), x_max)


def make_env(v_d: float = 2.0, image_size=SIZE, **kwargs):
    return gym.make(
        "mavca/Teleop-v0",
        v_d=v_d,
        image_size=image_size,
        with_depth=True,
        eval_noise=True,
        **kwargs,
    )


def fly(env, controller, seed: int, steps: int):
    obs, info = env.reset(seed=seed)
    controller.reset()
    e_p, modes, end = [], [], None
    for _ in range(steps):
        obs, _, terminated, truncated, info = env.step(controller.act(obs, info))
        e_p.append(info["position"] - info["reference"])
        modes.append(controller.last["mode"])
        if terminated or truncated:
            end = info
            break
    return np.array(e_p), modes, end or info


def test_open_space_converges_onto_the_line():
    # Nothing within delta_2: eq. 9 is the tracking law and the cascade is linear and stable
    # (s^3 + 3 s^2 + 3 s + 0.3), so the start offset y_n decays, about as exp(-0.1 t).
    world = World("open", (), ((-10.0, -30.0, -30.0), (190.0, 30.0, 30.0)), x_max=180.0)
    env, apf = make_env(world=world), baseline.APFCATF()
    for seed in range(3):
        e_p, modes, info = fly(env, apf, seed, steps=200)
        assert not info["collision"] and set(modes) == {"track"}
        assert np.linalg.norm(e_p[150:], axis=1).max() < 1.0  # from t = 30 s on
    env.close()


@pytest.mark.slow
def test_empty_corridor_holds_the_line():
    # The floor, 1.7 m below the sphere, lies inside delta_2 and in view ahead, so the cushion
    # stays on: it brakes a little and lifts a little (measured: ~0.9 m behind, ~0.45 m up).
    env, apf = make_env(scenario="empty"), baseline.APFCATF()
    for seed in range(2):
        e_p, _, info = fly(env, apf, seed, steps=200)
        assert not info["collision"] and not info["deviation_exceeded"]
        late = e_p[150:]
        assert np.abs(late[:, 1]).max() < 0.3
        assert np.linalg.norm(late, axis=1).max() < 1.5
    env.close()


def test_wide_obstacle_ahead_is_not_hit():
    wall = Primitive("box", (15.0, 0.0, 1.0), (0.5, 3.0, 3.0), label="wall")  # 6 m x 6 m
    env, apf = make_env(world=corridor_world(wall, x_max=30.0)), baseline.APFCATF()
    for seed in range(2):
        e_p, modes, info = fly(env, apf, seed, steps=150)
        assert not info["collision"]
        assert "avcfff" in modes and info["position"][0] < 14.5 - paper.MAV_RADIUS
    env.close()


def rendered_voxels(world: World, position, image_size=(72, 128)):
    from mavca.render import Renderer

    renderer = Renderer(image_size)
    renderer.load_world(world)
    rotation = np.eye(3)
    _, depth = renderer.render(np.asarray(position, float), rotation, depth=True)
    renderer.close()
    return baseline.depth_to_voxels(depth, position, rotation)


def test_voxels_lie_on_true_surfaces():
    from mavca.metrics import world_distance

    objects = (
        Primitive("box", (6.0, 1.0, 0.0), (1.0, 1.0, 1.5), rpy=(0.0, 0.0, 0.4)),
        Primitive("cylinder", (9.0, -3.0, 0.0), (0.6, 2.0)),
        Primitive("sphere", (4.0, -1.5, 1.0), (0.5,)),
    )
    world = corridor_world(*objects)
    voxels = rendered_voxels(world, [0.0, 0.0, 0.0])
    assert len(voxels) > 500
    # A voxel holds a surface point, so its centre is within half a diagonal of the solid.
    assert world_distance(voxels, world).max() <= paper.APF_VOXEL
    # ... and nothing beyond 20 m of depth is kept.
    assert voxels[:, 0].max() <= paper.APF_DEPTH_MAX + paper.APF_VOXEL
    for prim in objects:  # every object is seen
        assert (prim.distance(voxels) < paper.APF_VOXEL).sum() > 10


def test_dist_min_agrees_with_fcl():
    # The box is the only thing in the world, so its nearest point is in view.
    from mavca.collide import Collider

    for x, y, z in [(2.0, 0.0, 0.0), (3.0, 1.0, 0.5), (1.2, -0.5, 0.2)]:
        box = Primitive("box", (x + 0.5, y, z), (0.5, 1.5, 1.5))
        world = World("box", (box,), ((-10.0, -8.0, -5.0), (20.0, 8.0, 5.0)), x_max=10.0)
        voxels = rendered_voxels(world, [0.0, 0.0, 0.0])
        d, _ = baseline.peripheral_distances(np.zeros(3), voxels)
        true = Collider(world, paper.MAV_RADIUS).distance(np.zeros(3))
        # Voxels reach up to one voxel beyond the surface they sample, never short of it.
        assert -paper.APF_VOXEL - 1e-6 <= d.min() - true <= 1e-3
