"""Which loss should drive a CNN shared by actor and critic? A toy pixel task, three set-ups.

    .venv/bin/python benchmarks/encoder_driver.py VARIANT SEED [STEPS]
    VARIANT: critic (our SharedEncoderSACPolicy: the TD loss trains the encoder, the actor sees
             detached features) | actor (SB3's share_features_extractor=True) | separate

The task: move a point to a goal that is visible only in the image (a 3x3 white square on a
24x24 frame); the state holds the point's position. Return = minus the summed distance over 20
steps; the best possible is about -2.4, ignoring the image about -15. Prints one JSON line with
the held-out return after each quarter of training.
"""

from __future__ import annotations

import json
import sys
import time

import gymnasium as gym
import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3 import SAC
from stable_baselines3.sac.policies import SACPolicy

from mavca.policy import CompactCNNExtractor, SharedEncoderSACPolicy

SIZE = 24


class PixelReach(gym.Env):
    """Reach a goal seen only in the image."""

    def __init__(self) -> None:
        self.observation_space = spaces.Dict(
            {
                "image": spaces.Box(0, 255, (SIZE, SIZE, 3), np.uint8),
                "state": spaces.Box(-np.inf, np.inf, (2,), np.float32),
            }
        )
        self.action_space = spaces.Box(-1, 1, (2,), np.float32)

    def _obs(self) -> dict:
        img = np.zeros((SIZE, SIZE, 3), np.uint8)
        i, j = ((self.goal + 1) / 2 * (SIZE - 3)).astype(int)
        img[i : i + 3, j : j + 3] = 255
        return {"image": img, "state": self.p.astype(np.float32)}

    def reset(self, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        self.goal = self.np_random.uniform(-1, 1, 2)
        self.p = self.np_random.uniform(-1, 1, 2)
        return self._obs(), {}

    def step(self, action):
        self.t += 1
        self.p = np.clip(self.p + 0.2 * np.asarray(action), -1.5, 1.5)
        reward = -float(np.linalg.norm(self.p - self.goal))
        return self._obs(), reward, False, self.t >= 20, {}


def held_out_return(model: SAC, n: int = 50) -> float:
    env, total = PixelReach(), []
    for k in range(n):
        obs, _ = env.reset(seed=10_000 + k)
        ret, done = 0.0, False
        while not done:
            action, _ = model.predict(obs, deterministic=True)
            obs, r, terminated, truncated, _ = env.step(action)
            ret += r
            done = terminated or truncated
        total.append(ret)
    return float(np.mean(total))


def main() -> None:
    variant, seed = sys.argv[1], int(sys.argv[2])
    steps = int(sys.argv[3]) if len(sys.argv) > 3 else 6000
    if variant not in ("critic", "actor", "separate"):
        raise ValueError(f"unknown variant {variant!r}; valid: critic, actor, separate")
    th.set_num_threads(1)
    kw = dict(
        features_extractor_class=CompactCNNExtractor,
        features_extractor_kwargs=dict(
            channels=(16, 32), kernels=(3, 3), strides=(2, 2), features=64
        ),
        net_arch=[128, 64],
        normalize_images=False,
    )
    if variant == "separate":
        policy, kw["share_features_extractor"] = SACPolicy, False
    else:
        policy, kw["encoder_driver"] = SharedEncoderSACPolicy, variant
    model = SAC(
        policy,
        PixelReach(),
        policy_kwargs=kw,
        batch_size=64,
        learning_starts=500,
        buffer_size=steps,
        seed=seed,
        learning_rate=1e-3,
    )
    t0, curve = time.time(), []
    for _ in range(4):
        model.learn(steps // 4, reset_num_timesteps=False)
        curve.append(round(held_out_return(model), 2))
    result = {
        "variant": variant,
        "seed": seed,
        "steps": steps,
        "curve": curve,
        "sec": round(time.time() - t0),
    }
    print(json.dumps(result), flush=True)


if __name__ == "__main__":
    main()
