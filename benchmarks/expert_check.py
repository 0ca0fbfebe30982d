"""The privileged expert (mavca.expert) on 10 held-out training-like corridors, noisy trials.

The same corridors as training's held-out evaluation (generator seeds from 10^6, never used
for training); one trial each (seed k), at each evaluation speed. Also how high above the
operator's line the expert flies on average (the policy learns its route).

    python benchmarks/expert_check.py [--temperature T] [--rollouts switch|brake] [--reach R]
    (defaults: the cpu profile's; no reach: the plan covers the whole corridor)
"""

from __future__ import annotations

import argparse

import numpy as np

from mavca import paper, profiles
from mavca.envs import TeleopEnv
from mavca.expert import EXPERT_ROLLOUTS, Expert
from mavca.worlds import World, make_world

N_WORLDS, FIRST_SEED = 10, 10**6


def fly(
    world: World, v_d: float, seed: int, temperature: float, rollouts: str, reach: float | None
) -> tuple[bool, float]:
    """One noisy trial of the expert: (success, mean height above the operator's line [m])."""
    env = TeleopEnv(v_d=v_d, image_size=(9, 16), world=world)  # the expert ignores the image
    obs, info = env.reset(seed=seed)
    expert, done, height = Expert(temperature, rollouts, reach), False, []
    expert.reset(world)
    while not done:
        obs, _, terminated, truncated, info = env.step(expert.act(obs, info))
        height.append(info["position"][2] - info["reference"][2])
        done = terminated or truncated
    env.close()
    return not (info["collision"] or info["deviation_exceeded"]), float(np.mean(height))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ws = profiles.load_profile("cpu").warm_start
    parser.add_argument("--temperature", type=float, default=ws.expert_temperature)
    parser.add_argument("--rollouts", choices=EXPERT_ROLLOUTS, default=ws.expert_rollouts)
    parser.add_argument(
        "--reach", type=float, default=ws.expert_reach, help="plan only this far ahead"
    )
    args = parser.parse_args()
    t, rollouts = args.temperature, args.rollouts
    worlds = [make_world("train", np.random.default_rng(FIRST_SEED + k)) for k in range(N_WORLDS)]
    for v_d in paper.EVAL_SPEEDS:
        runs = [fly(w, v_d, k, t, rollouts, args.reach) for k, w in enumerate(worlds)]
        wins, height = sum(ok for ok, _ in runs), np.mean([h for _, h in runs])
        print(
            f"expert (T = {t}, {rollouts}, reach {args.reach}) at {v_d} m/s: "
            f"{wins} / {N_WORLDS} held-out corridors, "
            f"on average {height:.2f} m above the operator's line",
            flush=True,
        )


if __name__ == "__main__":
    main()
