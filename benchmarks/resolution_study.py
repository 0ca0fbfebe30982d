"""Issue #34's resolution study: the depth encoder at 36x64, 72x128 and 144x256, its transfer
by scene group against its cost.

    python benchmarks/resolution_study.py --frames 10000 --epochs 8 --scenes 10 \\
        --group-frames 200 --steps-per-scene 150

1. Training frames: the cpu profile's randomized collection (`pretrain.randomize` =
   mavca/profiles/randomize.yaml), flown at 36x64, every frame drawn at the three sizes from
   one camera pose and look (`mavca.resolution.collect_view_frames`); the proximity targets
   come from the 144x256 depth, the same for every variant.
2. Fits, from scratch, same seed and epochs: one encoder per size (`variant_profile`: one more
   stride-2 layer per doubling) and "36x64-area", the 36x64 encoder fitted on the 144x256
   frames area-averaged down (`area_downsample`) instead of the env's own 36x64 renders.
3. Benchmark: `mavca.perception`'s scenes and "perturbed" flights of each group (flown at
   36x64, `collect_group_views`), every frame drawn at the three sizes; each encoder is scored
   on its own size's frames against the grid of the 144x256 depth (and the 36x64 encoder also
   against the benchmark's own 36x64 truth). Metrics and scene intervals: mavca.perception's.
4. Cost: encoder forward ms/frame (batch 1, one thread), env steps/s of mavca/Teleop-v0 at
   each size (scenario TL1, no depth) and the fit's CPU seconds.

Writes resolution.csv and resolution.md to --out and the figure to --figure, atomically.
Frames and encoders are kept in --work, so a rerun with the same arguments resumes; --replot
only redraws the markdown and figure from resolution.csv.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import time
import warnings
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
import torch as th  # noqa: E402

from mavca import perception, pretrain, randomization, resolution  # noqa: E402
from mavca.atomic import atomic_open, atomic_path, write_atomic  # noqa: E402
from mavca.figures import save  # noqa: E402
from mavca.policy import DepthEncoder, load_depth_encoder, save_depth_encoder, to_nchw  # noqa: E402
from mavca.profiles import Profile, with_changes  # noqa: E402

AREA = "-area"  # suffix of the variant fitted on area-downsampled frames


# --- Stages ----------------------------------------------------------------------------------


def study_profile(args: argparse.Namespace) -> Profile:
    """The base profile: --profile with randomize.yaml's pretrain.randomize, --frames, --epochs."""
    settings = dataclasses.asdict(randomization.load_settings())
    changes = {"randomize": settings, "n_frames": args.frames, "epochs": args.epochs}
    return with_changes(args.profile, pretrain=changes)


def training_frames(profile: Profile, sizes: list, work: Path) -> tuple[dict, np.ndarray, float]:
    """({size: images}, targets, CPU seconds) of the training frames, cached in work."""
    meta_path = work / "frames.json"
    meta = {"n_frames": profile.pretrain.n_frames, "seed": profile.pretrain.seed,
            "sizes": [list(s) for s in sizes]}  # fmt: skip
    if meta_path.is_file() and json.loads(meta_path.read_text())["key"] == meta:
        seconds = json.loads(meta_path.read_text())["cpu_s"]
        images = {s: np.load(work / f"images_{resolution.size_name(s)}.npy") for s in sizes}
        return images, np.load(work / "targets.npy"), seconds
    c0 = time.process_time()
    images, targets = resolution.collect_view_frames(
        profile, sizes, profile.pretrain.n_frames, profile.pretrain.seed, progress=True
    )
    seconds = time.process_time() - c0
    for size, array in images.items():
        _save_npy(work / f"images_{resolution.size_name(size)}.npy", array)
    _save_npy(work / "targets.npy", targets)
    write_atomic(meta_path, json.dumps({"key": meta, "cpu_s": round(seconds, 1)}))
    return images, targets, seconds


def fit_variant(
    name: str, profile: Profile, images: np.ndarray, targets: np.ndarray, work: Path
) -> tuple[DepthEncoder, dict]:
    """The variant's encoder and fit report (val R^2, CPU seconds), fitted once and cached.
    Weights are channels-last during the fit (30 % faster on one thread; the same
    model, float rounding aside)."""
    path, report_path = work / f"encoder_{name}.pt", work / f"encoder_{name}.json"
    key = {
        "n_frames": len(images),
        "epochs": profile.pretrain.epochs,
        "seed": profile.pretrain.seed,
    }
    if path.is_file() and report_path.is_file():
        report = json.loads(report_path.read_text())
        if report.get("key") == key:
            return load_depth_encoder(path).eval(), report
    th.manual_seed(profile.pretrain.seed)  # as fit_depth_encoder seeds its own new encoder
    encoder = pretrain.build_encoder(profile).to(memory_format=th.channels_last)
    c0 = time.process_time()
    encoder, report = pretrain.fit_depth_encoder(images, targets, profile, encoder=encoder)
    report.update(cpu_s=round(time.process_time() - c0, 1), key=key)
    encoder = encoder.to(memory_format=th.contiguous_format)
    save_depth_encoder(encoder, path, grid=list(profile.pretrain.grid))
    write_atomic(report_path, json.dumps(report, indent=1))
    return encoder, report


def group_frames(group: str, args: argparse.Namespace, sizes: list, grid: tuple) -> dict:
    """`collect_group_views` of a group at the study's settings, cached in args.work."""
    path = Path(args.work) / f"group_{group}_{args.seed}_{args.scenes}_{args.group_frames}_" \
        f"{args.steps_per_scene}.npz"  # fmt: skip
    if path.is_file():
        data = np.load(path)
        views = {s: data[f"views_{resolution.size_name(s)}"] for s in sizes}
        return {"views": views, **{k: data[k] for k in ("true", "true_own", "scene")}}
    data = resolution.collect_group_views(
        group, args.group_frames, args.scenes, sizes[0], sizes, grid, args.seed,
        args.steps_per_scene,
    )  # fmt: skip
    arrays = {f"views_{resolution.size_name(s)}": v for s, v in data["views"].items()}
    with atomic_path(path) as tmp:
        np.savez(tmp, **arrays, **{k: data[k] for k in ("true", "true_own", "scene")})
    return data


def scores(pred: np.ndarray, true: np.ndarray, scene: np.ndarray, seed: int) -> dict:
    """grid_metrics, with 95 % scene intervals of the false-far rates (near and thin cells)."""
    lo, hi = perception.scene_interval(pred, true, scene, seed=seed)
    with warnings.catch_warnings():  # a resample without thin cells gives NaN, left out
        warnings.simplefilter("ignore", RuntimeWarning)
        thin_lo, thin_hi = perception.scene_interval(pred, true, scene, thin_false_far, seed=seed)
    return perception.grid_metrics(pred, true) | {
        "false_far_lo": lo, "false_far_hi": hi,
        "thin_false_far_lo": thin_lo, "thin_false_far_hi": thin_hi,
    }  # fmt: skip


def thin_false_far(pred: np.ndarray, true: np.ndarray) -> float:
    """The false-far rate of the thin cells of (N, rows, cols) grids."""
    return perception.false_far_rate(pred, true, perception.thin_cells(true))


# --- Cost ------------------------------------------------------------------------------------


def forward_ms(encoder: DepthEncoder, reps: int) -> float:
    """Median CPU ms of one forward pass of one frame (uint8 HWC, as the policy gets it)."""
    image = th.zeros((1, *encoder.image_hw, 3), dtype=th.uint8)
    times = []
    with th.no_grad():
        for _ in range(reps + 5):
            c0 = time.process_time()
            encoder(to_nchw(image, False))
            times.append(time.process_time() - c0)
    return 1e3 * float(np.median(times[5:]))


def env_steps_per_s(size: tuple[int, int], steps: int) -> float:
    """Steps per CPU second of mavca/Teleop-v0 at this image size (TL1, no depth), flown by
    env_speed.py's smooth random policy; resets included."""
    env = gym.make("mavca/Teleop-v0", scenario="TL1", image_size=size)
    env.reset(seed=0)
    rng, action = np.random.default_rng(0), np.zeros(3)
    c0 = time.process_time()
    for _ in range(steps):
        action = np.clip(0.8 * action + 0.2 * rng.uniform(-1, 1, 3), -1, 1)
        action[0] = 0.3
        _, _, terminated, truncated, _ = env.step(action.astype(np.float32))
        if terminated or truncated:
            env.reset()
    seconds = time.process_time() - c0
    env.close()
    return steps / seconds


# --- Output ----------------------------------------------------------------------------------


def _interval(row: pd.Series, key: str) -> str:
    return f"{row[key]:.3f} [{row[key + '_lo']:.3f}, {row[key + '_hi']:.3f}]"


def markdown(table: pd.DataFrame, args: argparse.Namespace) -> str:
    """The transfer table, the cost table and the 36x64 encoder against its own truth."""
    main = table[~table.own_truth]
    lines = [
        f"Resolution study (`benchmarks/resolution_study.py --frames {args.frames} --epochs "
        f"{args.epochs} --scenes {args.scenes} --group-frames {args.group_frames} "
        f"--steps-per-scene {args.steps_per_scene} --seed {args.seed}`). Truth: the grid of the "
        "144x256 depth of each frame. In brackets: 95 % intervals, whole scenes resampled.\n",
        "| variant | group | R² | near MAE | false-far | thin cells | thin false-far | "
        "false-near |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for _, r in main.iterrows():
        lines.append(
            f"| {r.variant} | {r.group} | {r.r2:.3f} | {r.near_mae:.3f} | "
            f"{_interval(r, 'false_far')} | {r.thin_cells} | {_interval(r, 'thin_false_far')} | "
            f"{r.false_near:.3f} |"
        )
    lines += [
        "",
        "| variant | image | strides | val R² | fit CPU s | forward ms/frame | env steps/s |",
        "|---|---|---|---|---|---|---|",
    ]
    for _, r in main.drop_duplicates("variant").iterrows():
        lines.append(
            f"| {r.variant} | {r.image} | {r.strides} | {r.val_r2:.3f} | {r.fit_cpu_s:.0f} | "
            f"{r.forward_ms:.2f} | {r.env_steps_s:.0f} |"
        )
    own = table[table.own_truth]
    if len(own):
        lines += [
            "",
            f"The {own.variant.iloc[0]} encoder against the truth of its own "
            f"{own.truth.iloc[0]} depth (the perception benchmark's) and of the "
            f"{main.truth.iloc[0]} depth:",
            "",
            "| group | truth | near cells | thin cells | false-far | thin false-far |",
            "|---|---|---|---|---|---|",
        ]
        ref = main[main.variant == own.variant.iloc[0]]
        for (_, a), (_, b) in zip(own.iterrows(), ref.iterrows(), strict=True):
            for r in (a, b):
                lines.append(
                    f"| {r.group} | {r.truth} | {r.near_cells} | {r.thin_cells} | "
                    f"{r.false_far:.3f} | {r.thin_false_far:.3f} |"
                )
    return "\n".join(lines) + "\n"


FIGURE_METRICS = (
    ("r2", "R² of the proximity", None),
    ("false_far", "false-far rate (near cells)", "false_far"),
    ("thin_false_far", "false-far rate (thin cells)", "thin_false_far"),
    ("false_near", "false-near rate (far cells)", None),
)
FIGURE_COSTS = (
    ("fit_cpu_s", "fit, CPU s"),
    ("forward_ms", "encoder forward, ms/frame"),
    ("env_steps_s", "env steps/s (TL1, no depth)"),
)


def figure(table: pd.DataFrame):  # noqa: ANN201 (Figure)
    """Top: the metrics by group, one bar per variant (95 % scene intervals on the false-far
    rates). Bottom: the cost of each variant."""
    import matplotlib.pyplot as plt

    main = table[~table.own_truth]
    variants, groups = list(dict.fromkeys(main.variant)), list(dict.fromkeys(main.group))
    fig = plt.figure(figsize=(16, 6.6))
    spec = fig.add_gridspec(2, 4, height_ratios=[1.25, 1.0], hspace=0.45, wspace=0.28)
    width = 0.8 / len(variants)
    colours = plt.get_cmap("viridis")(np.linspace(0.1, 0.85, len(variants)))
    for j, (column, title, interval) in enumerate(FIGURE_METRICS):
        ax = fig.add_subplot(spec[0, j])
        for v, variant in enumerate(variants):
            rows = main[main.variant == variant].set_index("group").reindex(groups)
            x = np.arange(len(groups)) + (v - (len(variants) - 1) / 2) * width
            shown = rows[column].to_numpy(float)
            errors = None
            if interval is not None:
                errors = [shown - rows[f"{interval}_lo"], rows[f"{interval}_hi"] - shown]
            if column == "r2":
                for xi, value in zip(x, shown, strict=True):
                    if value < perception.R2_FLOOR:
                        ax.text(xi, perception.R2_FLOOR, f"{value:.1f}", rotation=90,
                                fontsize=6, ha="center", va="bottom")  # fmt: skip
                shown = np.maximum(shown, perception.R2_FLOOR)
            ax.bar(x, shown, width, yerr=errors, capsize=1.5, label=variant, color=colours[v])
        if column == "r2":
            lowest = np.nanmin(main[column].to_numpy(float))
            ax.set_ylim(max(perception.R2_FLOOR, min(0.0, lowest)), 1.0)
        perception.style_group_axis(ax, groups, title, fontsize=9)
    handles, labels = ax.get_legend_handles_labels()
    costs = main.drop_duplicates("variant").set_index("variant").reindex(variants)
    for j, (column, title) in enumerate(FIGURE_COSTS):
        ax = fig.add_subplot(spec[1, j])
        values = costs[column].to_numpy(float)
        ax.bar(np.arange(len(variants)), values, 0.6, color=colours)
        for x, value in enumerate(values):
            label = f"{value:.0f}" if value >= 100 else f"{value:.3g}"
            ax.text(x, value, label, ha="center", va="bottom", fontsize=7)
        ax.set_xticks(np.arange(len(variants)), variants, fontsize=7)
        ax.set_title(title, fontsize=9)
        ax.tick_params(labelsize=8)
        ax.set_ylim(0, 1.15 * np.nanmax(values))
        ax.grid(axis="y", alpha=0.3)
    ax = fig.add_subplot(spec[1, 3])
    ax.set_axis_off()
    ax.text(0.0, 1.0, _caption(main), fontsize=8, va="top", ha="left", transform=ax.transAxes)
    ax.legend(handles, labels, loc="lower left", ncol=2, fontsize=8, title="encoder (input size)",
              title_fontsize=8)  # fmt: skip
    fig.suptitle(
        "Depth encoder by input size: transfer by scene group (truth: the 144x256 depth's grid) "
        "and cost. 36x64-area: fitted on 144x256 frames area-averaged to 36x64.",
        fontsize=10, x=0.01, ha="left",
    )  # fmt: skip
    return fig


def _caption(main: pd.DataFrame) -> str:
    r = main.iloc[0]
    return (
        f"{r.train_frames} randomized training frames\n(the same poses at every size),"
        f" {r.epochs} epochs,\nfrom scratch, seed 0.\n{r.scenes} fresh scenes per group,"
        f" {r.frames} frames\n(perception.py's perturbed flights).\nCPU times on one thread."
    )


# --- Command line ----------------------------------------------------------------------------


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--profile", default="cpu", help="base profile (default: cpu)")
    p.add_argument("--frames", type=int, default=10000, help="training frames (10000)")
    p.add_argument("--epochs", type=int, default=8, help="epochs of every fit (8)")
    p.add_argument("--scenes", type=int, default=10, help="fresh scenes per group (10)")
    p.add_argument("--group-frames", type=int, default=200, help="frames per group (200)")
    p.add_argument("--steps-per-scene", type=int, default=150, help="steps flown per scene (150)")
    p.add_argument("--groups", nargs="+", default=list(perception.GROUPS),
                   choices=perception.GROUPS, metavar="GROUP")  # fmt: skip
    p.add_argument("--seed", type=int, default=0, help="seed of the benchmark's flights (0)")
    p.add_argument("--speed-steps", type=int, default=300, help="env steps timed per size")
    p.add_argument("--forward-reps", type=int, default=200, help="forward passes timed")
    p.add_argument("--work", default="runs/resolution_study", help="frames and encoders")
    p.add_argument("--out", default="data/perception/cpu", help="resolution.csv and .md")
    p.add_argument("--figure", default="figures/cpu/perception_resolution.png")
    p.add_argument("--replot", action="store_true", help="only redraw from --out's resolution.csv")
    args = p.parse_args(argv)
    for name in ("frames", "epochs", "scenes", "group_frames", "steps_per_scene", "speed_steps",
                 "forward_reps"):  # fmt: skip
        if getattr(args, name) < 1:
            flag = "--" + name.replace("_", "-")
            raise ValueError(f"{flag} must be an integer >= 1, got {getattr(args, name)}")
    if args.scenes > args.group_frames:
        raise ValueError(
            f"need --scenes <= --group-frames, got {args.scenes} > {args.group_frames}"
        )
    return args


def main(argv: list[str] | None = None) -> pd.DataFrame:
    """Run the study (or, with --replot, read its table back), write the tables and figure."""
    args = parse_args(argv)
    out = Path(args.out)
    if args.replot:
        table = pd.read_csv(out / "resolution.csv")
    else:
        table = run_study(args)
        with atomic_open(out / "resolution.csv", newline="") as f:
            table.to_csv(f, index=False, float_format="%.4f")
    write_atomic(out / "resolution.md", markdown(table, args))
    save(figure(table), args.figure)
    print(markdown(table, args), end="")
    return table


def run_study(args: argparse.Namespace) -> pd.DataFrame:
    """Stages 1-4 of the module docstring: one row per (variant, group, truth)."""
    th.set_num_threads(1)
    work = Path(args.work)
    work.mkdir(parents=True, exist_ok=True)
    base = study_profile(args)
    sizes = list(resolution.variant_sizes(base))
    images, targets, frames_s = training_frames(base, sizes, work)
    print(
        f"training frames: {len(targets)} at {len(sizes)} sizes, {frames_s:.0f} CPU s", flush=True
    )
    variants = {resolution.size_name(s): (s, images[s]) for s in sizes}
    small = resolution.size_name(sizes[0]) + AREA
    variants[small] = (sizes[0], area_downsampled(images[sizes[-1]], sizes[0]))
    encoders, rows = {}, []
    for name, (size, frames) in variants.items():
        profile = resolution.variant_profile(base, size)
        encoders[name], report = fit_variant(name, profile, frames, targets, work)
        print(f"fit {name}: val R² {report['val_r2']:.3f}, {report['cpu_s']:.0f} CPU s", flush=True)
        cost = {
            "image": resolution.size_name(size),
            "strides": "-".join(map(str, profile.pretrain.strides)),
            "train_frames": args.frames,
            "epochs": args.epochs,
            "val_r2": report["val_r2"],
            "fit_cpu_s": report["cpu_s"],
            "forward_ms": forward_ms(encoders[name], args.forward_reps),
        }
        rows.append({"variant": name, **cost})
    steps_s = {resolution.size_name(s): env_steps_per_s(s, args.speed_steps) for s in sizes}
    print("env steps/s: " + ", ".join(f"{k} {v:.0f}" for k, v in steps_s.items()), flush=True)
    costs = {r["variant"]: r | {"env_steps_s": steps_s[r["image"]]} for r in rows}
    results, truth = [], resolution.size_name(sizes[-1])
    for group in args.groups:
        data = group_frames(group, args, sizes, base.pretrain.grid)
        for name, (size, _) in variants.items():
            pred = perception.predict_grids(encoders[name], data["views"][size])
            head = costs[name] | {"group": group, "truth": truth, "own_truth": False,
                                  "scenes": args.scenes, "frames": len(pred)}  # fmt: skip
            results.append(head | scores(pred, data["true"], data["scene"], args.seed))
            if name == resolution.size_name(sizes[0]):
                own = head | {"truth": name, "own_truth": True}
                results.append(own | scores(pred, data["true_own"], data["scene"], args.seed))
        print(f"benchmark {group}: {len(data['scene'])} frames", flush=True)
    return pd.DataFrame(results)


def area_downsampled(images: np.ndarray, size: tuple[int, int], chunk: int = 500) -> np.ndarray:
    """`resolution.area_downsample` of many frames, a chunk at a time (bounded memory)."""
    parts = [resolution.area_downsample(images[k : k + chunk], size)
             for k in range(0, len(images), chunk)]  # fmt: skip
    return np.concatenate(parts)


def _save_npy(path: Path, array: np.ndarray) -> None:
    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        np.save(f, array)


if __name__ == "__main__":
    main()
