"""The perception benchmark: a frozen `DepthEncoder` against the true proximity grid, by group.

The shipped policy reads the 9 x 16 proximity grid its frozen encoder predicts from the RGB
frame. Where the policy fails, the benchmark says whether the grid it read was wrong: it flies
fresh scenes of five groups (new seeds, never an evaluation layout), renders RGB and depth along
the flights, and scores the encoder's grid against `mavca.pretrain.depth_targets` of the depth.

    python -m mavca.perception --policy data/models/cpu/policy.zip --fliers perturbed policy \\
        --out data/perception/cpu --figure figures/cpu/perception.png

Groups (`GROUPS`): "train" (the training generator), "TU" (held-out catalog corridors, as
TU1-TU4), "FP", "PG" (the outdoor generators), "HB" (barrier corridors, training catalog, as
HB1-HB2). Fliers (`FLIERS`): "perturbed" flies each episode with APF-CATF (p = 0.7) or the
tracking cascade alone, plus an AR(1) jerk perturbation, as `mavca.pretrain.collect_depth_frames`;
"policy" is the shipped policy's own flights (deterministic, with the evaluation's noise).

Metrics (each a pure function below): R^2 of the proximity, the mean absolute error on near cells
(true proximity >= 0.5, i.e. <= 10 m) and the false-far rate, the share of near cells whose
predicted depth is at least 1.5 x the true one: truly near, seen far, the dangerous error. The
same two on "thin" near cells (a near object one cell wide or high), and the false-near rate
of the far cells (predicted at most 1 / 1.5 of their depth: a phantom obstacle).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from mavca import cli, paper

GROUPS = ("train", "TU", "FP", "PG", "HB")
# First generator seed of each group's scenes (scene k: first + k): apart from the evaluation
# (< 10^4), training's held-out corridors (2 * 10^6 on) and benchmarks/held_out_check (10^6 + 10).
GROUP_FIRST_SEEDS = {
    "train": 3_000_000,
    "TU": 3_100_000,
    "FP": 3_200_000,
    "PG": 3_300_000,
    "HB": 3_400_000,
}
FLIERS = ("perturbed", "policy")
DEPTH_MAX = 20.0  # [m] proximity 1 - min(d, DEPTH_MAX) / DEPTH_MAX, as the cpu profile's encoder
NEAR = 0.5  # a cell is near when its true proximity is at least this (depth <= 10 m)
FALSE_FAR_RATIO = 1.5  # predicted depth >= this x the true depth: a false-far cell
STEPS_PER_SCENE = 300  # steps flown in each scene (episodes of at most this many)
# The "perturbed" flier: the cpu profile's pretrain section (collect_depth_frames).
APF_FRACTION = 0.7
NOISE_STD = (0.2, 1.0)  # AR(1) jerk perturbation std range (action units), drawn per episode
NOISE_RHO = 0.9
# The columns of the benchmark's table (perception.csv), in order.
COLUMNS = (
    "flier", "group", "scenes", "frames", "cells", "near_cells", "thin_cells",
    "r2", "mse", "near_mae", "near_bias", "false_far", "thin_mae", "thin_false_far", "false_near",
    "false_far_lo", "false_far_hi",
)  # fmt: skip
BOOTSTRAP_SAMPLES = 1000  # scene resamples of the false-far interval


# --- Metrics ---------------------------------------------------------------------------------


def depth_of(proximity: np.ndarray, depth_max: float = DEPTH_MAX) -> np.ndarray:
    """Depth [m] of a proximity grid, 1 - min(d, depth_max) / depth_max inverted (proximity
    clipped to [0, 1] first: a prediction above 1 is touching, below 0 is at depth_max)."""
    return depth_max * (1.0 - np.clip(proximity, 0.0, 1.0))


def proximity_r2(pred: np.ndarray, true: np.ndarray) -> float:
    """R^2 of (N, rows, cols) grids against each cell's mean over the N frames, as the
    encoder's validation R^2 in `mavca.pretrain`: 0 is as good as knowing only the average
    layout of the group's frames (the floor below, the far end ahead), 1 is exact."""
    residual = np.sum((pred - true) ** 2)
    total = np.sum((true - true.mean(axis=0)) ** 2)
    return float(1.0 - residual / total) if total > 0 else float("nan")


def near_cells(true: np.ndarray, near: float = NEAR) -> np.ndarray:
    """Mask of the cells whose true proximity is at least `near` (0.5: within 10 m)."""
    return true >= near


def thin_cells(true: np.ndarray, near: float = NEAR, ratio: float = FALSE_FAR_RATIO) -> np.ndarray:
    """Mask of the near cells of (..., rows, cols) grids that hold a thin object: both
    neighbours across it (left and right, or above and below) lie at least `ratio` x as deep.
    A pole, a table leg or a bar: the coarse cell an encoder most easily smooths away. No cell
    is thin across the grid's edge (it has one neighbour there)."""
    depth = depth_of(true)
    mask = np.zeros(true.shape, bool)
    mask[..., :, 1:-1] |= _deeper_on_both_sides(np.swapaxes(depth, -1, -2), ratio).swapaxes(-1, -2)
    mask[..., 1:-1, :] |= _deeper_on_both_sides(depth, ratio)
    return mask & near_cells(true, near)


def _deeper_on_both_sides(depth: np.ndarray, ratio: float) -> np.ndarray:
    """For the inner rows of (..., rows, cols) depth: the row above and the row below are
    both at least `ratio` x as deep."""
    far = ratio * depth[..., 1:-1, :]
    return (depth[..., :-2, :] >= far) & (depth[..., 2:, :] >= far)


def masked_mae(pred: np.ndarray, true: np.ndarray, mask: np.ndarray) -> float:
    """Mean |pred - true| over the cells of `mask` (NaN when it is empty)."""
    return float(np.abs(pred - true)[mask].mean()) if mask.any() else float("nan")


def masked_bias(pred: np.ndarray, true: np.ndarray, mask: np.ndarray) -> float:
    """Mean pred - true over the cells of `mask` (negative: seen farther than they are)."""
    return float((pred - true)[mask].mean()) if mask.any() else float("nan")


def false_far_rate(
    pred: np.ndarray, true: np.ndarray, mask: np.ndarray, ratio: float = FALSE_FAR_RATIO
) -> float:
    """Share of the cells of `mask` whose predicted depth is at least `ratio` x the true depth
    (NaN when the mask is empty). Rendered depth is never 0 (the near plane is 0.05 m)."""
    if not mask.any():
        return float("nan")
    return float(np.mean(depth_of(pred[mask]) >= ratio * depth_of(true[mask])))


def false_near_rate(
    pred: np.ndarray, true: np.ndarray, mask: np.ndarray, ratio: float = FALSE_FAR_RATIO
) -> float:
    """Share of the cells of `mask` whose predicted depth is at most 1 / `ratio` of the true
    depth (NaN when the mask is empty): a phantom obstacle, seen near where it is far."""
    if not mask.any():
        return float("nan")
    return float(np.mean(ratio * depth_of(pred[mask]) <= depth_of(true[mask])))


def near_false_far(pred: np.ndarray, true: np.ndarray) -> float:
    """The false-far rate of the near cells of (N, rows, cols) grids."""
    return false_far_rate(pred, true, near_cells(true))


def scene_interval(
    pred: np.ndarray,
    true: np.ndarray,
    scene: np.ndarray,
    metric: Callable[[np.ndarray, np.ndarray], float] = near_false_far,
    n_boot: int = BOOTSTRAP_SAMPLES,
    seed: int = 0,
) -> tuple[float, float]:
    """95 % interval of metric(pred, true) over the group's scenes: whole scenes (the frames
    with the same `scene` label) are resampled with replacement, as frames of one scene are
    not independent."""
    frames = [np.flatnonzero(scene == s) for s in np.unique(scene)]
    rng = np.random.default_rng(seed)
    values = []
    for _ in range(n_boot):
        idx = np.concatenate([frames[k] for k in rng.integers(len(frames), size=len(frames))])
        values.append(metric(pred[idx], true[idx]))
    lo, hi = np.nanpercentile(values, [2.5, 97.5])
    return float(lo), float(hi)


def grid_metrics(pred: np.ndarray, true: np.ndarray) -> dict[str, float]:
    """Every metric of predicted against true (N, rows, cols) proximity grids, with the counts
    of cells they stand on."""
    near, thin = near_cells(true), thin_cells(true)
    return {
        "cells": int(true.size),
        "near_cells": int(near.sum()),
        "thin_cells": int(thin.sum()),
        "r2": proximity_r2(pred, true),
        "mse": float(np.mean((pred - true) ** 2)),
        "near_mae": masked_mae(pred, true, near),
        "near_bias": masked_bias(pred, true, near),
        "false_far": false_far_rate(pred, true, near),
        "thin_mae": masked_mae(pred, true, thin),
        "thin_false_far": false_far_rate(pred, true, thin),
        "false_near": false_near_rate(pred, true, ~near),
    }


# --- Scenes and flights ----------------------------------------------------------------------


def check_group(name: str) -> str:
    """Return name if it is a scene group, else ValueError naming the valid ones."""
    if name not in GROUPS:
        raise ValueError(f"unknown scene group {name!r}; valid: {GROUPS}")
    return name


def check_flier(name: str) -> str:
    """Return name if it is a flier, else ValueError naming the valid ones."""
    if name not in FLIERS:
        raise ValueError(f"unknown flier {name!r}; valid: {FLIERS}")
    return name


def group_scene(group: str, seed: int, name: str | None = None):  # noqa: ANN201 (World)
    """A fresh world of a group's generator from one seed: a training corridor, a TU-style
    corridor, a football pitch, a playground, or a barrier corridor with the training catalog.
    Callers pick seeds that no fixed scenario uses."""
    from mavca.worlds import catalog, make_world, materials, scenes
    from mavca.worlds.scenarios import heldout_corridor

    check_group(group)
    name = name or f"{group}-like"
    if group == "train":
        return make_world("train", rng=np.random.default_rng(seed))
    if group == "TU":
        return heldout_corridor(seed, name)
    if group == "FP":
        return scenes.football_pitch(seed)
    if group == "PG":
        return scenes.playground(seed)
    return scenes.corridor(
        seed, catalog.TRAIN_TYPES, materials.TRAIN_MATERIALS, name, style=scenes.BARRIERS
    )


def group_world(group: str, k: int):  # noqa: ANN201 (World; imported lazily)
    """Scene k of a group: a fresh world of that group's generator, seed GROUP_FIRST_SEEDS + k."""
    return group_scene(group, GROUP_FIRST_SEEDS[check_group(group)] + k, f"{group}-like {k}")


def fly_scene(
    world: Any,
    flier: str,
    rng: np.random.Generator,
    image_size: tuple[int, int],
    n_steps: int = STEPS_PER_SCENE,
    model: Any = None,
) -> tuple[np.ndarray, np.ndarray]:
    """(images (n, H, W, 3) uint8, depth (n, H, W) m) of n_steps frames flown in `world` by
    `scene_flight`, in a TeleopEnv of that image size."""
    from mavca.envs import TeleopEnv

    env = TeleopEnv(world=world, image_size=tuple(image_size), with_depth=True)
    frames = list(scene_flight(env, flier, rng, n_steps, model))
    env.close()
    return np.stack([o["image"] for o in frames]), np.stack([o["depth"] for o in frames])


def scene_flight(
    env: Any,
    flier: str,
    rng: np.random.Generator,
    n_steps: int = STEPS_PER_SCENE,
    model: Any = None,
) -> Iterator[dict[str, np.ndarray]]:
    """The observations of n_steps frames flown in a with-depth env's world: episodes of at
    most n_steps each, at v_d drawn from the evaluation's speeds, with the evaluation's start
    offset and jerk noise, until n_steps frames are seen. Draws from rng as `fly_scene` does
    when iterated to the end."""
    from mavca.baseline import APFCATF, tracking_action

    check_flier(flier)
    apf, seen = APFCATF(), 0
    while seen < n_steps:
        v_d = float(rng.choice(paper.EVAL_SPEEDS))
        obs, info = env.reset(seed=int(rng.integers(2**31)), options={"v_d": v_d})
        use_apf = rng.random() < APF_FRACTION
        sigma, noise = rng.uniform(*NOISE_STD), np.zeros(3)
        done = False
        while not done and seen < n_steps:
            yield obs
            seen += 1
            if flier == "policy":
                action, _ = model.predict(
                    {"image": obs["image"], "state": obs["state"]}, deterministic=True
                )
            else:
                step = np.sqrt(1 - NOISE_RHO**2) * sigma * rng.standard_normal(3)
                noise = NOISE_RHO * noise + step
                base = apf.act(obs, info) if use_apf else tracking_action(obs["state"])
                action = np.clip(base + noise, -1.0, 1.0).astype(np.float32)
            obs, _, terminated, truncated, info = env.step(action)
            done = terminated or truncated


def scene_rng(seed: int, flier: str, group: str, k: int) -> np.random.Generator:
    """The generator of scene k's flights and frame draws: seeded by (seed, flier, scene seed),
    so a scene's frames do not depend on how many scenes or groups are asked for."""
    return np.random.default_rng((seed, FLIERS.index(flier), GROUP_FIRST_SEEDS[group] + k))


def frames_per_scene(n_frames: int, n_scenes: int) -> np.ndarray:
    """n_frames split evenly over n_scenes, the first scenes taking the remainder."""
    first_scenes = np.arange(n_scenes) < n_frames % n_scenes
    return np.full(n_scenes, n_frames // n_scenes) + first_scenes


def collect_group(
    group: str,
    flier: str,
    n_frames: int,
    n_scenes: int,
    image_size: tuple[int, int],
    grid: tuple[int, int],
    seed: int = 0,
    steps_per_scene: int = STEPS_PER_SCENE,
    model: Any = None,
) -> dict[str, np.ndarray]:
    """Frames of one group: n_scenes scenes, n_frames in all (split evenly, the first scenes
    taking the remainder), drawn uniformly from the steps flown in each scene. Returns images,
    true proximity grids ("true") and scene indices. Seeded by (seed, flier, scene seed), so a
    scene's flights do not depend on how many scenes or groups are asked for."""
    from mavca.pretrain import depth_targets

    images, targets, scene = [], [], []
    for k, n in enumerate(frames_per_scene(n_frames, n_scenes)):
        rng = scene_rng(seed, flier, group, k)
        world = group_world(group, k)
        rgb, depth = fly_scene(world, flier, rng, image_size, steps_per_scene, model)
        keep = np.sort(rng.choice(len(rgb), size=min(n, len(rgb)), replace=False))
        images.append(rgb[keep])
        targets.append(depth_targets(depth[keep], grid, DEPTH_MAX))
        scene.append(np.full(len(keep), k))
    return {
        "image": np.concatenate(images),
        "true": np.concatenate(targets),
        "scene": np.concatenate(scene),
    }


# --- The encoder -----------------------------------------------------------------------------


def predict_grids(encoder: Any, images: np.ndarray, chunk: int = 512) -> np.ndarray:
    """The encoder's proximity grids (N, rows, cols) for HWC uint8 images. Its forward pass:
    for head "grid" that is the embedding the policy reads; head "linear" has its own read-out."""
    import torch as th

    from mavca.policy import to_nchw

    with th.no_grad():
        return np.concatenate(
            [
                encoder(to_nchw(th.as_tensor(images[k : k + chunk]), False)).numpy()
                for k in range(0, len(images), chunk)
            ]
        )


# --- The benchmark ---------------------------------------------------------------------------


def benchmark(
    encoder: Any,
    groups: Sequence[str] = GROUPS,
    fliers: Sequence[str] = ("perturbed",),
    n_frames: int = 400,
    n_scenes: int = 20,
    seed: int = 0,
    steps_per_scene: int = STEPS_PER_SCENE,
    model: Any = None,
    n_examples: int = 2,
    progress: bool = False,
) -> tuple[pd.DataFrame, list[dict[str, Any]]]:
    """Metrics by (flier, group), one row each (`grid_metrics`), and `n_examples` example
    frames of each for the figure (`_examples`). `model` flies the "policy" flights."""
    for name in groups:
        check_group(name)
    for name in fliers:
        check_flier(name)
    if "policy" in fliers and model is None:
        raise ValueError("flier 'policy' flies the shipped policy: give --policy, not --encoder")
    if not 1 <= n_scenes <= n_frames:
        raise ValueError(f"need 1 <= scenes <= frames, got {n_scenes} scenes, {n_frames} frames")
    rows, examples = [], []
    for flier in fliers:
        for group in groups:
            if progress:
                print(f"perception: {flier} flights, group {group}", file=sys.stderr, flush=True)
            data = collect_group(
                group, flier, n_frames, n_scenes, encoder.image_hw, encoder.grid,
                seed=seed, steps_per_scene=steps_per_scene, model=model,
            )  # fmt: skip
            pred = predict_grids(encoder, data["image"])
            lo, hi = scene_interval(pred, data["true"], data["scene"], seed=seed)
            rows.append(
                {"flier": flier, "group": group, "scenes": n_scenes, "frames": len(pred)}
                | grid_metrics(pred, data["true"])
                | {"false_far_lo": lo, "false_far_hi": hi}
            )
            examples += _examples(data, pred, flier, group, n_examples)
    return pd.DataFrame(rows, columns=list(COLUMNS)), examples


def _examples(
    data: dict[str, np.ndarray], pred: np.ndarray, flier: str, group: str, n: int
) -> list[dict[str, Any]]:
    """n frames of a group for the figure: the one with the most false-far cells, then typical
    ones (for n = 2, the frame with the median number of near cells)."""
    true = data["true"]
    near = near_cells(true)
    false_far = near & (depth_of(pred) >= FALSE_FAR_RATIO * depth_of(true))
    by_near = np.argsort(near.sum(axis=(1, 2)), kind="stable")
    typical = by_near[(np.arange(1, n) * len(by_near)) // n]
    order = [int(np.argmax(false_far.sum(axis=(1, 2)))), *map(int, typical)]
    return [
        {
            "flier": flier,
            "group": group,
            "image": data["image"][i],
            "true": true[i],
            "pred": pred[i],
            "false_far": false_far[i],
        }
        for i in order[:n]
    ]


# --- Output ----------------------------------------------------------------------------------

TABLE_HEADERS = {
    "flier": "flier",
    "group": "group",
    "scenes": "scenes",
    "frames": "frames",
    "near_share": "near cells",
    "r2": "R²",
    "near_mae": "near MAE",
    "near_bias": "near bias",
    "false_far": "false-far [95 % over scenes]",
    "thin_cells": "thin cells",
    "thin_mae": "thin MAE",
    "thin_false_far": "thin false-far",
    "false_near": "false-near (far cells)",
}


def markdown_table(table: pd.DataFrame) -> str:
    """The metrics as a markdown table (near cells as a share of all cells)."""
    bounds = table[["false_far", "false_far_lo", "false_far_hi"]].itertuples(index=False)
    interval = [f"{v:.3f} [{lo:.3f}, {hi:.3f}]" for v, lo, hi in bounds]
    shown = table.assign(near_share=table["near_cells"] / table["cells"], false_far=interval)
    shown = shown[list(TABLE_HEADERS)]
    lines = [
        "| " + " | ".join(TABLE_HEADERS.values()) + " |",
        "|" + "---|" * len(TABLE_HEADERS),
    ]
    for row in shown.itertuples(index=False):
        cells = [f"{v:.3f}" if isinstance(v, float) else str(v) for v in row]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def write_tables(table: pd.DataFrame, out_dir: str | Path, source: str) -> tuple[Path, Path]:
    """perception.csv and perception.md in out_dir, atomically; the markdown names `source`."""
    from mavca.atomic import atomic_open, write_atomic

    out_dir = Path(out_dir)
    csv_path, md_path = out_dir / "perception.csv", out_dir / "perception.md"
    with atomic_open(csv_path, newline="") as f:
        table.to_csv(f, index=False, float_format="%.4f")
    note = (
        f"Perception benchmark of {source} (`python -m mavca.perception`). Near: true proximity "
        f">= {NEAR} (depth <= {DEPTH_MAX * (1 - NEAR):g} m). False-far: predicted depth >= "
        f"{FALSE_FAR_RATIO} x the true one, a share of the near cells (in brackets: 95 % "
        "interval, whole scenes resampled). False-near: predicted depth <= true / "
        f"{FALSE_FAR_RATIO}, a share of the other cells. Thin: near cells between two deeper "
        "neighbours. R² against each cell's mean over the group's frames; MAE and bias in "
        "proximity units (x 20 m for depth).\n\n"
    )
    write_atomic(md_path, note + markdown_table(table))
    return csv_path, md_path


def figure(table: pd.DataFrame, examples: Sequence[dict[str, Any]]):  # noqa: ANN201 (Figure)
    """Metric bars by group (one colour per flier), then each (flier, group)'s example frames:
    RGB, true grid, predicted grid with its false-far cells outlined in red."""
    import matplotlib.pyplot as plt

    keys = list(dict.fromkeys((e["flier"], e["group"]) for e in examples))
    per_key = max((sum((e["flier"], e["group"]) == k for e in examples) for k in keys), default=1)
    n_rows, n_cols = max(len(keys), 1), 3 * per_key
    fig = plt.figure(figsize=(max(2.0 * n_cols, 12.0), 2.4 + 1.2 * n_rows))
    top = 1.0 - 0.75 / (2.4 + 1.2 * n_rows)  # room for the two title lines [figure fraction]
    outer = fig.add_gridspec(2, 1, height_ratios=[2.4, 1.2 * n_rows], hspace=0.12, top=top)
    _metric_bars(fig, outer[0].subgridspec(1, len(FIGURE_METRICS), wspace=0.3), table)
    frames = outer[1].subgridspec(n_rows, n_cols, wspace=0.05, hspace=0.3)
    for r, key in enumerate(keys):
        mine = [e for e in examples if (e["flier"], e["group"]) == key]
        for c, example in enumerate(mine):
            for p, name in enumerate(("RGB", "true", "predicted")):
                ax = fig.add_subplot(frames[r, 3 * c + p])
                _draw_example(ax, example, name)
                ax.set_title(f"{key[1]}, {key[0]}: {name}" if p == 0 else name, fontsize=7)
    fig.suptitle(
        "Perception by scene group. Grids: proximity 1 - min(d, 20 m) / 20 m, black far, white "
        "touching; red: false-far cells (near, predicted >= 1.5 x as deep).\nExamples: the frame "
        "with the most false-far cells, then typical frames (by number of near cells).",
        fontsize=9,
        x=0.01,
        y=1.0 - 0.1 / (2.4 + 1.2 * n_rows),
        ha="left",
        va="top",
    )
    return fig


FIGURE_METRICS = (
    ("r2", "R² of the proximity"),
    ("near_mae", "MAE on near cells"),
    ("false_far", "false-far rate (near cells)"),
    ("thin_false_far", "false-far rate (thin cells)"),
    ("false_near", "false-near rate (far cells)"),
)
R2_FLOOR = -1.0  # the R² axis stops here; a lower bar is labelled with its value


def _metric_bars(fig: Any, spec: Any, table: pd.DataFrame) -> None:
    groups = list(dict.fromkeys(table["group"]))
    fliers = list(dict.fromkeys(table["flier"]))
    width = 0.8 / len(fliers)
    for j, (column, title) in enumerate(FIGURE_METRICS):
        ax = fig.add_subplot(spec[j])
        for f, flier in enumerate(fliers):
            values = table[table["flier"] == flier].set_index("group")[column].reindex(groups)
            x = np.arange(len(groups)) + (f - (len(fliers) - 1) / 2) * width
            shown = values.to_numpy(float)
            if column == "r2":
                for xi, v in zip(x, shown, strict=True):
                    if v < R2_FLOOR:
                        ax.text(xi, R2_FLOOR, f"{v:.1f}", rotation=90, fontsize=6, ha="center",
                                va="bottom")  # fmt: skip
                shown = np.maximum(shown, R2_FLOOR)
            errors = None
            if column == "false_far":
                mine = table[table["flier"] == flier].set_index("group").reindex(groups)
                errors = [shown - mine["false_far_lo"], mine["false_far_hi"] - shown]
            ax.bar(x, shown, width, yerr=errors, capsize=2, label=flier)
        if column == "r2":
            ax.set_ylim(R2_FLOOR, 1.0)
        style_group_axis(ax, groups, title, fontsize=8)
    handles, labels = ax.get_legend_handles_labels()
    fig.legend(handles, labels, loc="upper right", ncol=len(fliers), fontsize=8, title="flier")


def style_group_axis(ax: Any, groups: Sequence[str], title: str, fontsize: int) -> None:
    """The look of a panel of bars by scene group: a zero line, the groups as ticks, the title,
    a light grid along y (tick labels one point smaller than the title)."""
    ax.axhline(0.0, color="k", lw=0.6)
    ax.set_xticks(np.arange(len(groups)), groups)
    ax.set_title(title, fontsize=fontsize)
    ax.tick_params(labelsize=fontsize - 1)
    ax.grid(axis="y", alpha=0.3)


def _draw_example(ax: Any, example: dict[str, Any], panel: str) -> None:
    from matplotlib.patches import Rectangle

    ax.set_axis_off()
    if panel == "RGB":
        ax.imshow(example["image"])
        return
    grid = example["true"] if panel == "true" else example["pred"]
    ax.imshow(grid, vmin=0.0, vmax=1.0, cmap="magma", interpolation="nearest")
    if panel == "predicted":
        for i, j in zip(*np.nonzero(example["false_far"]), strict=True):
            ax.add_patch(Rectangle((j - 0.5, i - 0.5), 1, 1, fill=False, ec="red", lw=0.8))


# --- Command line ----------------------------------------------------------------------------

DEFAULT_OUT = Path("runs") / "perception"


def parser() -> argparse.ArgumentParser:
    """The command line of `python -m mavca.perception`."""
    p = argparse.ArgumentParser(
        prog="python -m mavca.perception",
        description="Score a frozen depth encoder against the true proximity grid, by scene "
        "group, on frames flown in fresh scenes.",
        epilog="example: python -m mavca.perception --policy data/models/cpu/policy.zip "
        "--fliers perturbed policy --out data/perception/cpu --figure figures/cpu/perception.png",
    )
    source = p.add_mutually_exclusive_group(required=True)
    source.add_argument("--policy", help="a saved SB3 policy (.zip) with a frozen DepthEncoder")
    source.add_argument("--encoder", help="an encoder file of mavca.policy.save_depth_encoder")
    p.add_argument(
        "--groups",
        nargs="+",
        default=list(GROUPS),
        choices=GROUPS,
        metavar="GROUP",
        help=f"scene groups, of {', '.join(GROUPS)} (default: all)",
    )
    p.add_argument(
        "--fliers",
        nargs="+",
        default=["perturbed"],
        choices=FLIERS,
        metavar="FLIER",
        help="who flies the frames: perturbed (APF-CATF or tracking, AR(1) jerk "
        "noise) and/or policy (needs --policy) (default: perturbed)",
    )
    p.add_argument("--frames", type=int, default=400, help="frames per group (default 400)")
    p.add_argument("--scenes", type=int, default=20, help="fresh scenes per group (default 20)")
    p.add_argument(
        "--steps-per-scene",
        type=int,
        default=STEPS_PER_SCENE,
        help=f"steps flown per scene, frames drawn from them ({STEPS_PER_SCENE})",
    )
    p.add_argument("--seed", type=int, default=0, help="seed of the flights (default 0)")
    p.add_argument(
        "--out",
        default=str(DEFAULT_OUT),
        help=f"folder of perception.csv and perception.md (default {DEFAULT_OUT})",
    )
    p.add_argument("--figure", help="also draw the figure to this PNG")
    p.add_argument("--no-progress", action="store_true", help="no progress lines")
    cli.add_debug_flag(p)
    return p


def main(argv: list[str] | None = None) -> pd.DataFrame:
    """Parse argv, run the benchmark, write the tables (and the figure); returns the table."""
    import torch as th

    args = parser().parse_args(argv)
    for name in ("frames", "scenes", "steps_per_scene"):
        if getattr(args, name) < 1:
            flag = "--" + name.replace("_", "-")
            raise ValueError(f"{flag} must be an integer >= 1, got {getattr(args, name)}")
    if "policy" in args.fliers and not args.policy:
        raise ValueError("--fliers policy flies the shipped policy: give --policy, not --encoder")
    th.set_num_threads(1)
    model = None
    if args.policy:
        from mavca.evaluation import load_policy, policy_fingerprint
        from mavca.policy import policy_encoder

        model = load_policy(args.policy)
        encoder = policy_encoder(model)
        source = f"the encoder of `{args.policy}` (weights {policy_fingerprint(model)})"
    else:
        from mavca.policy import load_depth_encoder

        encoder, source = load_depth_encoder(args.encoder).eval(), f"`{args.encoder}`"
    table, examples = benchmark(
        encoder,
        args.groups,
        args.fliers,
        args.frames,
        args.scenes,
        args.seed,
        args.steps_per_scene,
        model,
        progress=not args.no_progress,
    )
    csv_path, md_path = write_tables(table, args.out, source)
    if args.figure:
        from mavca.figures import save

        save(figure(table, examples), args.figure)
    print(markdown_table(table), end="")
    print(f"tables in {csv_path}, {md_path}" + (f"; figure {args.figure}" if args.figure else ""))
    return table


def run(argv: list[str] | None = None) -> int:
    """The entry point: `main` with mavca.cli's one-line errors; returns the exit status."""
    return cli.run(main, sys.argv[1:] if argv is None else argv, "mavca.perception")


if __name__ == "__main__":
    sys.exit(run())
