"""Figures of the study, each a function that returns a matplotlib Figure.

Everything is drawn from worlds (plain data), env renders and the per-trial results on disk;
the notebooks call these and save what they return.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.figure import Figure

from mavca import paper
from mavca.plotting import draw_world_side, draw_world_topdown
from mavca.worlds import Primitive, World, make_world
from mavca.worlds.catalog import build_object
from mavca.worlds.materials import texture_rgb


def save(fig: Figure, path: str, dpi: int = 110) -> str:
    """Save a figure (PNG), creating its folder; returns the path."""
    from pathlib import Path

    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi, bbox_inches="tight")
    return path


def camera_views(
    scenarios: Sequence[str], image_size: tuple[int, int] = paper.IMAGE_SIZE, seed: int = 0
) -> Figure:
    """Fig. 3 analogue: for each scenario, the MAV camera at the start and a chase view."""
    from mavca.envs import TeleopEnv

    n = len(scenarios)
    cols = 2
    fig, axes = plt.subplots(n, cols, figsize=(8.4, 2.4 * n), squeeze=False)
    for row, name in enumerate(scenarios):
        env = TeleopEnv(scenario=name, image_size=tuple(image_size), eval_noise=False)
        obs, _ = env.reset(seed=seed)
        chase = env.render_chase(image_size=(216, 384))
        env.close()
        axes[row, 0].imshow(obs["image"])
        axes[row, 0].set_title(f"{name}: MAV camera {image_size[1]}x{image_size[0]}", fontsize=9)
        axes[row, 1].imshow(chase)
        axes[row, 1].set_title(f"{name}: chase view", fontsize=9)
        for ax in axes[row]:
            ax.set_axis_off()
    fig.tight_layout()
    return fig


def world_maps(worlds: Sequence[World]) -> Figure:
    """Top-down and side views of worlds, obstacles coloured by material, the line dashed."""
    n = len(worlds)
    fig, axes = plt.subplots(n, 1, figsize=(11, 2.2 * n), squeeze=False)
    for ax, world in zip(axes[:, 0], worlds, strict=True):
        draw_world_topdown(world, ax)
        n_obj = len(world.meta.get("objects", ()))
        ax.set_title(f"{world.name}: {n_obj} objects, x_max = {world.x_max:.0f} m", fontsize=9)
    fig.tight_layout()
    return fig


def side_maps(worlds: Sequence[World]) -> Figure:
    """Side views (x-z) of worlds."""
    n = len(worlds)
    fig, axes = plt.subplots(n, 1, figsize=(11, 1.6 * n), squeeze=False)
    for ax, world in zip(axes[:, 0], worlds, strict=True):
        draw_world_side(world, ax)
        ax.set_title(world.name, fontsize=9)
    fig.tight_layout()
    return fig


def catalog_gallery(types: Sequence[str], material: str = "wood", cols: int = 5) -> Figure:
    """Every object type of the catalog, built at scale 1 and rendered alone on a plain floor."""
    from mavca.render import Renderer

    rows = math.ceil(len(types) / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(2.6 * cols, 2.0 * rows), squeeze=False)
    renderer = Renderer((180, 240))
    floor = Primitive("box", (0.0, 0.0, paper.FLOOR_Z - 0.25), (8.0, 8.0, 0.25), material="tiles")
    for ax, name in zip(axes.ravel(), types, strict=False):
        parts = build_object(name, 0.0, 0.0, 0.5, 1.0, material, paper.FLOOR_Z, 8.0)
        top = max(p.aabb()[1][2] for p in parts)
        world = World(name, (floor, *parts), ((-8, -8, -2), (8, 8, 8)), x_max=1.0)
        renderer.load_world(world)
        z_mid = (paper.FLOOR_Z + min(top, 6.0)) / 2
        dist = 2.2 + 1.3 * (min(top, 6.0) - paper.FLOOR_Z)
        eye = np.array([-dist * 0.8, -dist * 0.6, z_mid + 0.5 * dist])
        ax.imshow(renderer.render_view(eye, (0.0, 0.0, z_mid), image_size=(180, 240), fov_deg=50))
        ax.set_title(f"{name} ({len(parts)} parts)", fontsize=8)
    renderer.close()
    for ax in axes.ravel():
        ax.set_axis_off()
    fig.tight_layout()
    return fig


def materials_gallery(names: Sequence[str], cols: int = 8) -> Figure:
    """The procedural textures, one tile each."""
    rows = math.ceil(len(names) / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(1.5 * cols, 1.7 * rows), squeeze=False)
    for ax, name in zip(axes.ravel(), names, strict=False):
        ax.imshow(texture_rgb(name))
        ax.set_title(name, fontsize=8)
    for ax in axes.ravel():
        ax.set_axis_off()
    fig.tight_layout()
    return fig


def scenario_summary(scenarios: Sequence[str]):
    """A table: objects, objects on the line, x_max and i_max per speed, for each scenario."""
    import pandas as pd

    rows = []
    for name in scenarios:
        world = make_world(name)
        objects = world.meta.get("objects", [])
        row = {
            "scenario": name,
            "objects": len(objects),
            "on_line": sum(bool(o.get("on_line")) for o in objects),
            "primitives": len(world.primitives),
            "x_max [m]": world.x_max,
        }
        for v in paper.EVAL_SPEEDS:
            row[f"i_max @ {v}"] = paper.i_max_for(world.x_max, v)
        rows.append(row)
    return pd.DataFrame(rows).set_index("scenario")
