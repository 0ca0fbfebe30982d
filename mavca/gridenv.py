"""TeleopGridEnv and its native vector env: the Teleop task seen as a depth grid, no renderer.

`mavca/Teleop-v0` renders an RGB frame each step for a frozen encoder to turn into a coarse
proximity grid. This env gives that grid directly, exactly, from the world's primitives
(`mavca.raycast`), so a policy on the grid trains at thousands of steps per second.
Dynamics, reward, termination, noise, commands and the np_random draws are Teleop-v0's own
code (`TeleopEnv`), so with the same world, seed and actions the states are bit for bit equal.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode
from gymnasium.vector.utils import batch_space

from mavca import paper, raycast
from mavca.envs import TeleopEnv
from mavca.worlds import World, check_world_scenario, make_world

GRID = (9, 16)  # proximity grid (rows, cols): the cpu profile's depth-target grid
DEPTH_MAX = 20.0  # depth at which proximity reaches 0 [m] (the cpu profile's depth_max)
RAY_IMAGE = (36, 64)  # pixel rays cast per frame: the cpu profile's camera, 4 x 4 per cell
POOL_SIZE = 8  # training corridors a vector env flies at once (at most one per sub-env)
REFRESH_EVERY = 128  # episode starts (over all sub-envs) between two fresh pool corridors
POOL_STREAM = 1  # the pool's generator is seeded (seed, POOL_STREAM): apart from sub-env 0's


class TeleopGridEnv(TeleopEnv):
    """`mavca/Teleop-v0` with a proximity grid instead of the camera image.

    ## Observation Space
    `Dict`:
    - `grid`: `Box(0, 1, (9, 16), float32)`, per cell 1 - min(d, 20) / 20 with d the minimum
      z-depth [m] over the cell's 4 x 4 pixel rays of a 36 x 64 camera (90 deg horizontal FoV,
      body-fixed, near plane 0.05 m): `mavca.pretrain.depth_targets` of the rendered depth,
      from exact ray casting against the primitives (cylinders and spheres exact, where the
      renderer draws facets).
    - `state`: as Teleop-v0, s(t_i) = (e_p, e_v, v, v') (12,).

    Everything else (actions, reward eq. 8, episode end, noise, `command`, reset options)
    is Teleop-v0's; see `mavca.envs.TeleopEnv`.

    ## Arguments
    `scenario`, `v_d`, `eval_noise`, `world`, `body_fixed_camera` as Teleop-v0; `grid`,
    `depth_max` and `rays` (the ray image (H, W), a multiple of the grid) set the observation.

    >>> import gymnasium as gym, mavca
    >>> env = gym.make("mavca/TeleopGrid-v0", scenario="TL1")
    >>> obs, info = env.reset(seed=3)      # obs["grid"]: (9, 16) float32
    """

    metadata = {"render_modes": [], "render_fps": int(paper.F_S)}

    def __init__(
        self,
        scenario: str = "train",
        v_d: float = paper.V_D_TRAIN,
        eval_noise: bool = True,
        world: World | None = None,
        body_fixed_camera: bool = paper.CAMERA_BODY_FIXED,
        grid: tuple[int, int] = GRID,
        depth_max: float = DEPTH_MAX,
        rays: tuple[int, int] = RAY_IMAGE,
    ) -> None:
        super().__init__(
            scenario=scenario,
            v_d=v_d,
            image_size=rays,
            eval_noise=eval_noise,
            world=world,
            body_fixed_camera=body_fixed_camera,
        )
        self.grid, self.depth_max = check_grid(grid, rays, depth_max)
        self.observation_space = spaces.Dict(
            {
                "grid": spaces.Box(0.0, 1.0, self.grid, np.float32),
                "state": spaces.Box(-np.inf, np.inf, (12,), np.float32),
            }
        )
        self.camera = raycast.Camera.make(self.image_size, paper.FOV_DEG)
        self.scene: raycast.Scene | None = None

    def close(self) -> None:
        self._collider, self.scene, self._loaded = None, None, None

    def render(self) -> None:
        return None

    def cast_grid(self) -> np.ndarray:
        """The proximity grid at the current pose (9, 16) float32."""
        return cast_grids(self.scene, self.camera, [self], self.depth_max, self.grid)[0]

    def _load(self, world: World) -> None:
        if self._loaded is not world:
            self.use_geometry(world, *geometry(world))

    def use_geometry(self, world: World, scene: raycast.Scene, collider: Any) -> None:
        """Fly `world` with ready-made geometry (a vector env shares it between sub-envs)."""
        self.scene, self._collider, self._loaded = scene, collider, world

    def _observation(self) -> dict[str, np.ndarray]:
        return {"grid": self.cast_grid(), "state": self._state_vector()}


def geometry(world: World) -> tuple[raycast.Scene, Any]:
    """What a grid env needs of a world: the ray-casting scene and the collider."""
    from mavca.collide import Collider

    return raycast.Scene.from_world(world), Collider(world, paper.MAV_RADIUS)


def cast_grids(
    scene: raycast.Scene,
    camera: raycast.Camera,
    envs: list[TeleopGridEnv],
    depth_max: float,
    grid: tuple[int, int],
) -> np.ndarray:
    """Proximity grids (N, rows, cols) of envs flying the same scene, in one batch."""
    eyes = np.array([e.state.p for e in envs])
    rots = np.array([e.state.R for e in envs])
    nearest = raycast.cast_cells(
        scene, camera, eyes, rots, grid, depth_max, paper.CAMERA_NEAR, envs[0].body_fixed_camera
    )
    return (1.0 - nearest / np.float32(depth_max)).astype(np.float32)


def check_grid(
    grid: tuple[int, int], rays: tuple[int, int], depth_max: float
) -> tuple[tuple[int, int], float]:
    """(grid, depth_max) or ValueError: a grid of positive ints dividing the ray image, and a
    finite positive depth_max."""
    ok = (
        isinstance(grid, tuple | list)
        and len(grid) == 2
        and all(isinstance(g, int | np.integer) and not isinstance(g, bool) and g > 0 for g in grid)
    )
    if not ok or rays[0] % grid[0] or rays[1] % grid[1]:
        raise ValueError(f"grid must be two positive ints dividing rays {rays}, got {grid!r}")
    if not (isinstance(depth_max, int | float) and np.isfinite(depth_max) and depth_max > 0):
        raise ValueError(f"depth_max must be a finite positive distance [m], got {depth_max!r}")
    return (int(grid[0]), int(grid[1])), float(depth_max)


class TeleopGridVecEnv(gym.vector.VectorEnv):
    """N TeleopGridEnv MAVs stepped in one process, their grids cast in one batch.

    `gymnasium.make_vec("mavca/TeleopGrid-v0", num_envs=N,
    vectorization_mode="vector_entry_point", ...)`; keyword arguments as `TeleopGridEnv`, plus
    `autoreset_mode` (gymnasium's `AutoresetMode`, default NEXT_STEP: the step after an
    episode's end resets that sub-env, ignores its action and returns reward 0;
    SAME_STEP: it resets at once and `info["final_obs"]` holds the last observation).
    Sub-env i is a `TeleopGridEnv` (`self.envs[i]`), seeded with seed + i at the first reset.

    Corridor pool (scenario "train", no `world`): the sub-envs fly a pool of
    min(N, POOL_SIZE) corridors, drawn at `reset` from the pool's own generator (seeded from
    the reset seed). Each episode start takes the next pool slot in turn, and every
    `refresh_every` (default REFRESH_EVERY) episode starts the oldest corridor is replaced by a
    fresh one, generated inside the step that needs it (so measured steps/s include it): a
    corridor serves about `refresh_every` episodes in all, and episodes of N sub-envs lasting L
    steps see a fresh corridor every refresh_every L / N vector steps (training over millions
    of steps may set it low, e.g. 8, to see thousands of corridors). With a fixed world every
    sub-env flies it.

    Info: arrays over sub-envs of "collision", "deviation_exceeded", "step" and "v_d" (N, 3).
    """

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": []}

    def __init__(
        self,
        num_envs: int,
        scenario: str = "train",
        v_d: float = paper.V_D_TRAIN,
        eval_noise: bool = True,
        world: World | None = None,
        body_fixed_camera: bool = paper.CAMERA_BODY_FIXED,
        grid: tuple[int, int] = GRID,
        depth_max: float = DEPTH_MAX,
        rays: tuple[int, int] = RAY_IMAGE,
        autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
        refresh_every: int = REFRESH_EVERY,
    ) -> None:
        for name, value in (("num_envs", num_envs), ("refresh_every", refresh_every)):
            if not isinstance(value, int | np.integer) or isinstance(value, bool) or value < 1:
                raise ValueError(f"{name} must be a positive int, got {value!r}")
        self.refresh_every = int(refresh_every)
        mode = AutoresetMode(autoreset_mode)
        if mode == AutoresetMode.DISABLED:
            raise ValueError("autoreset_mode must be NEXT_STEP or SAME_STEP, got DISABLED")
        check_world_scenario(scenario)
        kwargs = dict(v_d=v_d, eval_noise=eval_noise, body_fixed_camera=body_fixed_camera)
        kwargs.update(grid=grid, depth_max=depth_max, rays=rays)
        self.envs = [TeleopGridEnv(scenario, world=world, **kwargs) for _ in range(num_envs)]
        self.num_envs = int(num_envs)
        self.metadata = dict(self.metadata, autoreset_mode=mode)
        self.autoreset_mode = mode
        first = self.envs[0]
        self.single_observation_space = first.observation_space
        self.single_action_space = first.action_space
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.camera, self.grid, self.depth_max = first.camera, first.grid, first.depth_max
        self._pooled = world is None and scenario == "train"
        self._fixed = world if world is not None else None
        if not self._pooled and self._fixed is None:
            self._fixed = make_world(scenario)
        self._pool: list[tuple] = []  # (world, scene, collider), oldest first
        self._pool_rng = np.random.default_rng()
        self._next_slot, self._starts = 0, 0
        self._done = np.zeros(self.num_envs, dtype=bool)

    # --- gymnasium VectorEnv API ---------------------------------------------------------
    def reset(
        self, *, seed: int | list[int] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        seeds = _seeds(seed, self.num_envs)
        for env in self.envs:
            env.apply_options(options)  # validates before anything changes
        if self._pooled:
            entropy = None if seed is None else (seeds[0], POOL_STREAM)
            self._pool_rng = np.random.default_rng(entropy)
            size = min(self.num_envs, POOL_SIZE)
            self._pool = [self._fresh_corridor() for _ in range(size)]
            self._next_slot, self._starts = 0, 0
        elif self._fixed is not None and self.envs[0]._loaded is not self._fixed:
            shared = geometry(self._fixed)
            for env in self.envs:
                env.use_geometry(self._fixed, *shared)
        for env, s in zip(self.envs, seeds, strict=True):
            self._reset_one(env, s)
        self._done[:] = False
        return self._observations(), self._infos()

    def step(
        self, actions: np.ndarray
    ) -> tuple[dict[str, np.ndarray], np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        actions = np.asarray(actions, dtype=float)
        if actions.shape != (self.num_envs, 3):
            raise ValueError(f"actions must have shape ({self.num_envs}, 3), got {actions.shape}")
        if not np.all(np.isfinite(actions)):
            raise ValueError("actions must be finite, got NaN or inf")
        rewards = np.zeros(self.num_envs)
        terminated = np.zeros(self.num_envs, dtype=bool)
        truncated = np.zeros(self.num_envs, dtype=bool)
        for i, env in enumerate(self.envs):
            if self._done[i]:  # NEXT_STEP: this step resets the sub-env
                self._reset_one(env, None)
            else:
                rewards[i], terminated[i], truncated[i] = env._advance(actions[i])
        ended = terminated | truncated
        obs = self._observations()
        infos = self._infos()
        if self.autoreset_mode == AutoresetMode.SAME_STEP and ended.any():
            infos["final_obs"] = np.array(
                [{k: v[i] for k, v in obs.items()} if ended[i] else None for i in range(len(ended))]
            )
            infos["final_info"] = {k: v.copy() for k, v in infos.items() if k != "final_obs"}
            infos["_final_obs"] = infos["_final_info"] = ended.copy()
            for i in np.flatnonzero(ended):
                self._reset_one(self.envs[i], None)
            fresh = self._observations(np.flatnonzero(ended))
            for k in obs:
                obs[k][ended] = fresh[k]
            self._done[:] = False
        else:
            self._done = ended
        return obs, rewards, terminated, truncated, infos

    def close_extras(self, **kwargs: Any) -> None:
        for env in self.envs:
            env.close()
        self._pool = []

    # --- extras --------------------------------------------------------------------------
    def command(self, v: float | np.ndarray, index: int | None = None) -> None:
        """The operator's command (see TeleopEnv.command) for sub-env `index`, or for all."""
        for env in self.envs if index is None else [self.envs[index]]:
            env.command(v)

    # --- internals -----------------------------------------------------------------------
    def _reset_one(self, env: TeleopGridEnv, seed: int | None) -> None:
        gym.Env.reset(env, seed=seed)
        if self._pooled:
            env.use_geometry(*self._take_corridor())
            env.world = env._loaded
        else:
            env.world = self._fixed
        env._start(env.world)

    def _take_corridor(self) -> tuple:
        """The next pool slot's (world, scene, collider); every `refresh_every` calls the
        oldest corridor is replaced first."""
        self._starts += 1
        if self._starts % self.refresh_every == 0:
            self._pool = self._pool[1:] + [self._fresh_corridor()]
        self._next_slot = (self._next_slot + 1) % len(self._pool)
        return self._pool[self._next_slot]

    def _fresh_corridor(self) -> tuple:
        world = make_world("train", rng=self._pool_rng)
        return (world, *geometry(world))

    def _observations(self, index: np.ndarray | None = None) -> dict[str, np.ndarray]:
        idx = np.arange(self.num_envs) if index is None else np.asarray(index)
        grids = np.empty((len(idx), *self.grid), np.float32)
        groups: dict[int, list[int]] = {}
        for k, i in enumerate(idx):
            groups.setdefault(id(self.envs[i].scene), []).append(k)
        for members in groups.values():
            envs = [self.envs[idx[k]] for k in members]
            grids[members] = cast_grids(envs[0].scene, self.camera, envs, self.depth_max, self.grid)
        states = np.array([self.envs[i]._state_vector() for i in idx], dtype=np.float32)
        return {"grid": grids, "state": states.reshape(len(idx), 12)}

    def _infos(self) -> dict[str, Any]:
        positions = np.array([e.state.p for e in self.envs])
        references = np.array([e.reference for e in self.envs])
        info = {
            "collision": np.array([e.collision for e in self.envs], dtype=bool),
            "deviation_exceeded": np.linalg.norm(positions - references, axis=1) > paper.E_P_MAX,
            "step": np.array([e.i for e in self.envs]),
            "v_d": np.array([e.v_d for e in self.envs]),
        }
        info.update({f"_{k}": np.ones(self.num_envs, dtype=bool) for k in list(info)})
        return info


def _seeds(seed: int | list[int] | None, n: int) -> list[int | None]:
    """Per sub-env seeds: seed + i for an int, as given for a list, None for None."""
    if seed is None:
        return [None] * n
    if isinstance(seed, int | np.integer) and not isinstance(seed, bool):
        return [int(seed) + i for i in range(n)]
    seeds = list(seed)
    if len(seeds) != n:
        raise ValueError(f"need one seed per sub-env ({n}), got {len(seeds)}")
    return seeds


def sb3_vec_env(**kwargs: Any) -> Any:
    """A `TeleopGridVecEnv` (keyword arguments as its own) behind SB3's `VecEnv` interface,
    for `SAC("MultiInputPolicy", sb3_vec_env(num_envs=64), ...)` and PPO alike."""
    from stable_baselines3.common.vec_env import VecEnv

    class SB3GridVecEnv(VecEnv):
        """SB3's conventions over the native vector env: it resets a finished sub-env at once,
        puts its last observation in `infos[i]["terminal_observation"]` and marks a truncation
        with `infos[i]["TimeLimit.truncated"]`."""

        def __init__(self, venv: TeleopGridVecEnv) -> None:
            self.venv = venv
            super().__init__(venv.num_envs, venv.single_observation_space, venv.single_action_space)
            self._actions: np.ndarray | None = None

        def reset(self) -> dict[str, np.ndarray]:
            seed = self._seeds[0] if self._seeds else None
            obs, _ = self.venv.reset(seed=seed, options=self._options[0] or None)
            self._reset_seeds()
            self._reset_options()
            return obs

        def step_async(self, actions: np.ndarray) -> None:
            self._actions = np.asarray(actions)

        def step_wait(self):  # noqa: ANN201 (VecEnv signature)
            obs, rewards, terminated, truncated, infos = self.venv.step(self._actions)
            dones = terminated | truncated
            out = [{} for _ in range(self.num_envs)]
            for i in np.flatnonzero(dones):
                out[i]["terminal_observation"] = infos["final_obs"][i]
                out[i]["TimeLimit.truncated"] = bool(truncated[i] and not terminated[i])
            return obs, rewards.astype(np.float32), dones, out

        def close(self) -> None:
            self.venv.close()

        def get_attr(self, attr_name: str, indices: Any = None) -> list:
            return [getattr(self.venv.envs[i], attr_name) for i in self._get_indices(indices)]

        def set_attr(self, attr_name: str, value: Any, indices: Any = None) -> None:
            for i in self._get_indices(indices):
                setattr(self.venv.envs[i], attr_name, value)

        def env_method(self, method_name: str, *args: Any, indices: Any = None, **kw: Any) -> list:
            envs = [self.venv.envs[i] for i in self._get_indices(indices)]
            return [getattr(e, method_name)(*args, **kw) for e in envs]

        def env_is_wrapped(self, wrapper_class: type, indices: Any = None) -> list[bool]:
            return [False for _ in self._get_indices(indices)]

    kwargs["autoreset_mode"] = AutoresetMode.SAME_STEP
    return SB3GridVecEnv(TeleopGridVecEnv(**kwargs))
