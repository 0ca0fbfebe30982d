"""What each method hit in Table I's trials, read back from the stored trajectories.

For every trial of the committed evaluation (`data/results/<profile>`) that ended in a
collision: the object hit (label of the primitive nearest to the stored contact point) and the
MAV's offset from the operator's line at contact, summarised per method and scenario. A
diagnosis of the test scenarios, never used to choose a policy or a setting.

    python benchmarks/table_hits.py [--profile cpu] [--speeds 2.0] [--expert]
    python benchmarks/table_hits.py --figure figures/cpu/tu_hits.png [--scenario TU2]

`--expert` also flies the privileged expert (the profile's warm-start settings; it sees the
world, the policy does not) on each scenario, three noisy trials at each speed: does a pilot
that knows the layout get through? `--figure PATH` draws, instead, both methods' ten trials
of one scenario at the first speed (Fig. 5's views) with one flight of that expert on top.
"""

from __future__ import annotations

import argparse
from collections import Counter, defaultdict

import numpy as np
from expert_check import fly  # benchmarks/expert_check.py, beside this script
from failure_check import nearest_label

from mavca import profiles
from mavca.evaluation import load_results, load_trajectory, trajectory_path
from mavca.worlds import SCENARIOS, make_world


def hits(profile: str, speeds: list[float]) -> dict[tuple[str, str, float], list[dict]]:
    """Per (method, scenario, v_d): one dict per collision (object, x, offset y and z)."""
    out_dir = f"data/results/{profile}"
    results = load_results(out_dir)
    worlds = {s: make_world(s) for s in SCENARIOS}
    found: dict[tuple[str, str, float], list[dict]] = defaultdict(list)
    for row in results.itertuples():
        if row.v_d not in speeds or not row.collision:
            continue
        traj = load_trajectory(
            trajectory_path(out_dir, row.method, row.scenario, row.v_d, row.seed)
        )
        offset = traj["p"][-1] - traj["p_r"][-1]
        found[(row.method, row.scenario, row.v_d)].append(
            {
                "object": nearest_label(worlds[row.scenario], traj["collision_point"]),
                "x": float(traj["collision_point"][0]),
                "offset_y": float(offset[1]),
                "offset_z": float(offset[2]),
            }
        )
    return found


def hits_figure(path: str, profile: str, scenario: str, v_d: float) -> None:
    """Both methods' trials of `scenario` at `v_d`, and the expert's flight of trial seed 0."""
    from mavca.figures import save, trajectories

    fig = trajectories(f"data/results/{profile}", scenario, v_d, seeds=range(10))
    expert = profiles.load_profile(profile).warm_start.expert()
    ok, _, p = fly(make_world(scenario), v_d, 0, expert)
    top, side = fig.axes
    label = f"privileged expert ({'success' if ok else 'failed'})"
    top.plot(p[:, 0], p[:, 1], "k:", lw=1.8, label=label)
    side.plot(p[:, 0], p[:, 2], "k:", lw=1.8)
    top.legend(loc="upper right", fontsize=8)
    print(f"saved {save(fig, path)}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--profile", default="cpu", choices=profiles.PROFILE_NAMES)
    parser.add_argument("--speeds", type=float, nargs="+", default=[2.0])
    parser.add_argument("--expert", action="store_true", help="also fly the privileged expert")
    parser.add_argument("--figure", default=None, help="draw one scenario's trials here")
    parser.add_argument("--scenario", default="TU2", choices=SCENARIOS)
    args = parser.parse_args()
    if args.figure:
        hits_figure(args.figure, args.profile, args.scenario, args.speeds[0])
        return
    for key, rows in sorted(hits(args.profile, args.speeds).items()):
        method, scenario, v_d = key
        objects = Counter(r["object"] for r in rows).most_common()
        print(
            f"{method} {scenario} {v_d} m/s: {len(rows)} collisions, "
            f"{', '.join(f'{o} {c}' for o, c in objects)}; at x "
            f"{', '.join(f'{x:.0f}' for x in sorted({round(r['x']) for r in rows}))} m; "
            f"offset at contact y {np.mean([r['offset_y'] for r in rows]):+.2f}, "
            f"z {np.mean([r['offset_z'] for r in rows]):+.2f} m (means)"
        )
    if args.expert:
        expert = profiles.load_profile(args.profile).warm_start.expert()
        for scenario in SCENARIOS:
            for v_d in args.speeds:
                wins = sum(fly(make_world(scenario), v_d, k, expert)[0] for k in range(3))
                print(f"expert {scenario} {v_d} m/s: {wins} / 3", flush=True)


if __name__ == "__main__":
    main()
