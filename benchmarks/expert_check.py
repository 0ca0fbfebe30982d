"""The privileged expert (mavca.expert) on 10 held-out training-like corridors, noisy trials.

The same corridors as training's held-out evaluation (generator seeds from 10^6, never used
for training); one trial each (seed k), at each evaluation speed. Also how high above the
operator's line the expert flies on average (the policy learns its route).

    python benchmarks/expert_check.py [--temperature T] [--rollouts switch|brake|track] [--reach R]
    (defaults: the cpu profile's; no reach: the plan covers the whole corridor) [--empty]
    [--clearance-gain G] [--path-gain W] [--path-room R] [--room-from-obstacles] [--figure PATH]

Room: the distance from each flown point's grid cell to the nearest cell within MAV radius +
EXPERT_MARGIN of an obstacle (walls, floor and ceiling included), its median and 5th percentile
per flight, averaged over the corridors.

`--empty` flies the `empty` corridor instead (10 noisy trials at 2 m/s) and reports the height
after the first 20 s, as policy_check.py does for the policy (does the expert itself fly high
where nothing is in the way?), and its plan's cost-to-go just below, on and above the line.

`--figure PATH` draws, instead, the "switch" and "track" experts' flights (one noisy trial,
seed 0, 2 m/s, the given temperature) in the empty corridor and in the first held-out corridor,
seen from above and from the side, with the plan's path from the line's start.
"""

from __future__ import annotations

import argparse

import numpy as np

from mavca import paper, profiles
from mavca.envs import TeleopEnv
from mavca.expert import EXPERT_ROLLOUTS, Expert, Plan
from mavca.worlds import World, make_world

N_WORLDS, FIRST_SEED = 10, 10**6


def add_expert_arguments(parser: argparse.ArgumentParser) -> None:
    """The expert's options, defaulting to the cpu profile's (here and in privileged_grid.py);
    each is stored under its `Expert` keyword."""
    ws = profiles.load_profile("cpu").warm_start
    parser.add_argument("--temperature", type=float, default=ws.expert_temperature)
    parser.add_argument("--rollouts", choices=EXPERT_ROLLOUTS, default=ws.expert_rollouts)
    parser.add_argument(
        "--reach", type=float, default=ws.expert_reach, help="plan only this far ahead"
    )
    parser.add_argument(
        "--clearance-gain", type=float, default=ws.expert_clearance_gain, help="the plan's"
    )
    parser.add_argument("--path-gain", type=float, default=ws.expert_path_gain)
    parser.add_argument("--path-room", type=float, default=ws.expert_path_room)
    parser.add_argument(
        "--room-from-obstacles",
        dest="structure_clearance",
        action="store_false",
        default=ws.expert_structure_clearance,
        help="the floor, walls and ceiling do not count in the clearance penalty",
    )


def expert_arguments(args: argparse.Namespace) -> dict:
    """Expert(**these) from the options of `add_expert_arguments`: the keywords the profile's
    `WarmStartArgs.expert_settings` names."""
    keys = profiles.load_profile("cpu").warm_start.expert_settings()
    return {key: getattr(args, key) for key in keys}


def fly(
    world: World, v_d: float, seed: int, expert: Expert, settle: int = 0
) -> tuple[bool, float, np.ndarray]:
    """One noisy trial of `expert`: (success, mean height above the operator's line [m] after
    the first `settle` steps, the positions flown (T, 3))."""
    env = TeleopEnv(v_d=v_d, image_size=(9, 16), world=world)  # the expert ignores the image
    obs, info = env.reset(seed=seed)
    done, height, path = False, [], []
    expert.reset(world)
    while not done:
        obs, _, terminated, truncated, info = env.step(expert.act(obs, info))
        height.append(info["position"][2] - info["reference"][2])
        path.append(info["position"])
        done = terminated or truncated
    env.close()
    ok = not (info["collision"] or info["deviation_exceeded"])
    return ok, float(np.mean(height[settle:])), np.array(path)


def routes_figure(path: str, temperature: float) -> None:
    """The "switch" and "track" experts' flights and the plan's path, top and side views."""
    import matplotlib.pyplot as plt

    from mavca.figures import save
    from mavca.plotting import draw_world_side, draw_world_topdown

    worlds = [make_world("empty"), make_world("train", np.random.default_rng(FIRST_SEED))]
    names = ("empty corridor", f"held-out training corridor {FIRST_SEED}")
    fig, axes = plt.subplots(4, 1, figsize=(11, 10), height_ratios=[1.6, 1, 1.6, 1])
    for w, name, (top, side) in zip(worlds, names, (axes[:2], axes[2:]), strict=True):
        draw_world_topdown(w, top)
        draw_world_side(w, side)
        plan = Plan(w).path(np.zeros(3), 10_000)
        top.plot(plan[:, 0], plan[:, 1], "k:", lw=1.2, label="plan's path")
        side.plot(plan[:, 0], plan[:, 2], "k:", lw=1.2)
        for rollouts, color in (("switch", "tab:orange"), ("track", "tab:blue")):
            ok, height, p = fly(w, 2.0, 0, Expert(temperature, rollouts))
            label = f"{rollouts}: {'success' if ok else 'failed'}, {height:+.2f} m above the line"
            top.plot(p[:, 0], p[:, 1], color=color, lw=1.5, label=label)
            side.plot(p[:, 0], p[:, 2], color=color, lw=1.5)
        for ax in (top, side):
            ax.set_aspect("auto")
        side.set_ylim(-2.5, 4.0)
        top.legend(loc="upper right", fontsize=8)
        top.set_title(f"{name}, 2 m/s, T = {temperature:g}: top view", fontsize=10)
        side.set_title("side view (z from -2.5 to 4 m)", fontsize=10)
    fig.tight_layout()
    print(f"saved {save(fig, path)}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_expert_arguments(parser)
    parser.add_argument("--empty", action="store_true", help="the empty corridor at 2 m/s")
    parser.add_argument("--figure", default=None, help="draw switch and track flights here")
    args = parser.parse_args()
    expert = Expert(**expert_arguments(args))
    if args.figure:
        routes_figure(args.figure, args.temperature)
        return
    if args.empty:
        settle = int(20.0 * paper.F_S)
        runs = [fly(make_world("empty"), 2.0, k, expert, settle) for k in range(10)]
        print(
            f"expert in the empty corridor at 2.0 m/s: {sum(r[0] for r in runs)} / 10, "
            f"on average {np.mean([r[1] for r in runs]):+.2f} m above the line after 20 s"
        )
        plan = expert.plan(make_world("empty"))
        heights = (-0.5, 0.0, 0.5)
        cost = plan.cost_at(np.array([[50.0, 0.0, z] for z in heights]))
        print(
            "its plan's cost-to-go at x = 50 m on the line's column, z = -0.5 / 0 / +0.5 m:",
            end=" ",
        )
        print(" / ".join(f"{c:.1f}" for c in cost))
        return
    worlds = [make_world("train", np.random.default_rng(FIRST_SEED + k)) for k in range(N_WORLDS)]
    plans = [Plan(w) for w in worlds]
    for v_d in paper.EVAL_SPEEDS:
        runs = [fly(w, v_d, k, expert) for k, w in enumerate(worlds)]
        wins, height = sum(r[0] for r in runs), np.mean([r[1] for r in runs])
        room = [plan.clearance_at(r[2]) for plan, r in zip(plans, runs, strict=True)]
        print(
            f"expert (T = {args.temperature}, {args.rollouts}, reach {args.reach}, "
            f"clearance gain {args.clearance_gain}, "
            f"path gain {args.path_gain} where room >= {args.path_room} m, "
            f"room from {'all' if args.structure_clearance else 'obstacles'}) "
            f"at {v_d} m/s: "
            f"{wins} / {N_WORLDS} held-out corridors, "
            f"on average {height:.2f} m above the operator's line; room beyond radius + margin "
            f"{np.mean([np.median(c) for c in room]):.2f} m (median), "
            f"{np.mean([np.percentile(c, 5) for c in room]):.2f} m (5th percentile)",
            flush=True,
        )


if __name__ == "__main__":
    main()
