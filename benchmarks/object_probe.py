"""Which objects an encoder sees: one catalog object at a time in the empty corridor.

A scene with a known answer. The camera hovers on the operator's line at x = 10 m; one object
of the catalog stands `--distances` ahead of it, `--offsets` to the side, in each of
`--materials`. The object's cells are those of the 9x16 grid whose true depth it makes nearer
than the empty corridor's (by more than `TOLERANCE`). There each encoder's depth is compared
with the truth: a cell is lost when the prediction is at least 1.5x the true depth (the
perception benchmark's false-far, `crash_view.lost`). Lost share per object type and distance,
averaged over offsets and materials; types not in view at a distance are left out of that mean.

    python benchmarks/object_probe.py ENCODER [ENCODER ...] [--types lamp column ...]
        [--distances 3 5 8 12] [--offsets -2.5 0 2.5] [--materials wood metal fabric]
        [--json J.json] [--figure F.png] [--views V.png]

`--views` draws what the first encoder is given and answers for the first of `--types`, straight
ahead at each distance (first material): the camera at the paper's 256x144, the encoder's own
input, and the true and predicted depth grids side by side.

An encoder is a policy zip (its actor's frozen encoder) or an encoder file (.pt). By default
every indoor type of the catalog: the training types and the held-out (TU) types.
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import json
from pathlib import Path

import numpy as np
from crash_view import lost

from mavca import dynamics, paper
from mavca.atomic import write_atomic
from mavca.envs import TeleopEnv
from mavca.perception import DEPTH_MAX, predict_grids
from mavca.policy import DepthEncoder, load_encoder
from mavca.pretrain import depth_targets
from mavca.worlds import World, catalog, materials
from mavca.worlds.scenarios import make_world

EYE_X = 10.0  # [m] where the camera hovers on the line
TOLERANCE = 0.05  # [m] a cell is the object's where it makes the true depth this much nearer


def view(
    world: World, image_hw: tuple[int, int], grid: tuple[int, int]
) -> tuple[np.ndarray, np.ndarray]:
    """The RGB frame and the true depth grid [m] seen hovering on the line at EYE_X."""
    env = TeleopEnv(v_d=2.0, image_size=image_hw, with_depth=True, world=world)
    env.reset(seed=0)
    env.state = dynamics.hover(np.array([EYE_X, 0.0, 0.0]))
    obs = env._observation()
    env.close()
    return obs["image"], DEPTH_MAX * (1.0 - depth_targets(obs["depth"][None], grid, DEPTH_MAX)[0])


def with_object(empty: World, type_name: str, d: float, y: float, material: str) -> World:
    """The empty corridor with one catalog object (scale 1) d ahead of EYE_X, y to the side."""
    parts = catalog.build_object(type_name, EYE_X + d, y, 0.0, 1.0, material)
    return dataclasses.replace(empty, primitives=empty.primitives + tuple(parts))


def probe(
    encoders: dict[str, DepthEncoder],
    types: list[str],
    distances: list[float],
    offsets: list[float],
    materials_: list[str],
) -> list[dict]:
    """One row per (type, distance, offset, material) with the object in view: its cells and
    each encoder's lost share there."""
    first = next(iter(encoders.values()))
    image_hw, grid = first.image_hw, first.grid
    for name, encoder in encoders.items():
        if (encoder.image_hw, encoder.grid) != (image_hw, grid):
            raise ValueError(f"{name}: every encoder must read {image_hw} frames into {grid} grids")
    empty = make_world("empty")
    _, background = view(empty, image_hw, grid)
    rows = []
    for type_name, d, y, material in itertools.product(types, distances, offsets, materials_):
        image, true = view(with_object(empty, type_name, d, y, material), image_hw, grid)
        cells = true < background - TOLERANCE
        if not cells.any():
            continue
        row = {"type": type_name, "distance": d, "offset": y, "material": material,
               "cells": int(cells.sum()), "lost": {}}  # fmt: skip
        for name, encoder in encoders.items():
            pred = DEPTH_MAX * (1.0 - predict_grids(encoder, image[None])[0])
            row["lost"][name] = float(np.mean(lost(true[cells], pred[cells])))
        rows.append(row)
    return rows


def summary(rows: list[dict], name: str) -> dict[str, dict[float, float]]:
    """Lost share by type and distance for one encoder (mean over offsets and materials)."""
    out: dict[str, dict[float, list[float]]] = {}
    for r in rows:
        out.setdefault(r["type"], {}).setdefault(r["distance"], []).append(r["lost"][name])
    return {t: {d: float(np.mean(v)) for d, v in by_d.items()} for t, by_d in out.items()}


def plot(rows: list[dict], names: list[str], distances: list[float], path: str | Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n_types = len(summary(rows, names[0]))
    size = (2.2 + 2.2 * len(names), 0.8 + 0.3 * n_types)
    fig, axes = plt.subplots(1, len(names), figsize=size, squeeze=False, sharey=True)
    for ax, name in zip(axes[0], names, strict=True):
        table = summary(rows, name)
        types = list(table)
        grid = np.array([[table[t].get(d, np.nan) for d in distances] for t in types])
        im = ax.imshow(grid, vmin=0, vmax=1, cmap="Reds", aspect="auto")
        for (i, j), v in np.ndenumerate(grid):
            if not np.isnan(v):
                ax.text(j, i, f"{v:.2f}", ha="center", va="center", fontsize=7)
        ax.set_xticks(range(len(distances)), [f"{d:g}" for d in distances])
        ax.set_yticks(range(len(types)), types)
        n_train = next((i for i, t in enumerate(types) if t not in catalog.TRAIN_TYPES), 0)
        if n_train:  # the training types above the line, the held-out (TU) ones below
            ax.axhline(n_train - 0.5, color="k", lw=1)
        ax.set(xlabel="distance ahead [m]", title=Path(name).name)
    fig.colorbar(im, ax=axes[0].tolist(), label="share of the object's cells lost")
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120, bbox_inches="tight")
    plt.close(fig)


def plot_views(
    encoder: DepthEncoder, type_name: str, distances: list[float], material: str, path: str | Path
) -> None:
    """Per distance: the paper-size frame, the encoder's input, true | predicted depth grid."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    empty = make_world("empty")
    fig, axes = plt.subplots(3, len(distances), figsize=(3.6 * len(distances), 6.4), squeeze=False)
    for j, d in enumerate(distances):
        world = with_object(empty, type_name, d, 0.0, material)
        image, true = view(world, encoder.image_hw, encoder.grid)
        big, _ = view(world, paper.IMAGE_SIZE, encoder.grid)
        pred = DEPTH_MAX * (1.0 - predict_grids(encoder, image[None])[0])
        axes[0, j].imshow(big)
        axes[0, j].set_title(f"{type_name} {d:g} m ahead, {big.shape[1]}x{big.shape[0]}")
        axes[1, j].imshow(image, interpolation="nearest")
        axes[1, j].set_title(f"encoder input {image.shape[1]}x{image.shape[0]}")
        im = axes[2, j].imshow(np.hstack([true, pred]), vmin=0, vmax=DEPTH_MAX, cmap="viridis")
        axes[2, j].axvline(true.shape[1] - 0.5, color="w", lw=1)
        axes[2, j].set_title("depth grid: true | predicted")
        for ax in axes[:, j]:
            ax.set_xticks([])
            ax.set_yticks([])
    fig.colorbar(im, ax=axes[2].tolist(), label="depth [m]", shrink=0.8)
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=80, bbox_inches="tight")
    plt.close(fig)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("encoders", nargs="+", help="policy zips or encoder files")
    indoor = list(catalog.TRAIN_TYPES + catalog.HELDOUT_TYPES)
    parser.add_argument("--types", nargs="+", default=indoor)
    parser.add_argument("--distances", type=float, nargs="+", default=[3.0, 5.0, 8.0, 12.0])
    parser.add_argument("--offsets", type=float, nargs="+", default=[-2.5, 0.0, 2.5])
    parser.add_argument("--materials", nargs="+", default=["wood", "metal", "fabric"])
    parser.add_argument("--json", help="write every row and the summaries here")
    parser.add_argument("--figure", help="write the lost-share heat map here (.png)")
    parser.add_argument("--views", help="write the first type's frames and grids here (.png)")
    args = parser.parse_args()
    for t in args.types:
        catalog.check_type(t)
    known = materials.TRAIN_MATERIALS + materials.HELDOUT_MATERIALS
    for m in args.materials:
        if m not in known:
            parser.error(f"unknown material {m!r}; valid: {known}")
    if min(args.distances) <= 0:
        parser.error(f"--distances must be positive, got {args.distances}")
    encoders = {spec: load_encoder(spec) for spec in args.encoders}
    rows = probe(encoders, args.types, args.distances, args.offsets, args.materials)
    for name in encoders:
        print(f"{name}: share of the object's cells lost, by distance {args.distances} m")
        for t, by_d in summary(rows, name).items():
            cells = " ".join(f"{by_d[d]:.2f}" if d in by_d else "  - " for d in args.distances)
            print(f"  {t:16s} {cells}")
        print(f"  mean over types and distances: {np.mean([r['lost'][name] for r in rows]):.3f}")
    if args.json:
        out = {"args": vars(args), "rows": rows,
               "summary": {n: summary(rows, n) for n in encoders}}  # fmt: skip
        write_atomic(args.json, json.dumps(out, indent=1))
    if args.figure:
        plot(rows, list(encoders), args.distances, args.figure)
    if args.views:
        first = encoders[args.encoders[0]]
        plot_views(first, args.types[0], args.distances, args.materials[0], args.views)


if __name__ == "__main__":
    main()
