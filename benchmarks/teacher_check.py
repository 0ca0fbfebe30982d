"""How well does the teacher fly? The privileged expert on the held-out scenes.

A student can be no better than its teacher. This flies `mavca.expert.Expert` with the cpu
profile's settings (`warm_start.expert_*`) on the held-out scenes of `held_out_check.py` (same
groups, scenes and trial seeds k), one noisy trial each, on `mavca/TeleopGrid-v0` (the expert
needs no rendered frame), on `--workers` processes. Beside the SR it prints the successful
trials' mean height above the line (e_z), as `held_out_check.py` does for a student: the expert
climbs where the scene is cluttered, and a student that imitates it inherits that height.

    python benchmarks/teacher_check.py [--worlds 30] [--first 0] [--group train]
        [--speeds 2.0 3.0 3.5] [--clearance-gain G]

`--clearance-gain` flies the expert with another `expert_clearance_gain` than the profile's
(how much room it keeps), the rest of its settings unchanged.
"""

from __future__ import annotations

import argparse
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np
from held_out_check import (  # benchmarks/held_out_check.py, beside this
    add_scene_arguments,
    held_out_world,
    scene_range,
    success_height,
)

from mavca import metrics
from mavca.gridenv import TeleopGridEnv
from mavca.profiles import Profile, load_profile, with_changes


def teacher_profile(gain: float | None) -> Profile:
    """The cpu profile, with `warm_start.expert_clearance_gain` set to `gain` unless None
    (checked as the profile checks it: a ValueError for a negative gain)."""
    if gain is None:
        return load_profile("cpu")
    return with_changes("cpu", warm_start={"expert_clearance_gain": gain})


def trial(args: tuple[str, int, float, float | None]) -> tuple[bool, float, float, float]:
    """(success, x reached, seconds per step, mean height above the line after each step) of
    the expert on scene k of a group (with clearance gain `gain`, None: the profile's)."""
    group, k, v_d, gain = args
    expert = teacher_profile(gain).warm_start.expert()
    env = TeleopGridEnv(world=held_out_world(group, k), v_d=v_d)
    obs, info = env.reset(seed=k)
    expert.reset(info["world"])
    t0, steps, done, heights = time.perf_counter(), 0, False, []
    while not done:
        obs, _, terminated, truncated, info = env.step(expert.act(obs, info))
        steps, done = steps + 1, terminated or truncated
        heights.append(float(obs["state"][2]))  # e_z of e_p = p - p_r
    env.close()
    seconds = (time.perf_counter() - t0) / steps
    return bool(metrics.success(info)), float(env.state.p[0]), seconds, float(np.mean(heights))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_scene_arguments(parser)
    parser.add_argument("--clearance-gain", type=float, default=None, help="default: the profile's")
    args = parser.parse_args()
    scenes = scene_range(parser, args)
    teacher_profile(args.clearance_gain)  # a bad gain fails here, not in every worker
    name = "" if args.clearance_gain is None else f" (clearance gain {args.clearance_gain:g})"
    with ProcessPoolExecutor(args.workers) as pool:
        for v_d in args.speeds:
            t0 = time.time()
            jobs = [(args.group, k, v_d, args.clearance_gain) for k in scenes]
            runs = list(pool.map(trial, jobs))
            ok = np.array([r[0] for r in runs])
            climb = success_height(ok, np.array([r[3] for r in runs]))
            print(
                f"expert{name}, {args.group} {v_d} m/s: SR {ok.mean():.2f} ({ok.sum()}/{len(ok)}), "
                f"mean x reached {np.mean([r[1] for r in runs]):.0f} m, "
                f"successes' mean e_z {climb}, "
                f"{1000 * np.mean([r[2] for r in runs]):.1f} ms a step, "
                f"{time.time() - t0:.0f} s, scenes {scenes.start}-{scenes.stop - 1}",
                flush=True,
            )


if __name__ == "__main__":
    main()
