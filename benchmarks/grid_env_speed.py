"""Env steps/s of the depth-only vector env against the rendering env, on one core, in one run.

    taskset -c 0 .venv/bin/python benchmarks/grid_env_speed.py [--seconds 6] [--resets 20]

TeleopGrid-v0 (`gymnasium.make_vec(..., vectorization_mode="vector_entry_point")`) with 1, 16,
64 and 256 sub-envs on training corridors: random actions uniform in [-1, 1], autoreset and the
corridor pool's fresh corridors included (the first reset is not). Teleop-v0 at 64x36 and
256x144 on TL1 (`env_speed.bench`'s smooth random policy, no depth). The reset median is
Teleop-v0's, each reset a fresh training corridor at 64x36 (`env_speed.bench_resets`).
Rates are given per wall second and per CPU second of this process (the machine may be shared).
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402
from env_speed import bench_resets  # noqa: E402  (benchmarks/env_speed.py, beside this)

import mavca  # noqa: E402, F401  (registers the envs)
from mavca.envs import TeleopEnv  # noqa: E402


def bench_grid(num_envs: int, seconds: float, seed: int = 0) -> dict:
    """Env steps/s of TeleopGrid-v0 with num_envs sub-envs, timed over about `seconds`."""
    vec = gym.make_vec(
        "mavca/TeleopGrid-v0", num_envs=num_envs, vectorization_mode="vector_entry_point"
    )
    vec.reset(seed=seed)
    rng = np.random.default_rng(seed)
    steps, episodes = 0, 0
    t0, c0 = time.perf_counter(), time.process_time()
    while time.perf_counter() - t0 < seconds:
        _, _, terminated, truncated, _ = vec.step(rng.uniform(-1.0, 1.0, (num_envs, 3)))
        steps += 1
        episodes += int(np.sum(terminated | truncated))
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    vec.close()
    n = steps * num_envs
    return {"wall": n / wall, "cpu": n / cpu, "env_steps": n, "episodes": episodes}


def bench_teleop(image_size: tuple[int, int], steps: int, scenario: str = "TL1") -> dict:
    """Steps/s of Teleop-v0 (RGB only) under `env_speed.bench`'s smooth random policy; the
    resets after a crash are not timed (the reset line measures them)."""
    env = TeleopEnv(scenario=scenario, image_size=image_size)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    action, wall, cpu = np.zeros(3), 0.0, 0.0
    for _ in range(steps):
        action = np.clip(0.8 * action + 0.2 * rng.uniform(-1, 1, 3), -1, 1)
        action[0] = 0.3
        t0, c0 = time.perf_counter(), time.process_time()
        _, _, terminated, truncated, _ = env.step(action)
        wall, cpu = wall + time.perf_counter() - t0, cpu + time.process_time() - c0
        if terminated or truncated:
            env.reset()
    env.close()
    return {"wall": steps / wall, "cpu": steps / cpu}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=6.0, help="timed per vector env size")
    parser.add_argument("--steps", type=int, default=200, help="Teleop-v0 steps per image size")
    parser.add_argument("--resets", type=int, default=20, help="timed Teleop-v0 resets")
    args = parser.parse_args()
    print("TeleopGrid-v0, training corridors, random actions, autoreset included")
    print(f"{'envs':>6} {'steps/s':>9} {'per CPU s':>10} {'env steps':>10} {'episodes':>9}")
    for n in (1, 16, 64, 256):
        r = bench_grid(n, args.seconds)
        print(f"{n:>6} {r['wall']:9.0f} {r['cpu']:10.0f} {r['env_steps']:>10} {r['episodes']:>9}")
    for h, w in ((36, 64), (144, 256)):
        r = bench_teleop((h, w), args.steps)
        print(f"Teleop-v0 {w}x{h} on TL1: {r['wall']:.1f} steps/s, {r['cpu']:.1f} per CPU s")
    r = bench_resets(args.resets)
    print(
        f"Teleop-v0 reset, new training corridor, 64x36, {args.resets} resets (medians, ms): "
        f"{r['reset_ms']:.1f} wall (p90 {r['reset_p90_ms']:.1f}), {r['reset_cpu_ms']:.1f} CPU"
        f" = generate {r['generate_ms']:.1f} + load {r['load_ms']:.1f}"
        f" + collider {r['collider_ms']:.1f} + rest {r['rest_ms']:.1f}"
    )


if __name__ == "__main__":
    main()
