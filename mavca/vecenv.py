"""The training envs of a profile: vectorised for SB3, the held-out corridors of the evaluation
during training, and the wrapper that feeds SAC a frozen encoder's features instead of pixels."""

from __future__ import annotations

import functools
import os
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecEnv, VecEnvWrapper

from mavca import stopping
from mavca.policy import DepthEncoder, to_nchw
from mavca.profiles import Profile
from mavca.worlds import World, make_world


def make_env(env_id: str, kwargs: dict) -> gym.Env:
    """Build one env; module-level so that SubprocVecEnv workers can unpickle it (importing
    this module registers mavca/Teleop-v0 in the worker)."""
    return Monitor(gym.make(env_id, **kwargs))


def make_worker_env(env_id: str, kwargs: dict, driver: int) -> gym.Env:
    """`make_env` in a SubprocVecEnv worker that ends with `driver`, the training process,
    however that ends (`stopping.die_with_parent`): SB3's workers otherwise outlive a killed
    trainer, waiting for commands that never come."""
    stopping.die_with_parent(driver)
    return make_env(env_id, kwargs)


def make_vec_env(profile: Profile, n_envs: int | None = None, **overrides: Any) -> VecEnv:
    """The profile's training envs: SubprocVecEnv when n_envs > 1 and vec_env is "subproc";
    `overrides` go to every env's constructor (e.g. with_depth=True)."""
    n = profile.env.n_envs if n_envs is None else n_envs
    kwargs = profile.env.gym_kwargs(**overrides)
    if n > 1 and profile.env.vec_env == "subproc":
        worker = functools.partial(make_worker_env, profile.env.id, kwargs, os.getpid())
        return SubprocVecEnv([worker] * n)
    return DummyVecEnv([functools.partial(make_env, profile.env.id, kwargs)] * n)


def held_out_worlds(n: int, first_seed: int) -> list[World]:
    """n training-like corridors from generator seeds that training never draws from.

    Training corridors come from each env's own `np_random` stream; these come from
    `default_rng(first_seed + k)`, so they are new instances of the training distribution (not
    TL1-TL4, whose layouts are reserved for the evaluation of Table I).
    """
    return [make_world("train", rng=np.random.default_rng(first_seed + k)) for k in range(n)]


class EncodeObservations(VecEnvWrapper):
    """Replace {"image", "state"} by concat(frozen encoder embedding, state) (float32)."""

    def __init__(self, venv: VecEnv, encoder: DepthEncoder) -> None:
        dim = encoder.embed_dim + venv.observation_space["state"].shape[0]
        space = spaces.Box(-np.inf, np.inf, (dim,), np.float32)
        super().__init__(venv, observation_space=space)
        self.encoder = encoder.eval().requires_grad_(False)

    def encode(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        return encode_batch(self.encoder, obs["image"], obs["state"])

    def reset(self) -> np.ndarray:
        return self.encode(self.venv.reset())

    def step_wait(self):  # noqa: ANN201 (VecEnv signature)
        obs, rewards, dones, infos = self.venv.step_wait()
        for info in infos:
            if "terminal_observation" in info:
                last = info["terminal_observation"]
                info["terminal_observation"] = self.encode({k: v[None] for k, v in last.items()})[0]
        return self.encode(obs), rewards, dones, infos


def encode_batch(
    encoder: DepthEncoder, images: np.ndarray, states: np.ndarray, chunk: int = 1024
) -> np.ndarray:
    """concat(embedding, state) for a batch of HWC uint8 images and their states, `chunk`
    images per forward pass: the first conv's activations of 60 k frames in one pass would take
    4.4 GB (a warm start with 60 k demonstrations was killed for memory that way)."""
    images = np.asarray(images)
    with th.no_grad():
        z = np.concatenate(
            [
                encoder.embed(to_nchw(th.as_tensor(images[k : k + chunk]), False)).numpy()
                for k in range(0, max(len(images), 1), chunk)
            ]
        )
    return np.concatenate([z, np.asarray(states, dtype=np.float32).reshape(len(z), -1)], axis=1)
