"""Does a depth encoder's proximity grid transfer? Encoders against the true grid, by scene group.

Frames are flown as the encoder's training frames are (`mavca.pretrain.perturbed_flight`:
APF-CATF or tracking with AR(1) jerk noise, the cpu profile's settings) in fresh scenes of five
groups, drawn the way the env draws them (no randomization), every `--stride`-th step kept:

- train-like: training corridors, `make_world("train", rng=default_rng(seed))`
- TU-like: held-out corridors, `scenarios.heldout_corridor(seed, ...)` (never TU1-TU4's seeds)
- HB-like: barrier corridors (`scenes.BARRIERS`), the TL catalog for even k, the TU one for odd
- FP-like, PG-like: `scenes.football_pitch(seed)`, `scenes.playground(seed)`

Scene seeds start at 5·10^6 (one block of 10^5 per group), apart from every training, checkpoint
and check seed. Per group and encoder: R^2 of the proximity grid against the group's per-cell
mean (as `fit_depth_encoder`'s val_r2), MAE on near cells (true proximity >= 0.5, depth <= 10 m)
and the false-far rate (near cells whose predicted depth is >= 1.5 x the true one).

    python benchmarks/encoder_transfer.py shipped=data/models/cpu/policy.zip \\
        dr=data/models/cpu/encoder_dr.pt --out data/models/cpu/encoder_transfer.csv

An encoder is a policy zip (its actor's frozen encoder) or an encoder file (.pt).
"""

from __future__ import annotations

import argparse
import csv
import io
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch as th

from mavca import perception
from mavca.atomic import savez_atomic, write_atomic
from mavca.baseline import APFCATF
from mavca.envs import TeleopEnv
from mavca.policy import load_encoder
from mavca.pretrain import depth_targets, perturbed_flight
from mavca.profiles import load_profile
from mavca.worlds import scenes
from mavca.worlds.primitives import World
from mavca.worlds.scenarios import heldout_corridor

FIRST_SEED = 5 * 10**6


def _barrier_corridor(seed: int, k: int) -> World:
    if k % 2 == 0:
        return perception.group_scene("HB", seed, "HB-like")
    return heldout_corridor(seed, "HB-like", style=scenes.BARRIERS)


GROUPS: dict[str, Callable[[int, int], World]] = {
    "train-like": lambda seed, k: perception.group_scene("train", seed),
    "TU-like": lambda seed, k: perception.group_scene("TU", seed, "TU-like"),
    "HB-like": _barrier_corridor,
    "FP-like": lambda seed, k: perception.group_scene("FP", seed),
    "PG-like": lambda seed, k: perception.group_scene("PG", seed),
}


def group_frames(
    group: str, n_worlds: int, per_world: int, stride: int
) -> tuple[np.ndarray, np.ndarray]:
    """(images, proximity targets) of `per_world` frames in each of n_worlds scenes."""
    profile = load_profile("cpu")
    pre = profile.pretrain
    offset = FIRST_SEED + list(GROUPS).index(group) * 10**5
    images, targets = [], []
    apf = APFCATF()
    for k in range(n_worlds):
        world = GROUPS[group](offset + k, k)
        env = TeleopEnv(**profile.env.gym_kwargs(with_depth=True, world=world))
        rng = np.random.default_rng(offset + k)
        kept = 0
        while kept < per_world:
            for step, (obs, _) in enumerate(perturbed_flight(env, rng, pre, apf)):
                if step % stride == 0:
                    images.append(obs["image"])
                    targets.append(depth_targets(obs["depth"][None], pre.grid, pre.depth_max)[0])
                    kept += 1
                    if kept == per_world:
                        break
        env.close()
    return np.stack(images), np.stack(targets)


def transfer_metrics(pred: np.ndarray, true: np.ndarray) -> dict[str, float]:
    """R^2 against the per-cell mean, near-cell MAE and false-far rate (`mavca.perception`'s
    definitions, see the docstring), the share of near cells, and the false-far rate split at
    the horizon: rows from the middle one up ("above": obstacles, walls, ceiling) and the rows
    under it ("below": mostly floor or ground wherever that is near, outdoors above all)."""
    near = perception.near_cells(true)
    above = np.zeros_like(near)
    above[:, : true.shape[1] // 2 + 1] = True
    return {
        "r2": perception.proximity_r2(pred, true),
        "near_mae": perception.masked_mae(pred, true, near),
        "false_far": perception.false_far_rate(pred, true, near),
        "near_share": float(near.mean()),
        "false_far_above": perception.false_far_rate(pred, true, near & above),
        "false_far_below": perception.false_far_rate(pred, true, near & ~above),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("encoders", nargs="+", help="NAME=PATH (policy zip or encoder .pt)")
    parser.add_argument("--worlds", type=int, default=10, help="scenes per group")
    parser.add_argument("--frames", type=int, default=100, help="frames per scene")
    parser.add_argument("--stride", type=int, default=3, help="keep every n-th step")
    parser.add_argument("--cache", default="/tmp/encoder_transfer_frames.npz")
    parser.add_argument("--out", help="CSV of the table (written atomically)")
    a = parser.parse_args()
    th.set_num_threads(1)
    cache = Path(a.cache)
    if cache.is_file():
        data = dict(np.load(cache))
    else:
        t0, data = time.time(), {}
        for g in GROUPS:
            data[f"{g}/images"], data[f"{g}/targets"] = group_frames(
                g, a.worlds, a.frames, a.stride
            )
            print(f"{g}: {len(data[f'{g}/images'])} frames, {time.time() - t0:.0f} s", flush=True)
        savez_atomic(cache, **data)
    rows = []
    for spec in a.encoders:
        name, path = spec.split("=", 1)
        encoder = load_encoder(path)
        for g in GROUPS:
            images, true = data[f"{g}/images"], data[f"{g}/targets"]
            m = transfer_metrics(perception.predict_grids(encoder, images), true)
            rows.append({"encoder": name, "group": g, "frames": len(images), **m})
    header = "| encoder | group | frames | R^2 | near MAE | false-far | above / below | near |"
    print(header + "\n|---|---|---|---|---|---|---|---|")
    for r in rows:
        cells = (r["encoder"], r["group"], r["frames"], f"{r['r2']:.3f}", f"{r['near_mae']:.3f}",
                 f"{100 * r['false_far']:.1f} %",
                 f"{100 * r['false_far_above']:.1f} / {100 * r['false_far_below']:.1f} %",
                 f"{r['near_share']:.2f}")  # fmt: skip
        print("| " + " | ".join(str(c) for c in cells) + " |")
    if a.out:
        buf = io.StringIO()
        writer = csv.DictWriter(buf, fieldnames=list(rows[0]), lineterminator="\n")
        writer.writeheader()
        writer.writerows({k: round(v, 4) if isinstance(v, float) else v for k, v in r.items()}
                         for r in rows)  # fmt: skip
        write_atomic(a.out, buf.getvalue())


if __name__ == "__main__":
    main()
