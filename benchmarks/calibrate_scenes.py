"""Calibrate the scene generators against the paper's APF-CATF (the only method flown here).

APF-CATF follows the paper (gains unchanged) and reads ground-truth depth, so its success rate
measures the scenes, not a learner. This flies it on fresh layouts of one generator (generator
seeds from `CALIBRATION_SEEDS`, disjoint from Table I's, the hard suite's, the held-out
corridors' and training's) or on named scenarios, at the paper's three speeds, and prints the
SR per speed with the failures split by kind (`mavca.metrics.failure_kind`).

    python benchmarks/calibrate_scenes.py --kind TL --worlds 8 --trials 2
    python benchmarks/calibrate_scenes.py --scenarios TL1 TL2 --trials 10 --seed 10

The learnt policy is never flown while the scenes are tuned: that would tune the test to it.
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import time
from concurrent.futures import ProcessPoolExecutor

import pandas as pd

from mavca import metrics, paper
from mavca.worlds import catalog, materials, scenes
from mavca.worlds.scenarios import heldout_corridor, make_world

CALIBRATION_SEEDS = {"TL": 5001, "TU": 6001, "FP": 7001, "PG": 8001}  # first generator seed
KINDS = tuple(CALIBRATION_SEEDS)


def build(kind: str, seed: int, style: scenes.CorridorStyle = scenes.FURNISHED):
    """A fresh layout of the generator behind scenario group `kind` (corridors: of `style`)."""
    if kind == "TL":
        return scenes.corridor(
            seed, catalog.TRAIN_TYPES, materials.TRAIN_MATERIALS, f"TL-{seed}", style=style
        )
    if kind == "TU":
        return heldout_corridor(seed, f"TU-{seed}", style)
    if kind == "FP":
        return scenes.football_pitch(seed)
    return scenes.playground(seed)


def style_with(overrides: list[str]) -> scenes.CorridorStyle:
    """FURNISHED with fields replaced, each override "field=python-literal"."""
    changes = {}
    for text in overrides:
        key, _, value = text.partition("=")
        fields = tuple(scenes.CorridorStyle.__dataclass_fields__)
        if key not in fields:
            raise ValueError(f"unknown style field {key!r}; valid: {fields}")
        changes[key] = ast.literal_eval(value)
    return dataclasses.replace(scenes.FURNISHED, **changes)


def fly(job: tuple) -> dict:
    """One noisy APF-CATF trial: (kind or "scenario", name, world seed, v_d, trial, style)."""
    import gymnasium as gym

    import mavca  # noqa: F401  (registers the env)
    from mavca.baseline import APFCATF
    from mavca.evaluation import fly_trial

    source, name, world_seed, v_d, trial_seed, style = job
    world = make_world(name) if source == "scenario" else build(source, world_seed, style)
    env = gym.make("mavca/Teleop-v0", world=world, v_d=v_d, with_depth=True, eval_noise=True)
    try:
        fields, _ = fly_trial(env, APFCATF(), trial_seed)
    finally:
        env.close()
    row = dict(world=name, v_d=v_d, seed=trial_seed, **fields)
    row["kind"] = metrics.failure_kind(row)
    return row


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--kind", choices=KINDS, help="fresh layouts of this generator")
    parser.add_argument("--scenarios", nargs="+", help="named scenarios instead")
    parser.add_argument("--worlds", type=int, default=8)
    parser.add_argument("--trials", type=int, default=2, help="noisy trials per world and speed")
    parser.add_argument("--seed", type=int, default=0, help="first trial seed")
    parser.add_argument("--speeds", type=float, nargs="+", default=list(paper.EVAL_SPEEDS))
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--csv", help="write the rows here")
    parser.add_argument("--style", nargs="*", default=[], help="FURNISHED overrides: field=value")
    parser.add_argument(
        "--set", nargs="*", default=[], help="scenes constants to override: NAME=value (FP_*, PG_*)"
    )
    args = parser.parse_args()
    if (args.kind is None) == (args.scenarios is None):
        parser.error("give exactly one of --kind and --scenarios")
    if args.kind is not None:
        first = CALIBRATION_SEEDS[args.kind]
        worlds = [(args.kind, f"{args.kind}-{first + k}", first + k) for k in range(args.worlds)]
    else:
        worlds = [("scenario", name, 0) for name in args.scenarios]
    style = style_with(args.style)
    for text in args.set:  # forked workers inherit the module's new values
        key, _, value = text.partition("=")
        if not hasattr(scenes, key):
            raise ValueError(f"mavca.worlds.scenes has no constant {key!r}")
        setattr(scenes, key, ast.literal_eval(value))
        print(f"scenes.{key} = {getattr(scenes, key)!r}")
    print(style)
    jobs = [
        (src, name, ws, v, args.seed + t, style)
        for src, name, ws in worlds
        for v in args.speeds
        for t in range(args.trials)
    ]
    t0 = time.perf_counter()
    with ProcessPoolExecutor(args.workers) as pool:
        rows = list(pool.map(fly, jobs))
    df = pd.DataFrame(rows)
    if args.csv:
        df.to_csv(args.csv, index=False)
    per_world = df.pivot_table(index="world", columns="v_d", values="success", aggfunc="mean")
    print(per_world.round(2).to_string())
    kinds = df.groupby("v_d")["kind"].value_counts().unstack(fill_value=0)
    summary = df.groupby("v_d")["success"].mean().rename("SR").to_frame().join(kinds)
    print(summary.to_string())
    print(f"mean SR {df.success.mean():.2f}, {len(df)} trials in {time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    main()
