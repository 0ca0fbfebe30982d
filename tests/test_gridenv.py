"""TeleopGrid-v0: the grid against the renderer, states against Teleop-v0, the vector env, SB3,
bad input, and the speed-ups that must not change anything (worlds, collisions)."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import mavca  # noqa: F401  (registers the envs)
from mavca import paper, raycast
from mavca.baseline import tracking_action
from mavca.collide import Collider
from mavca.envs import TeleopEnv
from mavca.gridenv import DEPTH_MAX, GRID, TeleopGridEnv, TeleopGridVecEnv, sb3_vec_env
from mavca.pretrain import depth_targets
from mavca.render import Renderer
from mavca.worlds import Primitive, World, catalog, make_world, scenarios, scenes

RAYS = (36, 64)


def with_objects(world: World, objects: list[tuple[str, float, float, float]]) -> World:
    """`world` plus catalog objects (type, x, y, yaw) at scale 1, on its floor."""
    extra = [p for t, x, y, yaw in objects for p in catalog.build_object(t, x, y, yaw, 1.0, "wood")]
    return World(world.name, world.primitives + tuple(extra), world.bounds, world.x_max)


def thin_worlds() -> list[World]:
    """Three training corridors with lamps and chairs put on and beside the line ahead."""
    thin = [("lamp", 9.0, 0.4, 0.0), ("chair", 12.0, -1.0, 0.7), ("lamp", 15.0, -0.6, 0.0)]
    thin += [("chair", 18.0, 0.8, -0.4), ("lamp", 22.0, 1.5, 0.0), ("chair", 26.0, 0.0, 2.0)]
    rngs = [np.random.default_rng(s) for s in (11, 12, 13)]
    return [with_objects(make_world("train", rng=rng), thin) for rng in rngs]


def flight_agreement(world: World, seed: int, steps: int = 40) -> float:
    """Share of grid cells within 0.05 of the rendered depth's grid along a flight."""
    env = TeleopGridEnv(world=world)
    renderer = Renderer(RAYS)
    renderer.load_world(world)
    rng = np.random.default_rng(seed)
    obs, _ = env.reset(seed=seed)
    agree = []
    for _ in range(steps):
        _, depth = renderer.render(env.state.p, env.state.R, depth=True)
        agree.append(np.abs(obs["grid"] - depth_targets(depth[None], GRID, DEPTH_MAX)[0]) <= 0.05)
        action = np.clip(tracking_action(obs["state"]) + rng.normal(0, 0.4, 3), -1, 1)
        obs, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            obs, _ = env.reset()
    renderer.close()
    return float(np.mean(agree))


@pytest.mark.parametrize("k", range(3))
def test_grid_matches_the_rendered_depth_along_flights(k):
    assert flight_agreement(thin_worlds()[k], seed=k) >= 0.95


def test_a_lamp_pole_shows_in_the_grid_as_in_the_render():
    """A 3 cm pole 5 m ahead, the lamp's shade above the view: a thin column of near cells."""
    pole = Primitive("cylinder", (5.0, 0.1, 0.0), (0.03, 3.0))
    world = World("pole", (pole,), ((-1, -5, -3), (10, 5, 3)), 10.0)
    env = TeleopGridEnv(world=world, eval_noise=False)
    obs, _ = env.reset(seed=0)
    renderer = Renderer(RAYS)
    renderer.load_world(world)
    _, depth = renderer.render(env.state.p, env.state.R, depth=True)
    expected = depth_targets(depth[None], GRID, DEPTH_MAX)[0]
    assert np.isclose(obs["grid"].max(), 1 - 5.0 / DEPTH_MAX, atol=0.01)
    assert np.array_equal(obs["grid"] > 0, expected > 0)
    assert np.abs(obs["grid"] - expected).max() < 0.01
    renderer.close()


def test_cast_cells_is_the_min_of_the_cast_depth_image():
    world = make_world("TL1")
    scene, camera = raycast.Scene.from_world(world), raycast.Camera.make(RAYS)
    rng = np.random.default_rng(0)
    eyes = np.column_stack([rng.uniform(0, 150, 8), rng.uniform(-5, 5, 8), rng.uniform(-1, 5, 8)])
    rots = np.array([scenes_rotation(rng) for _ in range(8)])
    depth = raycast.cast_depth(scene, camera, eyes, rots, DEPTH_MAX)
    cells = raycast.cast_cells(scene, camera, eyes, rots, GRID, DEPTH_MAX)
    assert np.array_equal(cells, depth.reshape(8, 9, 4, 16, 4).min(axis=(2, 4)))
    grid = raycast.proximity_grid(depth, GRID, DEPTH_MAX)
    assert np.array_equal(grid, depth_targets(depth, GRID, DEPTH_MAX))


def scenes_rotation(rng: np.random.Generator) -> np.ndarray:
    """A random tilt of up to ~0.3 rad, as a flying MAV shows."""
    from mavca.dynamics import so3_exp

    return so3_exp(rng.normal(0.0, 0.1, 3))


def test_merged_boxes_are_the_same_solid():
    lo = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [5, 5, 5]])
    hi = np.array([[1.0, 1, 1], [2, 1, 1], [2, 2, 1], [6, 6, 6]])
    mlo, mhi = raycast.merge_boxes(lo, hi)
    boxes = sorted(zip(map(tuple, mlo), map(tuple, mhi), strict=True))
    assert boxes == [((0, 0, 0), (2, 2, 1)), ((5, 5, 5), (6, 6, 6))]


def test_corridor_shell_merges_to_six_slabs():
    scene = raycast.Scene.from_world(make_world("empty"))
    assert len(scene.kind) == 6


# --- The same task as Teleop-v0 --------------------------------------------------------------


def assert_same_state(a: TeleopEnv, b: TeleopEnv) -> None:
    for name in ("p", "v", "a", "R"):
        assert np.array_equal(getattr(a.state, name), getattr(b.state, name)), name


def test_states_equal_teleop_v0_bit_for_bit_for_200_steps():
    world = make_world("TL2")
    teleop = TeleopEnv(world=world, image_size=RAYS)
    grid = TeleopGridEnv(world=world)
    rng = np.random.default_rng(4)
    obs_t, _ = teleop.reset(seed=7)
    obs_g, _ = grid.reset(seed=7)
    for _ in range(200):
        assert_same_state(teleop, grid)
        assert np.array_equal(obs_t["state"], obs_g["state"])
        action = np.clip(tracking_action(obs_t["state"]) + rng.normal(0, 0.5, 3), -1, 1)
        obs_t, r_t, term_t, trunc_t, _ = teleop.step(action)
        obs_g, r_g, term_g, trunc_g, _ = grid.step(action)
        assert (r_t, term_t, trunc_t) == (r_g, term_g, trunc_g)
        if term_t or trunc_t:
            obs_t, _ = teleop.reset()
            obs_g, _ = grid.reset()
    teleop.close()


def test_vector_sub_env_equals_the_single_env_with_next_step_autoreset():
    world = make_world("TL3")
    vec = gym.make_vec(
        "mavca/TeleopGrid-v0", num_envs=3, vectorization_mode="vector_entry_point", world=world
    )
    single = TeleopGridEnv(world=world)
    obs_v, _ = vec.reset(seed=5)
    obs_s, _ = single.reset(seed=5)  # sub-env 0 is seeded with seed + 0
    rng = np.random.default_rng(0)
    ended, episodes = False, 0
    for _ in range(150):
        assert np.array_equal(obs_v["state"][0], obs_s["state"])
        assert np.allclose(obs_v["grid"][0], obs_s["grid"], atol=1e-6)
        actions = rng.uniform(-1, 1, (3, 3))
        obs_v, rewards, terminated, truncated, _ = vec.step(actions)
        if ended:  # NEXT_STEP: this step reset sub-env 0 and ignored its action
            obs_s, _ = single.reset()
            assert rewards[0] == 0.0 and not terminated[0] and not truncated[0]
            episodes += 1
        else:
            obs_s, reward, term, trunc, _ = single.step(actions[0])
            assert reward == rewards[0] and (term, trunc) == (terminated[0], truncated[0])
        ended = bool(terminated[0] or truncated[0]) if not ended else False
    assert episodes >= 1


def test_gymnasium_check_env_single():
    env = gym.make("mavca/TeleopGrid-v0", world=make_world("TL1"), v_d=3.0, eval_noise=False)
    check_env(env.unwrapped, skip_render_check=True)
    assert env.unwrapped.i_max == paper.i_max_for(paper.X_MAX_CORRIDOR, 3.0)


def test_make_vec_spaces_and_same_step_final_obs():
    vec = TeleopGridVecEnv(4, world=make_world("TL1"), autoreset_mode="SameStep")
    assert vec.observation_space["grid"].shape == (4, *GRID)
    assert vec.observation_space["state"].shape == (4, 12)
    obs, _ = vec.reset(seed=0)
    assert obs in vec.observation_space
    forward = np.tile([1.0, 0.0, 0.0], (4, 1))  # full jerk along x: soon a crash
    for _ in range(100):
        obs, _, terminated, truncated, info = vec.step(forward)
        if (terminated | truncated).any():
            break
    done = np.flatnonzero(terminated | truncated)
    assert len(done) and all(info["final_obs"][i]["grid"].shape == GRID for i in done)
    assert np.all(
        obs["state"][done, :3] == np.array([vec.envs[i]._state_vector()[:3] for i in done])
    )
    assert all(vec.envs[i].i == 0 for i in done)  # already reset
    assert obs in vec.observation_space


def test_training_pool_refreshes_corridors():
    vec = TeleopGridVecEnv(4)
    vec.reset(seed=1)
    first = [w for w, _, _ in vec._pool]
    assert len(first) == 4 and len({id(w) for w in first}) == 4
    vec.reset(seed=1)
    assert [w.primitives for w, _, _ in vec._pool] == [w.primitives for w in first]  # seeded
    first = [w for w, _, _ in vec._pool]
    for _ in range(mavca.gridenv.REFRESH_EVERY):
        vec._take_corridor()
    assert vec._pool[0][0] is first[1] and id(vec._pool[-1][0]) not in map(id, first)


# --- SB3 -----------------------------------------------------------------------------------


@pytest.mark.slow
def test_sac_and_ppo_train_on_the_vector_env():
    """SB3 trains on it: SAC on 160 transitions of 4 envs (gradient steps after 40), PPO on 128."""
    from stable_baselines3 import PPO, SAC

    venv = sb3_vec_env(num_envs=4, world=make_world("TL1"))
    sac = SAC("MultiInputPolicy", venv, learning_starts=40, batch_size=16, seed=0,
              policy_kwargs=dict(net_arch=[16, 16]))  # fmt: skip
    sac.learn(160)
    ppo = PPO("MultiInputPolicy", venv, n_steps=32, batch_size=64, n_epochs=1, seed=0,
              policy_kwargs=dict(net_arch=[16, 16]))  # fmt: skip
    ppo.learn(128)
    assert sac.num_timesteps >= 160 and ppo.num_timesteps >= 128
    obs = venv.reset()
    assert obs["grid"].shape == (4, *GRID)


# --- Options and bad input -------------------------------------------------------------------


def test_reset_option_v_d_without_rebuilding():
    grid = TeleopGridEnv(world=make_world("TL1"))
    grid.reset(seed=0)
    scene = grid.scene
    grid.reset(seed=0, options={"v_d": 3.5})
    assert grid.scene is scene and grid.v_d[0] == 3.5
    assert grid.i_max == paper.i_max_for(paper.X_MAX_CORRIDOR, 3.5)
    teleop = TeleopEnv(world=make_world("TL1"), image_size=RAYS)
    teleop.reset(seed=0)
    renderer = teleop._renderer
    teleop.reset(options={"v_d": 3.0})
    assert teleop._renderer is renderer and teleop.v_d[0] == 3.0
    teleop.close()


@pytest.mark.parametrize("cls", [TeleopGridEnv, TeleopEnv])
def test_unknown_reset_option_names_the_valid_keys(cls):
    env = cls(world=make_world("TL1"))
    with pytest.raises(ValueError, match="valid: \\('v_d',\\)") as err:
        env.reset(options={"speed": 2.0})
    assert "\n" not in str(err.value)


@pytest.mark.parametrize("n", [0, -3, 2.5, True, "4"])
def test_bad_num_envs(n):
    with pytest.raises(ValueError, match="num_envs") as err:
        TeleopGridVecEnv(n, world=make_world("TL1"))
    assert "\n" not in str(err.value)


@pytest.mark.parametrize("bad", [np.zeros(2), np.zeros((3, 2)), [np.nan, 0, 0], [0, np.inf, 0]])
def test_bad_actions_are_refused_and_leave_the_state_untouched(bad):
    vec = TeleopGridVecEnv(3, world=make_world("TL1"))
    vec.reset(seed=0)
    single = vec.envs[1]
    before = single.state
    vec_bad = np.tile(np.asarray(bad, dtype=float), (3, 1)) if np.ndim(bad) == 1 else bad
    for call in (lambda: vec.step(vec_bad), lambda: single.step(np.asarray(bad, dtype=float))):
        with pytest.raises(ValueError, match="action") as err:
            call()
        assert "\n" not in str(err.value)
    assert single.state is before and not np.isnan(single._state_vector()).any()


@pytest.mark.parametrize("v", [np.nan, [2.0, np.inf, 0.0], [np.nan, 0, 0]])
def test_nan_commands_are_refused(v):
    vec = TeleopGridVecEnv(2, world=make_world("TL1"))
    vec.reset(seed=0)
    with pytest.raises(ValueError, match="command") as err:
        vec.command(v)
    assert "\n" not in str(err.value)
    with pytest.raises(ValueError):
        vec.reset(options={"v_d": np.nan})
    assert not np.isnan(vec.step(np.zeros((2, 3)))[0]["state"]).any()


# --- Speed-ups that must change nothing -------------------------------------------------------

# World.fingerprint (rounded primitives); the unrounded ones were checked equal
# on main (7771efc) without the generation speed-ups: evaluation scenarios depend on worlds
# staying identical.
WORLD_HASHES = {
    "train0": "609fb1b1bb967bbd",
    "train1": "0a4f9d331d33a336",
    "train2": "1aa4eed89dd2e2ed",
    "TU7": "0d6de0a6092751c0",
    "FP": "f5e57a4469c4d8cb",
    "PG": "bd3143aafe2f69a5",
}


@pytest.mark.parametrize("name", sorted(WORLD_HASHES))
def test_generated_worlds_are_unchanged(name):
    if name.startswith("train"):
        world = scenes.corridor(
            int(name[5:]), catalog.TRAIN_TYPES, mavca.worlds.materials.TRAIN_MATERIALS, "train"
        )
    elif name == "TU7":
        world = scenarios.heldout_corridor(7, "TU")
    else:
        world = scenes.football_pitch(3101) if name == "FP" else scenes.playground(4101)
    assert world.fingerprint() == WORLD_HASHES[name]


def test_collider_broad_test_changes_no_answer(monkeypatch):
    world = make_world("TL4")
    collider = Collider(world)
    rng = np.random.default_rng(2)
    centres = [np.asarray(p.position) for p in world.primitives if p.label not in ("floor",)]
    starts = [c + rng.normal(0, 1.0, 3) for c in rng.permutation(np.array(centres))[:300]]
    segments = [np.stack([s, s + rng.normal(0, 0.4, 3)]) for s in starts]
    fast = [collider.sweep(seg)[0] for seg in segments]
    monkeypatch.setattr(Collider, "_may_touch", lambda self, pts: True)
    exact = [collider.sweep(seg)[0] for seg in segments]
    assert fast == exact and 0 < sum(exact) < len(exact)


def test_refresh_every_is_checked():
    with pytest.raises(ValueError, match="refresh_every"):
        TeleopGridVecEnv(2, refresh_every=0)


def test_a_student_on_the_true_grid_flies_open_space_and_stops_at_a_wall():
    """`heldout.fly_true_grid`: the shipped actor reads the exact grid in place of its encoder's."""
    from mavca.evaluation import load_policy
    from mavca.heldout import fly_true_grid

    model = load_policy("data/models/cpu/policy.zip")
    empty = make_world("empty")
    wall = Primitive("box", (30.0, 0.0, 0.0), (0.2, 30.0, 30.0))  # the whole section, x = 30 m
    walled = World("walled", (*empty.primitives, wall), empty.bounds, empty.x_max)
    runs = fly_true_grid(model, [empty, walled], v_d=3.5, errors=True)
    assert runs["success_rate"] == 0.5
    open_space, blocked = runs["e_p"]  # p - p_r after each step, one (steps, 3) array a world
    assert open_space.shape == (paper.i_max_for(empty.x_max, 3.5), 3)
    assert 0 < len(blocked) < len(open_space)  # its trace ends where its flight did
    assert np.linalg.norm(open_space, axis=1).max() < paper.E_P_MAX
    assert fly_true_grid(model, [walled], v_d=3.5)["mean_x"] < 30.0
