"""Env steps/s and resets on one core: the share of each step spent rendering, and what a
reset with a new training corridor costs.

    .venv/bin/python benchmarks/env_speed.py [--steps 300] [--scenario TL1] [--resets 30]

Steps: for each image size, with and without depth, it runs a noisy episode segment with a
smooth random policy and times (a) whole env steps and (b) the renderer's share of them, then
(c) the same renders alone, replayed at the recorded poses.

Resets: `env.reset()` of a `scenario="train"` env at 36x64, each drawing a new corridor, timed
whole (median and 90th percentile, wall and CPU time of this process) and split into the
corridor's generation (`make_world`), loading it into the renderer, building the collider, and
the rest (first observation).
"""

from __future__ import annotations

import argparse
import os
import time
from collections import defaultdict

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402
from timing import wrap_timer  # noqa: E402  (benchmarks/timing.py, beside this script)

from mavca import collide, envs, render  # noqa: E402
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


def bench_resets(n: int, image_size: tuple[int, int] = (36, 64)) -> dict:
    """Median cost of env.reset() with a new training corridor, and its parts [ms]."""
    totals: dict[str, float] = defaultdict(float)
    wrap_timer(envs, "make_world", totals, "generate")
    wrap_timer(render.Renderer, "load_world", totals, "load")
    wrap_timer(collide, "Collider", totals, "collider")
    env = TeleopEnv(scenario="train", image_size=image_size)
    env.reset(seed=0)  # client start-up and first textures
    walls, cpus, parts = [], [], defaultdict(list)
    for _ in range(n):
        totals.clear()
        t0, c0 = time.perf_counter(), time.process_time()
        env.reset()
        walls.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
        for key in ("generate", "load", "collider"):
            parts[key].append(totals[key])
        parts["rest"].append(walls[-1] - sum(totals.values()))
    env.close()
    ms = {k: 1e3 * float(np.median(v)) for k, v in parts.items()}
    return {
        "reset_ms": 1e3 * float(np.median(walls)),
        "reset_p90_ms": 1e3 * float(np.percentile(walls, 90)),
        "reset_cpu_ms": 1e3 * float(np.median(cpus)),
        **{f"{k}_ms": v for k, v in ms.items()},
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=300)
    parser.add_argument("--scenario", default="TL1")
    parser.add_argument("--resets", type=int, default=30, help="timed resets (0: none)")
    args = parser.parse_args()
    if args.resets:
        r = bench_resets(args.resets)
        print(
            f"reset, new training corridor, 64x36, {args.resets} resets (medians, ms): "
            f"{r['reset_ms']:.1f} wall (p90 {r['reset_p90_ms']:.1f}), {r['reset_cpu_ms']:.1f} CPU"
            f" = generate {r['generate_ms']:.1f} + load {r['load_ms']:.1f}"
            f" + collider {r['collider_ms']:.1f} + rest {r['rest_ms']:.1f}"
        )
    if not args.steps:
        return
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
