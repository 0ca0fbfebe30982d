"""Figures of the study, each a function that returns a matplotlib Figure.

Everything is drawn from worlds (plain data), env renders and the per-trial results on disk;
the notebooks call these and save what they return.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from mavca import paper
from mavca.atomic import atomic_path
from mavca.envs import TeleopEnv
from mavca.evaluation import load_trajectory, trajectory_path
from mavca.plotting import draw_world_side, draw_world_topdown
from mavca.render import Renderer
from mavca.worlds import SCENARIOS, Primitive, World, make_world
from mavca.worlds.catalog import build_object
from mavca.worlds.materials import texture_rgb


def save(fig: Figure, path: str, dpi: int = 110) -> str:
    """Save a figure (PNG), atomically, creating its folder; returns the path."""
    with atomic_path(path) as tmp:  # keeps the suffix: matplotlib picks the format from it
        fig.savefig(tmp, dpi=dpi, bbox_inches="tight")
    return path


def camera_views(
    scenarios: Sequence[str], image_size: tuple[int, int] = paper.IMAGE_SIZE, seed: int = 0
) -> Figure:
    """Fig. 3 analogue: for each scenario, the MAV camera at the start and a chase view."""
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


def _map_column(worlds: Sequence[World], draw, row_height: float, title) -> Figure:
    fig, axes = plt.subplots(len(worlds), 1, figsize=(11, row_height * len(worlds)), squeeze=False)
    for ax, world in zip(axes[:, 0], worlds, strict=True):
        draw(world, ax)
        ax.set_title(title(world), fontsize=9)
    fig.tight_layout()
    return fig


def world_maps(worlds: Sequence[World]) -> Figure:
    """Top-down views of worlds, obstacles coloured by material, the line dashed."""

    def title(world: World) -> str:
        n_obj = len(world.meta.get("objects", ()))
        return f"{world.name}: {n_obj} objects, x_max = {world.x_max:.0f} m"

    return _map_column(worlds, draw_world_topdown, 2.2, title)


def lane_maps(worlds: Sequence[World], cols: int = 5) -> Figure:
    """For each world, every straight lane along x across the cross-section, coloured by the x
    of the first obstacle on it; free lanes (flyable without looking) in red."""
    from mavca.worlds.lanes import first_block_x

    rows = math.ceil(len(worlds) / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(2.6 * cols, 2.4 * rows), squeeze=False)
    fig.subplots_adjust(hspace=0.45)
    vmax = max(w.x_max for w in worlds)
    image = None
    for ax, world in zip(axes.ravel(), worlds, strict=False):
        ys, zs, first = first_block_x(world)
        shown = np.ma.masked_invalid(first.T)
        extent = (ys[0], ys[-1], zs[0], zs[-1])
        image = ax.imshow(
            shown,
            origin="lower",
            extent=extent,
            cmap="viridis",
            vmin=0,
            vmax=vmax,
            aspect="auto",
        )
        free = ~np.isfinite(first.T)
        if free.any():
            ax.imshow(
                np.ma.masked_where(~free, free),
                origin="lower",
                extent=extent,
                cmap="autumn",
                aspect="auto",
            )
        ax.plot([0], [0], "w+", markersize=8)
        ax.set_title(f"{world.name}: {int(free.sum())} free of {free.size}", fontsize=8)
        ax.tick_params(labelsize=7)
    for ax in axes.ravel()[len(worlds) :]:
        ax.set_axis_off()
    if image is not None:
        fig.colorbar(image, ax=axes.ravel().tolist(), shrink=0.8, label="x of first obstacle [m]")
    fig.supxlabel("y [m]", fontsize=8)
    fig.supylabel("z [m]", fontsize=8)
    return fig


def side_maps(worlds: Sequence[World]) -> Figure:
    """Side views (x-z) of worlds."""
    return _map_column(worlds, draw_world_side, 1.6, lambda world: world.name)


def catalog_gallery(types: Sequence[str], material: str = "wood", cols: int = 5) -> Figure:
    """Every object type of the catalog, built at scale 1 and rendered alone on a plain floor."""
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


# --- Stage 04: results -----------------------------------------------------------------------
METHOD_COLORS = {"sac": "tab:orange", "apf": "tab:purple", "apf_est": "tab:green"}  # Fig. 5's
METHOD_LABELS = {"sac": "Ours (SAC)", "apf": "APF-CATF", "apf_est": "APF-CATF (est. depth)"}


def trajectories(
    results_dir: str,
    scenario: str,
    v_d: float,
    methods: Sequence[str] = ("sac", "apf"),
    seeds: Sequence[int] = (0,),
    x_max: float | None = None,
) -> Figure:
    """Fig. 5 analogue: top and side views of a scenario with each method's trajectories.

    A cross marks where a trial collided; the requested line is dashed.
    """
    world = make_world(scenario)
    x_hi = x_max if x_max is not None else world.x_max + 5.0
    fig, (top, side) = plt.subplots(
        2, 1, figsize=(11, 5.6), gridspec_kw={"height_ratios": [1.6, 1]}
    )
    draw_world_topdown(world, top)
    draw_world_side(world, side)
    for method in methods:
        for k, seed in enumerate(seeds):
            path = trajectory_path(results_dir, method, scenario, v_d, seed)
            if not path.exists():
                continue
            traj = load_trajectory(path)
            p, color = traj["p"], METHOD_COLORS.get(method, "k")
            label = METHOD_LABELS.get(method, method) if k == 0 else None
            top.plot(p[:, 0], p[:, 1], color=color, lw=1.6, label=label)
            side.plot(p[:, 0], p[:, 2], color=color, lw=1.6)
            hit = traj["collision_point"]
            if np.all(np.isfinite(hit)):
                top.plot(hit[0], hit[1], "x", color=color, ms=9, mew=2.5)
                side.plot(hit[0], hit[2], "x", color=color, ms=9, mew=2.5)
    for ax in (top, side):
        ax.set_aspect("auto")
        ax.set_xlim(world.bounds[0][0], x_hi)
    top.legend(loc="upper right", fontsize=8)
    top.set_title(f"{scenario}, v_d = {v_d} m/s: top view", fontsize=10)
    side.set_title("side view", fontsize=10)
    fig.tight_layout()
    return fig


def _grouped_bars(ax, ours, paper_values, metric: str, scenarios: Sequence[str]) -> None:
    width = 0.38
    x = np.arange(len(scenarios))
    for j, method in enumerate(("apf", "sac")):
        mine = ours[ours.method == method].set_index("scenario").reindex(scenarios)[metric]
        theirs = (
            paper_values[paper_values.method == method]
            .set_index("scenario")
            .reindex(scenarios)[metric]
        )
        offset = (j - 0.5) * width
        ax.bar(
            x + offset,
            mine,
            width,
            color=METHOD_COLORS[method],
            alpha=0.85,
            label=f"{METHOD_LABELS[method]} (ours)",
        )
        ax.plot(
            x + offset, theirs, "_", color="k", ms=14, mew=2.5, label="paper" if j == 1 else None
        )
    ax.set_xticks(x, scenarios, fontsize=8)


def metric_bars(summary, paper_table, metric: str = "SR", speeds=paper.EVAL_SPEEDS) -> Figure:
    """One panel per speed: a metric per scenario for both methods, the paper's as black ticks."""
    fig, axes = plt.subplots(len(speeds), 1, figsize=(10, 2.3 * len(speeds)), sharex=True)
    axes = np.atleast_1d(axes)
    for ax, v in zip(axes, speeds, strict=True):
        ours = summary[np.isclose(summary.v_d, v)]
        theirs = paper_table[np.isclose(paper_table.v_d, v)]
        _grouped_bars(ax, ours, theirs, metric, SCENARIOS)
        ax.set_ylabel(f"{metric.replace('_', '-')}\nv_d = {v}")
        if metric == "SR":
            ax.set_ylim(0, 1.05)
    axes[0].legend(fontsize=7, ncol=3, loc="lower right")
    fig.tight_layout()
    return fig


def mean_sr_lines(ci, paper_table) -> Figure:
    """Mean SR over the scenarios against v_d, with 95 % bootstrap intervals, and the paper's."""
    fig, ax = plt.subplots(figsize=(5, 3.4))
    means = ci[ci.scenario == "mean"]
    for method in ("apf", "sac"):
        m = means[means.method == method].sort_values("v_d")
        if len(m):
            ax.errorbar(
                m.v_d,
                m.SR,
                yerr=[m.SR - m.lo, m.hi - m.SR],
                color=METHOD_COLORS[method],
                marker="o",
                capsize=4,
                label=f"{METHOD_LABELS[method]} (ours)",
            )
        p = paper_table[paper_table.method == method].groupby("v_d").SR.mean()
        ax.plot(
            p.index,
            p.values,
            "--",
            marker="s",
            color=METHOD_COLORS[method],
            alpha=0.6,
            label=f"{METHOD_LABELS[method]} (paper)",
        )
    ax.set_xlabel("requested speed v_d [m/s]")
    ax.set_ylabel("mean SR over 10 scenarios")
    ax.set_ylim(0, 1.05)
    ax.legend(fontsize=7)
    fig.tight_layout()
    return fig


def training_curves(progress, evals=None) -> Figure:
    """Return, episode length, held-out success rate and entropy coefficient against env steps.

    progress: SB3's progress.csv as a DataFrame; evals: the held-out evaluations (step,
    success_rate) as eval.csv has them, or None.
    """
    panels = [
        ("rollout/ep_rew_mean", "episode return"),
        ("rollout/ep_len_mean", "episode length [steps]"),
        (None, "held-out success rate"),
        ("train/ent_coef", "entropy coefficient"),
    ]
    fig, axes = plt.subplots(1, 4, figsize=(15, 3))
    steps = progress["time/total_timesteps"] if "time/total_timesteps" in progress else None
    for ax, (col, title) in zip(axes, panels, strict=True):
        if col is None:
            if evals is not None and len(evals):
                ax.plot(evals["step"], evals["success_rate"], "o-", color="tab:green")
            ax.set_ylim(-0.02, 1.02)
        elif col in progress and steps is not None:
            ok = progress[col].notna()
            ax.plot(steps[ok], progress[col][ok], color="tab:blue")
        if col == "train/ent_coef":
            ax.set_yscale("log")
        ax.set_title(title, fontsize=9)
        ax.set_xlabel("env steps")
    fig.tight_layout()
    return fig


def across_seeds(stats, paper_table=None) -> Figure:
    """Across training seeds, per speed: left, each seed's mean SR (dots), the across-seed mean
    and APF-CATF's with their intervals, the paper's SAC / APF-CATF as hollow squares; right,
    P(policy > APF-CATF) with its interval (0.5: no better, no worse).

    `stats`: `seeds.across_seeds`; `paper_table`: `tables.load_paper_table()` or None.
    """
    fig, (left, right) = plt.subplots(
        1, 2, figsize=(9.5, 3.6), gridspec_kw={"width_ratios": [1.6, 1]}
    )
    speeds = sorted(set(stats.v_d))
    x = {v: i for i, v in enumerate(speeds)}
    offset = {"sac": -0.12, "apf": 0.12}

    def at(rows, method):
        return np.array([x[v] + offset[method] for v in rows.v_d])

    def bars(ax, rows, method, label, shift=0.0, **kw):
        value, lo, hi = (rows[c].to_numpy(float) for c in ("value", "lo", "hi"))
        ax.errorbar(
            at(rows, method) + shift,
            value,
            yerr=[value - lo, hi - value],
            capsize=4,
            color=METHOD_COLORS[method],
            ls="none",
            label=label,
            **kw,
        )

    seed_rows = stats[stats.statistic == "seed_SR"]
    jitter = np.linspace(-0.05, 0.05, max(seed_rows.training_seed.nunique(), 1))
    for j, (_, rows) in enumerate(seed_rows.groupby("training_seed")):
        left.plot(
            at(rows, "sac") + jitter[j] - 0.1,
            rows.value.to_numpy(float),
            "o",
            ms=4,
            alpha=0.7,
            color=METHOD_COLORS["sac"],
            label="policy, each seed" if j == 0 else None,
        )
    means = stats[stats.statistic == "mean_SR"]
    bars(left, means[means.method == "sac"], "sac", "policy (ours), across-seed mean", marker="D")
    bars(left, means[means.method == "apf"], "apf", "APF-CATF (ours, one run)", marker="D")
    if paper_table is not None:
        paper_mean = paper_table.groupby(["method", "v_d"]).SR.mean()
        for method in ("sac", "apf"):
            ps = [v for v in speeds if (method, v) in paper_mean.index]
            left.plot(
                [x[v] + offset[method] + 0.07 for v in ps],
                [paper_mean[(method, v)] for v in ps],
                "s",
                mfc="none",
                ms=8,
                mew=1.6,
                color=METHOD_COLORS[method],
                label={"sac": "SAC (paper)", "apf": "APF-CATF (paper)"}[method],
            )
    left.set_ylabel("mean SR over the scenarios")
    left.set_ylim(-0.03, 1.03)
    left.legend(fontsize=7, ncol=3, loc="upper center", bbox_to_anchor=(0.5, -0.25))
    poi = stats[stats.statistic == "P_improvement"]
    if len(poi):
        bars(right, poi, "sac", None, shift=-offset["sac"], marker="o")
    else:
        right.text(0.5, 0.5, "no APF-CATF rows", ha="center", transform=right.transAxes)
    right.axhline(0.5, color="0.5", lw=1, ls="--")
    right.set_ylabel("P(policy > APF-CATF)")
    right.set_title("dashed: 0.5, neither better", fontsize=8)
    right.set_ylim(-0.03, 1.03)
    for ax in (left, right):
        ax.set_xticks(range(len(speeds)), [f"{v:g}" for v in speeds])
        ax.set_xlim(-0.5, len(speeds) - 0.5)
        ax.set_xlabel("requested speed v_d [m/s]")
    n = seed_rows.training_seed.nunique()
    level = 100 * stats.attrs.get("level", 0.95)
    fig.suptitle(
        f"Across {n} training seed{'s' if n != 1 else ''} ({level:g} % bootstrap intervals)",
        fontsize=10,
    )
    fig.tight_layout()
    return fig
