"""Env steps/s on one core, and the share of each step spent rendering.

    .venv/bin/python benchmarks/env_speed.py [--steps 300] [--scenario TL1]

For each image size, with and without depth, it runs a noisy episode segment with a smooth
random policy and times (a) whole env steps and (b) the renderer's share of them, then (c) the
same renders alone, replayed at the recorded poses.
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from mavca.envs import TeleopEnv  # noqa: E402


def bench(scenario: str, image_size: tuple[int, int], with_depth: bool, steps: int) -> dict:
    env = TeleopEnv(scenario=scenario, image_size=image_size, with_depth=with_depth)
    env.reset(seed=0)
    renderer = env._renderer
    render_time = 0.0
    poses = []
    original = renderer.render

    def timed_render(position, rotation, depth=False):
        nonlocal render_time
        poses.append((position.copy(), rotation.copy()))
        t0 = time.perf_counter()
        out = original(position, rotation, depth=depth)
        render_time += time.perf_counter() - t0
        return out

    renderer.render = timed_render
    rng = np.random.default_rng(0)
    action = np.zeros(3)
    t0 = time.perf_counter()
    for _ in range(steps):
        action = np.clip(0.8 * action + 0.2 * rng.uniform(-1, 1, 3), -1, 1)
        action[0] = 0.3
        _, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            env.reset()
    total = time.perf_counter() - t0
    renderer.render = original
    t1 = time.perf_counter()
    for p, r in poses[-steps:]:
        original(p, r, depth=with_depth)
    render_alone = (time.perf_counter() - t1) / min(steps, len(poses))
    env.close()
    return {
        "size": f"{image_size[1]}x{image_size[0]}",
        "depth": with_depth,
        "steps_per_s": steps / total,
        "step_ms": 1e3 * total / steps,
        "render_ms": 1e3 * render_alone,
        "render_share": render_time / total,
        "step_over_render": (total / steps) / render_alone - 1.0,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=300)
    parser.add_argument("--scenario", default="TL1")
    args = parser.parse_args()
    print(f"scenario {args.scenario}, {args.steps} steps each, one process")
    print(
        f"{'size':>8} {'depth':>6} {'steps/s':>8} {'step ms':>8} {'render ms':>9} "
        f"{'render share':>12} {'step/render-1':>13}"
    )
    for size in [(144, 256), (36, 64)]:
        for with_depth in (False, True):
            r = bench(args.scenario, size, with_depth, args.steps)
            print(
                f"{r['size']:>8} {str(r['depth']):>6} {r['steps_per_s']:8.1f} "
                f"{r['step_ms']:8.2f} {r['render_ms']:9.2f} {r['render_share']:12.1%} "
                f"{r['step_over_render']:13.1%}"
            )


if __name__ == "__main__":
    main()
