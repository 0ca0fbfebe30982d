"""What a user checks first: does the policy fly the operator's line, and does it see?

- `empty` corridor at 2 m/s, 10 noisy trials (seeds 0-9): mean ||e_p|| after the first 20 s,
  and its parts: mean |e_y| (to the side) and mean e_z (above the line when positive). With
  `--true-grid`, also the policy's actor on the exact proximity grid (`mavca/TeleopGrid-v0`,
  same trial seeds; `mavca.heldout.fly_true_grid`): what of the error is the control's own,
  and what the encoder's grid adds.
- The probe corridors (`mavca.worlds.probes`, not from the generator): SR of the policy and
  of APF-CATF over noisy trials, at each requested speed.

    python benchmarks/policy_check.py --policy data/models/cpu/policy.zip [--trials 10]
        [--speeds 2.0] [--methods sac apf] [--probes [NAME ...]] [--skip-empty | --skip-probes]
        [--true-grid]

`--probes` alone, or left out, flies every probe; `--probes slalom forest` only those.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from mavca import paper
from mavca.atomic import write_atomic
from mavca.baseline import APFCATF
from mavca.envs import TeleopEnv
from mavca.evaluation import fly_trial, load_policy, policy_image_size
from mavca.heldout import fly_true_grid
from mavca.worlds import make_world
from mavca.worlds.probes import PROBES, probe_world

SETTLE_S = 20.0  # e_p is averaged after this time (the start offset has been recovered) [s]


def fly(world, method: str, model, v_d: float, seed: int) -> dict:  # noqa: ANN001
    """One noisy trial (`evaluation.fly_trial`); success and the e_p trace."""
    size = policy_image_size(model) if method == "sac" else paper.IMAGE_SIZE
    env = TeleopEnv(v_d=v_d, image_size=size, with_depth=method == "apf", world=world)
    fields, traj = fly_trial(env, model if method == "sac" else APFCATF(), seed)
    env.close()
    error = (traj["p"] - traj["p_r"])[1:]  # after each step
    ok = not (fields["collision"] or fields["deviation_exceeded"])
    return {
        "success": ok,
        "e_p": np.linalg.norm(error, axis=1).tolist(),
        "e_y": error[:, 1].tolist(),
        "e_z": error[:, 2].tolist(),
        "x": fields["x_final"],
    }


def tracking(errors: list[np.ndarray], settle: int, label: str, t0: float) -> dict[str, float]:
    """Print and return the tracking summary of trials given as (steps, 3) arrays of
    (||e_p||, e_y, e_z) after each step: their means after the first `settle` steps."""
    after = [float(np.mean(e[settle:, 0])) for e in errors]
    side = float(np.mean([np.mean(np.abs(e[settle:, 1])) for e in errors]))
    up = float(np.mean([np.mean(e[settle:, 2]) for e in errors]))
    print(
        f"{label} 2.0 m/s: mean |e_p| after 20 s = {np.mean(after):.2f} m "
        f"(per trial {np.round(after, 2).tolist()}; mean |e_y| {side:.2f} m, "
        f"mean e_z {up:+.2f} m), {time.time() - t0:.0f} s"
    )
    return {
        "mean_e_p_after_20s": float(np.mean(after)),
        "mean_abs_e_y_after_20s": side,
        "mean_e_z_after_20s": up,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--policy", default="data/models/cpu/policy.zip")
    parser.add_argument("--trials", type=int, default=10)
    parser.add_argument("--speeds", type=float, nargs="+", default=list(paper.EVAL_SPEEDS))
    parser.add_argument("--methods", nargs="+", default=["sac", "apf"])
    parser.add_argument("--probes", nargs="*", choices=PROBES, default=list(PROBES))
    parser.add_argument("--skip-empty", action="store_true")
    parser.add_argument("--skip-probes", action="store_true")
    parser.add_argument(
        "--true-grid", action="store_true", help="also the empty corridor on the exact grid"
    )
    parser.add_argument("--json", default=None, help="also write the numbers to this file")
    args = parser.parse_args()
    probes = [] if args.skip_probes else (args.probes or list(PROBES))
    model = load_policy(args.policy)
    out: dict = {}
    t0 = time.time()
    if not args.skip_empty:
        settle = int(SETTLE_S * paper.F_S)
        runs = [fly(make_world("empty"), "sac", model, 2.0, s) for s in range(args.trials)]
        out["empty_2.0"] = tracking([np.column_stack(
            [r["e_p"], r["e_y"], r["e_z"]]) for r in runs], settle, "empty", t0)  # fmt: skip
        out["empty_2.0"]["sr"] = float(np.mean([r["success"] for r in runs]))
        if args.true_grid:
            grid = fly_true_grid(model, [make_world("empty")] * args.trials, 2.0, errors=True)
            errors = [np.column_stack([np.linalg.norm(e, axis=1), e[:, 1], e[:, 2]])
                      for e in grid["e_p"]]  # fmt: skip
            out["empty_2.0_true_grid"] = tracking(errors, settle, "empty, true grid", t0)
            out["empty_2.0_true_grid"]["sr"] = grid["success_rate"]
    for name in probes:
        world = probe_world(name)
        for method in args.methods:
            for v in args.speeds:
                runs = [fly(world, method, model, v, s) for s in range(args.trials)]
                sr = float(np.mean([r["success"] for r in runs]))
                out[f"{name}_{method}_{v}"] = sr
                xs = [round(r["x"]) for r in runs]
                print(
                    f"{name:10s} {method} {v} m/s: SR {sr:.1f}  x reached {xs}  "
                    f"{time.time() - t0:.0f} s",
                    flush=True,
                )
    if args.json:
        write_atomic(args.json, json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
