"""TeleopEnv: the paper's teleoperation task as a gymnasium environment (Sec. III-A, III-C, IV)."""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from mavca import dynamics, paper
from mavca.worlds import World, check_world_scenario, make_world

# Bounds of an operator's command (`TeleopEnv.command`), inertial frame [m/s]. Forward: up to the
# paper's highest evaluation speed; lateral and vertical: [R] steering, well inside what the
# policy can follow at j_max (the paper only flies straight lines along x).
COMMAND_FORWARD_MAX = max(paper.EVAL_SPEEDS)
COMMAND_LATERAL_MAX = 1.5
COMMAND_VERTICAL_MAX = 1.0
# [R] Slowest accepted v_d [m/s]: a quarter of the paper's training speed (2 m/s; it evaluates
# 2-3.5 m/s). Episodes last i_max = ceil(f_s x_max / v_d) steps, so a vanishing speed would be
# an endless episode; at 0.5 m/s a corridor takes 1800 steps (6 min of flight).
V_D_MIN = 0.5
RESET_OPTIONS = ("v_d",)  # keys `reset(options=...)` accepts


class TeleopEnv(gym.Env):
    """Fly the operator's straight line and avoid what is in the way, from one RGB camera.

    ## Description
    At t_0 the operator sends a velocity v_d (inertial frame); the requested trajectory is the
    line p_r(t_i) = v_d t_i (eq. 1 with p_r(t_0) = 0, Sec. IV-A), sampled at f_s = 5 Hz. An
    operator may change the command between steps with `env.unwrapped.command(v)`; the request
    then integrates it, p_r(t_{i+1}) = p_r(t_i) + v_d(t_i) dt, and e_p, e_v, the reward and the
    termination use the current command. A fixed command gives exactly the line above. The MAV
    follows the jerk model p''' = u of eq. 6 (`mavca.dynamics`), sees the scene through a
    body-fixed camera and must stay on the line while avoiding the obstacles of the scenario.

    ## Action Space
    `Box(-1, 1, (3,), float32)`: the jerk command u = j_max * action (eq. 6), one component per
    inertial axis, j_max = 2 m/s^3. Finite actions outside [-1, 1] are clipped. With
    `eval_noise=True` an additive jerk noise N(0, 0.01) is applied after clipping (Sec. IV-C).

    ## Observation Space
    `Dict`:
    - `image`: `Box(0, 255, (H, W, 3), uint8)`, the RGB frame I(t_i), 90 deg horizontal FoV.
    - `state`: `Box(-inf, inf, (12,), float32)`, s(t_i):

      | index | meaning                                   | unit    |
      |-------|-------------------------------------------|---------|
      | 0-2   | position error e_p = p - p_r              | m       |
      | 3-5   | velocity error e_v = v - v_d              | m/s     |
      | 6-8   | velocity v                                | m/s     |
      | 9-11  | acceleration v'                           | m/s^2   |
    - `depth` (only with `with_depth=True`, for the APF-CATF baseline): `Box(0, far, (H, W),
      float32)`, ground-truth metres along the optical axis, from the same render.

    ## Rewards (eq. 8)
    1 if |e_p| <= 1 m; 0.5 - |e_p| / (2 e_p,max) if 1 < |e_p| < e_p,max; -i_max on a collision or
    when |e_p| > e_p,max = 25 m.

    ## Starting State
    Hovering (v = a = 0, level, heading +x) at p(t_0) = [0, y_n, 0] with y_n ~ N(0, 3) when
    `eval_noise=True` (Sec. IV-C), else at the origin. The requested line stays y = z = 0.

    ## Episode End
    Terminated on a collision (swept sphere of radius 0.3 m against the world's primitives) or
    when |e_p| > 25 m. Truncated at i = i_max, the smallest integer >= f_s x_max / |v_d| (eq. 7;
    x_max = 180 m in corridors, 90 m on FP, 35 m on PG), with v_d the constructor's speed: a
    later command does not move i_max (nor the failure penalty -i_max).

    ## Commands
    `command(v)`: v is a speed along x (float) or a velocity [v_x, v_y, v_z] in m/s, finite, with
    0 < v_x <= 3.5 (the paper's fastest), |v_y| <= 1.5 and |v_z| <= 1.0; anything else is a
    ValueError. It holds from the next step on and is reported as `info["v_d"]`; `reset` restores
    the constructor's command.

    ## Reset options
    `reset(options={"v_d": 3.0})` sets the requested speed (as the constructor's `v_d`, with
    its i_max) from that episode on, without rebuilding anything; any other key is a
    ValueError naming the valid ones (`RESET_OPTIONS`).

    ## Arguments
    - `scenario`: "train" (a new random corridor every reset), "empty", "TL1".."TL4",
      "TU1".."TU4", "FP", "PG" (see `mavca.SCENARIOS`).
    - `v_d`: requested speed along x [m/s], at least `V_D_MIN` = 0.5 (below it an episode would
      last for ever). `image_size`: (H, W), default (144, 256).
    - `with_depth`: also return the depth image. `eval_noise`: the two noises of Sec. IV-C.
      These switches (and `body_fixed_camera`) must be bools: a string such as "False" is a
      ValueError, not True.
    - `world`: a `World` to fly instead of a named scenario (tests, custom scenes).
    - `body_fixed_camera`: False keeps the camera level (a gimbal).
    - `render_mode`: "rgb_array" makes `render()` return the last camera frame.

    ## Examples
    >>> import gymnasium as gym, mavca
    >>> env = gym.make("mavca/Teleop-v0", scenario="TL1", v_d=2.0)
    >>> obs, info = env.reset(seed=3)
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": int(paper.F_S)}

    def __init__(
        self,
        scenario: str = "train",
        v_d: float = paper.V_D_TRAIN,
        image_size: tuple[int, int] = paper.IMAGE_SIZE,
        with_depth: bool = False,
        eval_noise: bool = True,
        render_mode: str | None = None,
        world: World | None = None,
        body_fixed_camera: bool = paper.CAMERA_BODY_FIXED,
    ) -> None:
        self.scenario = "custom" if world is not None else check_world_scenario(scenario)
        self.speed = check_speed(v_d)
        self.image_size = _check_env_image_size(image_size)
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.render_mode = render_mode
        self.with_depth = check_flag("with_depth", with_depth)
        self.eval_noise = check_flag("eval_noise", eval_noise)
        self.body_fixed_camera = check_flag("body_fixed_camera", body_fixed_camera)
        self.v_d = np.array([self.speed, 0.0, 0.0])

        h, w = self.image_size
        obs = {
            "image": spaces.Box(0, 255, (h, w, 3), np.uint8),
            "state": spaces.Box(-np.inf, np.inf, (12,), np.float32),
        }
        if self.with_depth:
            obs["depth"] = spaces.Box(0.0, paper.CAMERA_FAR, (h, w), np.float32)
        self.observation_space = spaces.Dict(obs)
        self.action_space = spaces.Box(-1.0, 1.0, (3,), np.float32)

        self.world: World | None = world
        self._fixed_world = world is not None or self.scenario != "train"
        self._loaded: World | None = None
        self._renderer = None
        self._collider = None
        self._frame: np.ndarray | None = None

    # --- gymnasium API -------------------------------------------------------------------
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        self.apply_options(options)  # first: a bad option changes nothing
        super().reset(seed=seed)
        if not self._fixed_world:
            self.world = make_world("train", rng=self.np_random)
        elif self.world is None:
            self.world = make_world(self.scenario)
        self._start(self.world)
        info = self._info()
        info["world"] = self.world
        return self._observation(), info

    def step(self, action: np.ndarray) -> tuple[dict[str, np.ndarray], float, bool, bool, dict]:
        reward, terminated, truncated = self._advance(action)
        return self._observation(), reward, terminated, truncated, self._info()

    def render(self) -> np.ndarray | None:
        if self.render_mode == "rgb_array":
            return self._frame
        return None

    def close(self) -> None:
        """Free the renderer; a later `reset()` builds the world again from scratch."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        self._collider = None
        self._loaded = None

    # --- extras --------------------------------------------------------------------------
    @property
    def reference(self) -> np.ndarray:
        """p_r(t_i), the requested position at the current step: v_d t_i for a fixed command."""
        return self._anchor_p + self.v_d * (self.i - self._anchor_i) * paper.DT

    def command(self, v: float | np.ndarray) -> np.ndarray:
        """Set the operator's command v_d (see "Commands" above) from the next step on.

        Returns the command in force. Resending the current command changes nothing.
        """
        v_d = check_command(v)
        if not np.array_equal(v_d, self.v_d):
            self._anchor_p, self._anchor_i = self.reference, self.i
            self.v_d = v_d
        return self.v_d.copy()

    def render_chase(
        self, image_size: tuple[int, int] = (360, 640), back: float = 6.0, up: float = 2.5
    ) -> np.ndarray:
        """A third-person view from behind and above the MAV, for figures."""
        p = self.state.p
        return self._renderer.render_view(
            eye=p + np.array([-back, 0.0, up]),
            target=p + np.array([4.0, 0.0, 0.0]),
            image_size=image_size,
        )

    def apply_options(self, options: dict[str, Any] | None) -> None:
        """`reset` options: {"v_d": speed} sets the requested speed along x (as the
        constructor's `v_d`) from this episode on; any other key is a ValueError."""
        options = {} if options is None else options
        if not isinstance(options, dict):
            raise ValueError(f"options must be a dict such as {{'v_d': 2.0}}, got {options!r}")
        unknown = sorted(set(options) - set(RESET_OPTIONS))
        if unknown:
            raise ValueError(f"unknown reset option(s) {unknown}; valid: {RESET_OPTIONS}")
        if "v_d" in options:
            self.speed = check_speed(options["v_d"])

    # --- internals -----------------------------------------------------------------------
    def _start(self, world: World) -> None:
        """Begin an episode in `world`: load it, hover at the (noisy) start, restore v_d."""
        self._load(world)
        self.i_max = paper.i_max_for(world.x_max, self.speed)
        y_n = self.np_random.normal(0.0, paper.START_Y_STD) if self.eval_noise else 0.0
        self.state = dynamics.hover(np.array([0.0, y_n, 0.0]))
        self.i = 0
        self.v_d = np.array([self.speed, 0.0, 0.0])
        self._anchor_p, self._anchor_i = np.zeros(3), 0  # p_r and i where v_d last changed
        self.inputs = dynamics.physical_inputs(self.state.a, self.state.R, np.zeros(3))
        self.jerk = np.zeros(3)
        self.collision = False
        self.collision_point: np.ndarray | None = None

    def _advance(self, action: np.ndarray) -> tuple[float, bool, bool]:
        """One control period under `action`: (reward, terminated, truncated)."""
        action = np.asarray(action, dtype=float)
        if action.shape != (3,) or not np.all(np.isfinite(action)):
            got = action.tolist() if action.size <= 12 else f"an array of shape {action.shape}"
            raise ValueError(f"action must be a finite array of shape (3,), got {got}")
        self.jerk = np.clip(action, -1.0, 1.0) * paper.J_MAX
        u = self.jerk
        if self.eval_noise:
            u = u + self.np_random.normal(0.0, paper.JERK_NOISE_STD, size=3)

        start = self.state
        self.state, self.inputs = dynamics.step(start, u)
        self.i += 1
        self.collision, self.collision_point = self._collider.sweep(_sweep_points(start, u))

        e_p = float(np.linalg.norm(self.state.p - self.reference))
        deviation_exceeded = e_p > paper.E_P_MAX
        terminated = self.collision or deviation_exceeded
        truncated = not terminated and self.i >= self.i_max
        return reward_eq8(e_p, terminated, self.i_max), terminated, truncated

    def _state_vector(self) -> np.ndarray:
        """s(t_i) of the observation: e_p, e_v, v, a (float32)."""
        s = self.state
        return np.concatenate([s.p - self.reference, s.v - self.v_d, s.v, s.a]).astype(np.float32)

    def _load(self, world: World) -> None:
        from mavca.collide import Collider
        from mavca.render import Renderer

        if self._renderer is None:
            self._renderer = Renderer(self.image_size, body_fixed=self.body_fixed_camera)
        if self._loaded is not world:
            self._renderer.load_world(world)
            self._collider = Collider(world, paper.MAV_RADIUS)
            self._loaded = world

    def _observation(self) -> dict[str, np.ndarray]:
        rgb, depth = self._renderer.render(self.state.p, self.state.R, depth=self.with_depth)
        self._frame = rgb
        obs = {"image": rgb, "state": self._state_vector()}
        if self.with_depth:
            obs["depth"] = depth
        return obs

    def _info(self) -> dict[str, Any]:
        s = self.state
        e_p = float(np.linalg.norm(s.p - self.reference))
        return {
            "position": s.p.copy(),
            "velocity": s.v.copy(),
            "acceleration": s.a.copy(),
            "rotation": s.R.copy(),
            "reference": self.reference,
            "v_d": self.v_d.copy(),
            "collision": bool(self.collision),
            "collision_point": self.collision_point,
            "deviation_exceeded": e_p > paper.E_P_MAX,
            "jerk": self.jerk.copy(),
            "thrust": self.inputs.thrust,
            "body_rates": self.inputs.body_rates.copy(),
            "t": self.i * paper.DT,
            "step": self.i,
            "i_max": self.i_max,
            "fov_deg": paper.FOV_DEG,
            "scenario": self.scenario,
        }


def reward_eq8(e_p: float, failed: bool, i_max: int) -> float:
    """Eq. 8: 1 near the line, a linear decay out to e_p,max, -i_max on failure."""
    if failed:
        return -float(i_max)
    if e_p <= 1.0:
        return 1.0
    return 0.5 - e_p / (2.0 * paper.E_P_MAX)


_SWEEP_TIMES = np.linspace(0.0, paper.DT, paper.COLLISION_SUBSTEPS + 1)[:, None]  # [s]


def _sweep_points(start: dynamics.MAVState, u: np.ndarray) -> np.ndarray:
    """Positions along the exact cubic path of one control period, for the swept-sphere test."""
    return dynamics.integrate_jerk(start.p, start.v, start.a, u, _SWEEP_TIMES)[0]


def check_speed(v_d: float) -> float:
    """v_d as a float, or ValueError: a finite speed of at least V_D_MIN m/s."""
    try:
        speed = float(v_d) if not isinstance(v_d, bool | str) else math.nan
    except (TypeError, ValueError):
        speed = math.nan
    if not math.isfinite(speed) or speed < V_D_MIN:
        raise ValueError(
            f"v_d must be a finite positive speed >= {V_D_MIN:g} m/s (the paper uses "
            f"{paper.EVAL_SPEEDS}), got {v_d!r}"
        )
    return speed


def check_flag(name: str, value: bool) -> bool:
    """A switch must be a real bool: bool("False") is True, so strings are refused."""
    if not isinstance(value, bool | np.bool_):
        raise ValueError(f"{name} must be True or False, got {value!r}")
    return bool(value)


def check_command(v: float | np.ndarray) -> np.ndarray:
    """An operator's command as a velocity [v_x, v_y, v_z] (a float means [v, 0, 0]), or
    ValueError naming the bounds."""
    try:
        arr = np.asarray(v, dtype=float) if not isinstance(v, bool | str) else None
    except (TypeError, ValueError):
        arr = None
    if arr is None:
        arr = np.full(3, math.nan)
    if arr.ndim == 0:
        arr = np.array([float(arr), 0.0, 0.0])
    bounds = (
        f"0 < v_x <= {COMMAND_FORWARD_MAX:g}, |v_y| <= {COMMAND_LATERAL_MAX:g}, "
        f"|v_z| <= {COMMAND_VERTICAL_MAX:g} m/s"
    )
    ok = (
        arr.shape == (3,)
        and bool(np.all(np.isfinite(arr)))
        and 0.0 < arr[0] <= COMMAND_FORWARD_MAX
        and abs(arr[1]) <= COMMAND_LATERAL_MAX
        and abs(arr[2]) <= COMMAND_VERTICAL_MAX
    )
    if not ok:
        raise ValueError(
            f"a command is a speed along x or a finite [v_x, v_y, v_z] with {bounds}; got {v!r}"
        )
    return arr.copy()


def _check_env_image_size(image_size: tuple[int, int]) -> tuple[int, int]:
    """The env's (height, width): two ints >= 8, the smallest the encoders take (stricter than
    mavca.camera.check_image_size, which any positive size passes)."""
    ok = (
        isinstance(image_size, tuple | list)
        and len(image_size) == 2
        and all(isinstance(n, int | np.integer) and not isinstance(n, bool) for n in image_size)
        and min(image_size) >= 8
    )
    if not ok:
        raise ValueError(
            f"image_size must be (height, width), two integers >= 8, e.g. {paper.IMAGE_SIZE}; "
            f"got {image_size!r}"
        )
    return int(image_size[0]), int(image_size[1])
