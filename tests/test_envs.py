"""TeleopEnv: the gymnasium contract, eq. 8, episode ends, noise and bad input."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import mavca
from mavca import paper
from mavca.envs import TeleopEnv, reward_eq8
from mavca.worlds import Primitive, World

SMALL = (36, 64)


def make(**kw):
    kw.setdefault("image_size", SMALL)
    return gym.make("mavca/Teleop-v0", **kw)


def wall_world(x: float = 6.0) -> World:
    """An empty box of a world with one wall across the line at x."""
    floor = Primitive("box", (40.0, 0.0, -2.5), (60.0, 10.0, 0.5), label="floor")
    wall = Primitive("box", (x, 0.0, 3.0), (0.25, 8.0, 5.0), label="wall")
    return World("wall", (floor, wall), ((-10, -8, -2), (100, 8, 8)), x_max=50.0)


def test_gymnasium_check_env():
    env = TeleopEnv(scenario="TL1", image_size=SMALL, with_depth=True)
    check_env(env, skip_render_check=True)
    env.close()


def test_sb3_check_env():
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    env = TeleopEnv(scenario="train", image_size=SMALL)
    sb3_check_env(env, warn=False)
    env.close()


def test_spaces_and_info_keys():
    env = make(scenario="empty", with_depth=True)
    obs, info = env.reset(seed=0)
    assert obs["image"].shape == (*SMALL, 3) and obs["image"].dtype == np.uint8
    assert obs["state"].shape == (12,) and obs["state"].dtype == np.float32
    assert obs["depth"].shape == SMALL and obs["depth"].dtype == np.float32
    _, _, _, _, info = env.step(np.zeros(3))
    for key in (
        "position",
        "velocity",
        "acceleration",
        "reference",
        "collision",
        "deviation_exceeded",
        "jerk",
        "thrust",
        "body_rates",
    ):
        assert key in info
    env.close()


@pytest.mark.slow
def test_same_seed_same_episode_bit_for_bit():
    def rollout(seed):
        env = make(scenario="train")
        obs, _ = env.reset(seed=seed)
        images, states = [obs["image"]], [obs["state"]]
        rng = np.random.default_rng(0)
        for _ in range(15):
            obs, *_ = env.step(rng.uniform(-1, 1, 3))
            images.append(obs["image"])
            states.append(obs["state"])
        env.close()
        return np.stack(images), np.stack(states)

    a, b, c = rollout(7), rollout(7), rollout(8)
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])
    assert not np.array_equal(a[1], c[1])


def test_state_is_errors_velocity_acceleration():
    env = make(scenario="empty", eval_noise=False, v_d=3.0)
    env.reset(seed=0)
    for _ in range(5):
        obs, _, _, _, info = env.step(np.array([1.0, 0.0, 0.0]))
    s = obs["state"]
    np.testing.assert_allclose(s[0:3], info["position"] - info["reference"], rtol=1e-6)
    np.testing.assert_allclose(s[3:6], info["velocity"] - np.array([3.0, 0, 0]), rtol=1e-6)
    np.testing.assert_allclose(s[6:9], info["velocity"], rtol=1e-6)
    np.testing.assert_allclose(s[9:12], info["acceleration"], rtol=1e-6)
    # Full jerk along x for 1 s from hover: a = 2 m/s^2 (closed form).
    np.testing.assert_allclose(info["acceleration"], [2.0, 0, 0], atol=1e-9)
    env.close()


def test_reward_eq8():
    assert reward_eq8(0.5, False, 450) == 1.0
    assert reward_eq8(1.0, False, 450) == 1.0
    assert reward_eq8(5.0, False, 450) == pytest.approx(0.5 - 5.0 / 50.0)
    assert reward_eq8(3.0, True, 450) == -450.0


def test_truncation_at_i_max():
    """Without noise, flying the line exactly in `empty` lasts i_max steps and is truncated."""
    env = TeleopEnv(scenario="empty", v_d=3.5, image_size=(8, 8), eval_noise=False)
    env.reset(seed=0)
    assert env.i_max == paper.i_max_for(paper.X_MAX_CORRIDOR, 3.5) == 258
    # Get up to speed with the cascade of eq. 10-11 (no avoidance needed in an empty corridor).
    total, steps = 0.0, 0
    while True:
        s = env.state
        a_ref = 1.0 * (env.v_d - s.v) - 0.3 * (s.p - env.reference)
        u = np.clip(3.0 * (a_ref - s.a), -paper.J_MAX, paper.J_MAX)
        _, r, terminated, truncated, info = env.step(u / paper.J_MAX)
        total += r
        steps += 1
        if terminated or truncated:
            break
    assert truncated and not terminated and steps == 258
    assert total > 0
    env.close()


def test_collision_terminates_with_penalty():
    env = TeleopEnv(world=wall_world(x=3.0), v_d=2.0, image_size=(8, 8), eval_noise=False)
    env.reset(seed=0)
    for _ in range(100):
        _, r, terminated, truncated, info = env.step(np.array([1.0, 0.0, 0.0]))
        if terminated:
            break
    assert terminated and info["collision"] and r == -env.i_max
    assert info["position"][0] + paper.MAV_RADIUS > 3.0 - 0.25
    env.close()


def test_deviation_terminates():
    env = TeleopEnv(scenario="empty", image_size=(8, 8), eval_noise=False)
    env.reset(seed=0)
    for _ in range(200):  # hover in place: the reference runs away along x at 2 m/s
        _, r, terminated, _, info = env.step(np.zeros(3))
        if terminated:
            break
    assert terminated and info["deviation_exceeded"] and not info["collision"]
    assert info["step"] == 63 and r == -env.i_max  # first step with 2 m/s * t > 25 m
    env.close()


def test_eval_noise_start_and_jerk():
    env = TeleopEnv(scenario="empty", image_size=(8, 8), eval_noise=True)
    starts = [env.reset(seed=seed)[1]["position"][1] for seed in range(400)]
    env.close()
    assert np.std(starts) == pytest.approx(np.sqrt(3.0), rel=0.1)
    env = TeleopEnv(scenario="empty", image_size=(8, 8), eval_noise=False)
    _, info = env.reset(seed=0)
    np.testing.assert_array_equal(info["position"], 0.0)
    env.close()


def test_actions_outside_range_are_clipped():
    env = TeleopEnv(scenario="empty", image_size=(8, 8), eval_noise=False)
    env.reset(seed=0)
    _, _, _, _, info = env.step(np.array([5.0, -3.0, 0.5]))
    np.testing.assert_allclose(info["jerk"], [2.0, -2.0, 1.0])
    env.close()


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"scenario": "TL9"}, "TL1"),
        ({"v_d": 0.0}, "positive"),
        ({"v_d": -2.0}, "positive"),
        ({"v_d": float("nan")}, "finite"),
        ({"v_d": "fast"}, "positive"),
        ({"image_size": (144,)}, "height, width"),
        ({"image_size": (144.0, 256)}, "height, width"),
        ({"image_size": (0, 256)}, "height, width"),
    ],
)
def test_bad_arguments_name_the_valid_choices(kwargs, match):
    with pytest.raises(ValueError, match=match):
        TeleopEnv(**kwargs)


@pytest.mark.parametrize("action", [np.array([np.nan, 0, 0]), np.zeros(2), np.zeros((3, 1))])
def test_bad_actions(action):
    env = TeleopEnv(scenario="empty", image_size=(8, 8))
    env.reset(seed=0)
    with pytest.raises(ValueError, match="shape"):
        env.step(action)
    env.close()


def test_render_mode_returns_camera_frame():
    env = make(scenario="TL1", render_mode="rgb_array")
    obs, _ = env.reset(seed=0)
    np.testing.assert_array_equal(env.render(), obs["image"])
    env.close()


def test_scenarios_listed():
    assert mavca.SCENARIOS == ("TL1", "TL2", "TL3", "TL4", "TU1", "TU2", "TU3", "TU4", "FP", "PG")


# --- Time-varying commands (env.unwrapped.command) ----------------------------------------
GOLDEN = __import__("pathlib").Path(__file__).parent / "data" / "envs_fixed_command.npz"


def cascade_action(env) -> np.ndarray:
    """The tracking cascade of eq. 10-11 towards the current command, as an action in [-1, 1]."""
    s = env.state
    a_ref = 1.0 * (env.v_d - s.v) - 0.3 * (s.p - env.reference)
    return np.clip(3.0 * (a_ref - s.a), -paper.J_MAX, paper.J_MAX) / paper.J_MAX


def fixed_command_rollout(steps: int = 40, command: bool = False) -> dict[str, np.ndarray]:
    """A noisy episode in a world no generator touches; `command`: resend v_d every step."""
    env = TeleopEnv(world=wall_world(x=80.0), v_d=3.0, image_size=(8, 8), eval_noise=True)
    obs, info = env.reset(seed=3)
    out = {k: [] for k in ("state", "position", "reference", "v_d", "reward", "ends")}
    for _ in range(steps):
        if command:
            env.command(np.array([3.0, 0.0, 0.0]))
        obs, reward, terminated, truncated, info = env.step(cascade_action(env))
        for key, value in (("state", obs["state"]), ("position", info["position"])):
            out[key].append(value)
        out["reference"].append(info["reference"])
        out["v_d"].append(info["v_d"])
        out["reward"].append(reward)
        out["ends"].append((terminated, truncated))
    env.close()
    return {k: np.array(v) for k, v in out.items()}


def test_fixed_command_episode_is_bit_identical_to_the_recorded_one():
    """The episode recorded (tests/data) before commands could change, reproduced to the last
    few bits (another CPU's libm may round exp/log one ulp apart: the reward differed by 6e-17
    on one machine); resending the same command every step changes nothing at all."""
    with np.load(GOLDEN) as z:
        golden = {k: z[k] for k in z.files}
    plain, resent = fixed_command_rollout(command=False), fixed_command_rollout(command=True)
    for key in ("state", "position", "reference", "reward", "ends"):
        np.testing.assert_allclose(plain[key], golden[key], rtol=1e-12, atol=1e-12, err_msg=key)
        np.testing.assert_array_equal(resent[key], plain[key], err_msg=key)


def test_command_integrates_into_the_reference_and_the_state():
    env = TeleopEnv(scenario="empty", v_d=2.0, image_size=(8, 8), eval_noise=False)
    env.reset(seed=0)
    commands = [[2.0, 0, 0]] * 5 + [[3.0, 1.0, -0.5]] * 4 + [2.5] * 3
    p_r = np.zeros(3)
    for v in commands:
        v_d = env.command(v)
        obs, reward, _, _, info = env.step(cascade_action(env))
        p_r = p_r + v_d * paper.DT
        np.testing.assert_allclose(info["reference"], p_r, atol=1e-12)
        np.testing.assert_array_equal(info["v_d"], v_d)
        np.testing.assert_allclose(obs["state"][3:6], info["velocity"] - v_d, rtol=1e-6)
        e_p = np.linalg.norm(info["position"] - info["reference"])
        assert reward == reward_eq8(e_p, False, env.i_max)
    np.testing.assert_allclose(p_r, [0.2 * (5 * 2.0 + 4 * 3.0 + 3 * 2.5), 0.8, -0.4], atol=1e-12)
    _, info = env.reset(seed=0)  # a reset restores the constructor's command
    np.testing.assert_array_equal(info["v_d"], [2.0, 0.0, 0.0])
    np.testing.assert_array_equal(info["reference"], 0.0)
    env.close()


def test_termination_follows_the_current_command():
    """Hovering, the reference runs away at |v_d|: faster with a lateral component."""
    env = TeleopEnv(scenario="empty", v_d=2.0, image_size=(8, 8), eval_noise=False)
    env.reset(seed=0)
    env.command([2.0, 1.5, 0.0])  # |v_d| = 2.5 m/s: 25 m exceeded at step 51, not 63
    for _ in range(100):
        _, r, terminated, _, info = env.step(np.zeros(3))
        if terminated:
            break
    assert info["deviation_exceeded"] and info["step"] == 51 and r == -env.i_max
    env.close()


@pytest.mark.parametrize(
    "v",
    [
        0.0,
        -1.0,
        3.6,
        float("nan"),
        [2.0, np.inf, 0.0],
        [2.0, 1.6, 0.0],
        [2.0, 0.0, -1.1],
        [0.0, 1.0, 0.0],
        [2.0, 0.0],
        "fast",
        True,
    ],
)
def test_bad_commands(v):
    env = TeleopEnv(scenario="empty", image_size=(8, 8))
    env.reset(seed=0)
    with pytest.raises(ValueError, match="0 < v_x <= 3.5"):
        env.unwrapped.command(v)
    np.testing.assert_array_equal(env.v_d, [2.0, 0.0, 0.0])  # unchanged
    env.close()
