"""What a policy hits on held-out scenes, and at what distance its encoder lost it.

Perception or control? For every collision of a policy flown through its encoder (the noisy
trials of `held_out_check.py`: scene k, trial seed k), this names the primitive hit (the one
nearest the collision point) and follows it back over the last `--frames` frames. In each frame
the hit object's cells are those of the 9x16 grid where it is the nearest surface (ray cast of
that primitive alone, `mavca.raycast`, equal to the rendered depth's cell minimum within
`TOLERANCE`). There the true depth of the object and the encoder's predicted depth are compared:
a frame is "lost" when the prediction is at least 1.5x the truth (the perception benchmark's
false-far). A policy that crashes into what its encoder saw is a control failure; one that
crashes into what it lost is a perception failure.

    python benchmarks/crash_view.py POLICY [--speeds 3.0] [--worlds 60] [--group train]
        [--figure F.png] [--json J.json]

Prints each collision and a summary by object and by distance band; the figure plots each
collision's predicted against true object depth.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
from held_out_check import add_scene_arguments, held_out_world, scene_range

from mavca import paper
from mavca.atomic import write_atomic
from mavca.envs import TeleopEnv
from mavca.evaluation import load_policy, policy_image_size
from mavca.perception import DEPTH_MAX, FALSE_FAR_RATIO, predict_grids
from mavca.policy import policy_encoder
from mavca.pretrain import depth_targets
from mavca.raycast import Camera, Scene, cast_cells
from mavca.worlds import Primitive, World

TOLERANCE = 0.05  # [m] the object is a cell's nearest surface where its depth is this close
BANDS = ((0.0, 1.5), (1.5, 3.0), (3.0, 6.0), (6.0, DEPTH_MAX))  # [m] true object depth


def hit_primitive(world: World, point: np.ndarray) -> Primitive:
    """The primitive of the world nearest a collision point (signed: the deepest if inside)."""
    return min(world.primitives, key=lambda prim: float(prim.distance(point, signed=True)[0]))


def lost(true: np.ndarray | float, pred: np.ndarray | float) -> np.ndarray | bool:
    """Whether the encoder puts the object at FALSE_FAR_RATIO x its true depth [m] or more."""
    return pred >= FALSE_FAR_RATIO * true


def fly(model, world: World, v_d: float, seed: int) -> dict:  # noqa: ANN001 (an SB3 model)
    """One noisy trial through the policy's encoder, keeping every frame's image, true grid
    and camera pose (the state before the step)."""
    env = TeleopEnv(v_d=v_d, image_size=policy_image_size(model), with_depth=True, world=world)
    obs, info = env.reset(seed=seed)
    images, depths, eyes, rotations = [], [], [], []
    done = False
    while not done:
        images.append(obs["image"])
        depths.append(obs["depth"])
        eyes.append(env.state.p.copy())
        rotations.append(env.state.R.copy())
        action, _ = model.predict(
            {"image": obs["image"], "state": obs["state"]}, deterministic=True
        )
        obs, _, terminated, truncated, info = env.step(action)
        done = terminated or truncated
    body_fixed = env.body_fixed_camera
    env.close()
    return {
        "collision": bool(info["collision"]),
        "point": info["collision_point"],
        "images": np.stack(images),
        "depth": np.stack(depths),
        "eyes": np.stack(eyes),
        "rotations": np.stack(rotations),
        "body_fixed": body_fixed,
    }


def object_track(run: dict, prim: Primitive, encoder, frames: int) -> dict[str, list[float]]:  # noqa: ANN001
    """The hit object's true and predicted depth [m] in the last `frames` frames: the minimum
    over its cells (NaN where it is nobody's nearest surface), and the share of its cells lost."""
    grid, last = encoder.grid, slice(-frames, None)
    true = DEPTH_MAX * (1.0 - depth_targets(run["depth"][last], grid, DEPTH_MAX))
    pred = DEPTH_MAX * (1.0 - predict_grids(encoder, run["images"][last]))
    scene = Scene.from_world(World("hit", (prim,), ((0, 0, 0), (1, 1, 1)), 1.0))
    alone = cast_cells(
        scene, Camera.make(encoder.image_hw), run["eyes"][last], run["rotations"][last], grid,
        DEPTH_MAX, paper.CAMERA_NEAR, run["body_fixed"],
    )  # fmt: skip
    track: dict[str, list[float]] = {"true": [], "pred": [], "lost_share": []}
    for t, p, a in zip(true, pred, alone, strict=True):
        cells = (a < DEPTH_MAX) & (a <= t + TOLERANCE)
        if not cells.any():
            track["true"].append(float("nan"))
            track["pred"].append(float("nan"))
            track["lost_share"].append(float("nan"))
            continue
        track["true"].append(float(t[cells].min()))
        track["pred"].append(float(p[cells].min()))
        track["lost_share"].append(float(np.mean(lost(t[cells], p[cells]))))
    return track


def band_summary(collisions: list[dict]) -> list[dict]:
    """Per band of true object depth: frames with the object in view, and the share lost."""
    rows = []
    for lo, hi in BANDS:
        n = n_lost = 0
        for c in collisions:
            for t, p in zip(c["true"], c["pred"], strict=True):
                if lo <= t < hi:
                    n += 1
                    n_lost += lost(t, p)
        rows.append({"band_m": [lo, hi], "frames": n, "lost": n_lost / n if n else float("nan")})
    return rows


def label_summary(collisions: list[dict]) -> dict[str, dict]:
    """Per object label hit: collisions, frames with the object in view, and the share lost."""
    out: dict[str, dict] = {}
    for c in collisions:
        row = out.setdefault(c["label"], {"collisions": 0, "frames": 0, "lost": 0})
        row["collisions"] += 1
        for t, p in zip(c["true"], c["pred"], strict=True):
            if not np.isnan(t):
                row["frames"] += 1
                row["lost"] += lost(t, p)
    for row in out.values():
        row["lost"] = row["lost"] / row["frames"] if row["frames"] else float("nan")
    return dict(sorted(out.items(), key=lambda item: -item[1]["collisions"]))


def plot(collisions: list[dict], path: str | Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5.5, 5))
    labels = list(label_summary(collisions))
    colours = {label: plt.cm.tab10(k % 10) for k, label in enumerate(labels)}
    for c in collisions:
        ax.plot(c["true"], c["pred"], "-o", ms=2.5, lw=0.8, alpha=0.7, color=colours[c["label"]])
    for label in labels:
        ax.plot([], [], "-o", ms=2.5, color=colours[label], label=label)
    d = np.linspace(0.0, DEPTH_MAX, 2)
    ax.plot(d, d, "k-", lw=1, label="predicted = true")
    ax.plot(d, FALSE_FAR_RATIO * d, "k--", lw=1, label=f"lost: {FALSE_FAR_RATIO}x true")
    ax.set(xlim=(0, 10), ylim=(0, DEPTH_MAX), xlabel="true depth of the object hit [m]",
           ylabel="encoder's depth there [m]", title=title)  # fmt: skip
    ax.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("policy")
    add_scene_arguments(parser)
    parser.add_argument("--frames", type=int, default=15, help="frames before each collision")
    parser.add_argument("--figure", help="write the depth plot here (.png)")
    parser.add_argument("--json", help="write every collision and the summary here")
    parser.set_defaults(speeds=[3.0])
    args = parser.parse_args()
    scenes = scene_range(parser, args)
    if args.frames < 1:
        parser.error(f"--frames must be >= 1, got {args.frames}")
    model = load_policy(args.policy)
    encoder = policy_encoder(model)
    collisions = []
    for v_d in args.speeds:
        for k in scenes:
            world = held_out_world(args.group, k)
            run = fly(model, world, v_d, seed=k)
            if not run["collision"]:
                continue
            prim = hit_primitive(world, run["point"])
            track = object_track(run, prim, encoder, min(args.frames, len(run["images"])))
            collisions.append({"v_d": v_d, "scene": k, "label": prim.label or prim.kind,
                               "kind": prim.kind, "size": list(prim.size), **track})  # fmt: skip
            pairs = zip(track["true"], track["pred"], strict=True)
            depths = " ".join(f"{t:.1f}/{p:.1f}" for t, p in pairs)
            size = np.round(prim.size, 2).tolist()
            print(f"{v_d} m/s scene {k}: {collisions[-1]['label']} ({prim.kind}, size {size}); "
                  f"true/predicted m: {depths}", flush=True)  # fmt: skip
    n = len(scenes) * len(args.speeds)
    print(f"{len(collisions)} collisions in {n} trials")
    labels = label_summary(collisions)
    for label, row in labels.items():
        print(f"{label}: {row['collisions']} collisions, {row['frames']} frames in view, "
              f"lost in {row['lost']:.2f}")  # fmt: skip
    bands = band_summary(collisions)
    for row in bands:
        lo, hi = row["band_m"]
        print(f"object at {lo:.1f}-{hi:.1f} m: {row['frames']} frames, lost in {row['lost']:.2f}")
    if args.figure:
        plot(collisions, args.figure, f"{len(collisions)} collisions of {Path(args.policy).name}")
    if args.json:
        report = {"policy": args.policy, "trials": n, "labels": labels, "bands": bands,
                  "collisions": collisions}  # fmt: skip
        write_atomic(args.json, json.dumps(report, indent=1))


if __name__ == "__main__":
    main()
