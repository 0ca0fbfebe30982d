"""What a policy hits on held-out corridors, and whether it could have seen it.

For each collision of the policy on the held-out corridors of `held_out_check.py` (generator
seeds from 10^6 + 10, never used for training, never TL/TU/FP/PG), one noisy trial each: the
object hit (label of the primitive nearest to the contact point), the bearing of the contact
point from the MAV's last position before it (azimuth in the x-y plane, elevation in the x-z
plane, world frame: the camera's yaw is fixed along x; its roll and pitch tilts are ignored),
whether that bearing lies inside the camera's field of view (90 deg horizontal, the image's
vertical one), and the MAV's offset from the operator's line at contact. Collisions inside the
field of view are obstacles the camera showed and the policy still flew into; outside it,
obstacles it had passed or that it could not see (a memory or field-of-view problem).

    python benchmarks/failure_check.py POLICY.zip [--worlds 60] [--speeds 2.0 3.0 3.5]
    python benchmarks/failure_check.py POLICY.zip --replay 7 23 27 [--speeds 2.0]

--replay flies those corridors again and prints, for the last `--last` steps of each, the
position, the policy's action and the privileged expert's label for the same state (the
expert at the cpu profile's temperature and rollouts; it only labels, the policy flies).
"""

from __future__ import annotations

import argparse
import json
from collections import Counter
from concurrent.futures import ProcessPoolExecutor

import numpy as np
from held_out_check import FIRST_SEED  # benchmarks/held_out_check.py, beside this script

from mavca import paper
from mavca.camera import vertical_fov_deg
from mavca.envs import TeleopEnv
from mavca.evaluation import fly_trial, load_policy, policy_image_size
from mavca.worlds import make_world

_MODELS: dict = {}


def nearest_label(world, point: np.ndarray) -> str:  # noqa: ANN001
    """Label (or kind) of the primitive of `world` nearest to `point`."""
    d = [float(p.distance(point[None])[0]) for p in world.primitives]
    p = world.primitives[int(np.argmin(d))]
    return p.label or p.kind


def trial(args: tuple[str, int, float]) -> dict | None:
    """One noisy trial on held-out corridor k; the collision's description, or None."""
    import torch as th

    th.set_num_threads(1)
    path, k, v_d = args
    if path not in _MODELS:
        _MODELS[path] = load_policy(path)
    model = _MODELS[path]
    size = policy_image_size(model)
    world = make_world("train", rng=np.random.default_rng(FIRST_SEED + k))
    env = TeleopEnv(v_d=v_d, image_size=size, world=world)
    fields, traj = fly_trial(env, model, k)
    env.close()
    if not fields["collision"]:
        return None
    hit, before = traj["collision_point"], traj["p"][-2]
    d = hit - before
    azimuth = float(np.degrees(np.arctan2(d[1], d[0])))
    elevation = float(np.degrees(np.arctan2(d[2], d[0])))
    half_v = vertical_fov_deg(size, paper.FOV_DEG) / 2
    offset = traj["p"][-1] - traj["p_r"][-1]
    return {
        "world": k,
        "v_d": v_d,
        "x": float(before[0]),
        "object": nearest_label(world, hit),
        "azimuth_deg": azimuth,
        "elevation_deg": elevation,
        "in_view": bool(abs(azimuth) <= paper.FOV_DEG / 2 and abs(elevation) <= half_v),
        "offset_y": float(offset[1]),
        "offset_z": float(offset[2]),
    }


def replay(path: str, k: int, v_d: float, last: int) -> list[str]:
    """Lines describing the last `last` steps of trial k: position, policy action, expert label."""
    from mavca.profiles import load_profile

    model = load_policy(path)
    world = make_world("train", rng=np.random.default_rng(FIRST_SEED + k))
    env = TeleopEnv(v_d=v_d, image_size=policy_image_size(model), world=world)
    obs, info = env.reset(seed=k)
    expert = load_profile("cpu").warm_start.expert()
    expert.reset(info["world"])
    rows, done = [], False
    while not done:
        action, _ = model.predict(obs, deterministic=True)
        label = expert.act(obs, info)
        rows.append(
            f"  p {np.round(info['position'], 2)}  policy {np.round(action, 2)}  "
            f"expert {np.round(label, 2)}"
        )
        obs, _, terminated, truncated, info = env.step(action)
        done = terminated or truncated
    env.close()
    end = "collision" if info["collision"] else "no collision"
    return [f"world {k} at {v_d} m/s: {len(rows)} steps, {end}", *rows[-last:]]


def summarize(rows: list[dict], n: int) -> str:
    """One paragraph per speed: collisions, share in view, objects hit, mean offset."""
    if not rows:
        return f"no collision in {n} trials"
    objects = Counter(r["object"] for r in rows).most_common()
    in_view = sum(r["in_view"] for r in rows)
    return (
        f"{len(rows)} collisions in {n} trials; {in_view} in the camera's field of view; "
        f"objects: {', '.join(f'{o} {c}' for o, c in objects)}; "
        f"offset from the line at contact: y {np.mean([r['offset_y'] for r in rows]):+.2f} m, "
        f"z {np.mean([r['offset_z'] for r in rows]):+.2f} m (means)"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("policy")
    parser.add_argument("--worlds", type=int, default=60)
    parser.add_argument("--speeds", type=float, nargs="+", default=list(paper.EVAL_SPEEDS))
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--json", default=None, help="also write every collision to this file")
    parser.add_argument("--replay", type=int, nargs="+", default=None, help="corridors to replay")
    parser.add_argument("--last", type=int, default=14, help="replay: steps shown before the end")
    args = parser.parse_args()
    if args.replay:
        for v_d in args.speeds:
            for k in args.replay:
                print("\n".join(replay(args.policy, k, v_d, args.last)), flush=True)
        return
    out: dict = {}
    with ProcessPoolExecutor(args.workers) as pool:
        for v_d in args.speeds:
            jobs = [(args.policy, k, v_d) for k in range(args.worlds)]
            rows = [r for r in pool.map(trial, jobs) if r is not None]
            out[str(v_d)] = rows
            print(f"{v_d} m/s: {summarize(rows, args.worlds)}", flush=True)
    if args.json:
        with open(args.json, "w") as f:
            json.dump(out, f, indent=1)


if __name__ == "__main__":
    main()
