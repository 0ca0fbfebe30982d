"""Training curves of the actor's refit (`mavca.adapt`): held-out SR against labelled env steps.

Every DAgger round of a run keeps the actor it fitted (`actor_K.pt`). This flies each of them,
put back into the policy the run started from (`mavca.adapt.round_policy`), on held-out
training-like corridors (`held_out_check.py`'s worlds and trial seeds: never TL/TU/FP/PG), one
noisy trial per corridor and speed. `--union A B` also draws the curve of the union route: one
fit on rounds 0..k of runs A and B for each k (`adapt --rounds 0 --demo-steps 0 --with ...`),
whose last point is the union that was shipped. The policy the runs started from is the point
at 0 steps of every curve.

    python benchmarks/adapt_curves.py BEFORE.zip --run randomized=runs/adapt/r \\
        --run plain=runs/adapt/p --union randomized plain --seed 2 --worlds 30 \\
        --out data/experiments/adapt/seed_2/curves.csv --figure figures/cpu/adapt_curves.png \\
        --tensorboard data/experiments/adapt/seed_2/tensorboard

Each point is written to the CSV (atomically) as soon as it is flown, and a rerun skips the
points already there, so an interrupted run resumes. The policies and union fits stay in
`--work`.
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import os
import shutil
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
from held_out_check import trial  # benchmarks/held_out_check.py, beside this script

from mavca import paper
from mavca.adapt import adapt, round_policy
from mavca.atomic import write_atomic

FIELDS = ("route", "round", "samples", "speed", "successes", "worlds", "sr")


def run_rounds(folder: Path) -> list[tuple[int, int, Path]]:
    """(round, cumulative labelled steps, actor file) of each round of an adapt run."""
    report = json.loads((folder / "adapt.json").read_text())
    return [(r["round"], r["samples"], folder / f"actor_{r['round']}.pt") for r in report["rounds"]]


def union_prefixes(runs: list[Path]) -> list[list[Path]]:
    """Round files of rounds 0..k of every run, for each k up to the longest run's last."""
    files = [sorted(f.glob("round_*.npz"), key=lambda p: int(p.stem.split("_")[1])) for f in runs]
    return [[p for run in files for p in run[: k + 1]] for k in range(max(map(len, files)))]


def points(args: argparse.Namespace) -> list[tuple[str, int, int, Path]]:
    """(route, round, labelled steps, policy file) of every point, making the policies."""
    work = Path(args.work)
    work.mkdir(parents=True, exist_ok=True)
    runs = dict(spec.split("=", 1) for spec in args.run)
    out = [("before", -1, 0, Path(args.before))]
    for name, folder in runs.items():
        for r, samples, actor in run_rounds(Path(folder)):
            policy = work / f"{name}_{r}.zip"
            if not policy.exists():
                round_policy(args.before, actor, policy)
            out.append((name, r, samples, policy))
    if args.union:
        unknown = [n for n in args.union if n not in runs]
        if unknown:
            raise ValueError(f"--union names {unknown}, not among the --run names {list(runs)}")
        name = "union"
        for k, files in enumerate(union_prefixes([Path(runs[n]) for n in args.union])):
            folder = work / f"union_{k}"
            if not (folder / "policy.zip").exists():
                adapt(args.before, folder, rounds=0, demo_steps=0, seed=args.seed, extra=files)
            samples = run_rounds(folder)[-1][1]  # the fit's own count of its labelled steps
            out.append((name, k, samples, folder / "policy.zip"))
    return out


def read_rows(path: Path) -> list[dict]:
    if not path.exists():
        return []
    with path.open() as f:
        return list(csv.DictReader(f))


def write_rows(path: Path, rows: list[dict]) -> None:
    buf = io.StringIO()
    writer = csv.DictWriter(buf, FIELDS)
    writer.writeheader()
    writer.writerows(rows)
    write_atomic(path, buf.getvalue())


def fly(args: argparse.Namespace) -> list[dict]:
    """Fly every point not yet in the CSV; returns all rows."""
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    rows = read_rows(out)
    done = {(r["route"], int(r["round"]), float(r["speed"])) for r in rows}
    with ProcessPoolExecutor(args.workers) as pool:
        for route, rnd, samples, policy in points(args):
            for v_d in args.speeds:
                if (route, rnd, v_d) in done:
                    continue
                t0 = time.time()
                jobs = [(str(policy), "train", k, v_d) for k in range(args.worlds)]
                ok = sum(success for success, _ in pool.map(trial, jobs))
                rows.append(
                    dict(
                        route=route,
                        round=rnd,
                        samples=samples,
                        speed=v_d,
                        successes=ok,
                        worlds=args.worlds,
                        sr=round(ok / args.worlds, 4),
                    )
                )
                write_rows(out, rows)
                print(
                    f"{route} round {rnd} ({samples} steps) {v_d} m/s: SR {ok}/{args.worlds}, "
                    f"{time.time() - t0:.0f} s",
                    flush=True,
                )
    return rows


def before_sr(rows: list[dict]) -> dict[float, float]:
    """{speed: SR} of the policy the runs started from."""
    return {float(r["speed"]): float(r["sr"]) for r in rows if r["route"] == "before"}


def curves(rows: list[dict]) -> dict[tuple[str, float], list[tuple[int, float]]]:
    """{(route, speed): [(steps, SR), ...]} sorted by steps, each starting at 'before'."""
    before = before_sr(rows)
    out: dict = {}
    for r in rows:
        if r["route"] != "before":
            out.setdefault((r["route"], float(r["speed"])), []).append(
                (int(r["samples"]), float(r["sr"]))
            )
    for (_, v), pts in out.items():
        pts.sort()
        if v in before:
            pts.insert(0, (0, before[v]))
    return out


def plot(rows: list[dict], path: Path, worlds: int) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from mavca.figures import save

    data = curves(rows)
    speeds = sorted({v for _, v in data})
    routes = list(dict.fromkeys(r for r, _ in data))
    fig, axes = plt.subplots(1, len(speeds), figsize=(4 * len(speeds), 3.4), sharey=True)
    before = before_sr(rows)
    for ax, v in zip(np.atleast_1d(axes), speeds, strict=True):
        if v in before:
            ax.axhline(before[v], ls=":", color="grey", label="before the refit")
        for route in routes:
            pts = data.get((route, v), [])
            if pts:
                x, y = zip(*pts, strict=True)
                ax.plot(np.array(x) / 1000, y, marker="o", label=route)
        ax.set_title(f"{v:g} m/s")
        ax.set_xlabel("labelled env steps (thousands)")
        ax.set_ylim(0, 1)
        ax.grid(alpha=0.3)
    np.atleast_1d(axes)[0].set_ylabel(f"SR, {worlds} held-out corridors")
    np.atleast_1d(axes)[0].legend(loc="lower right", fontsize=8)
    fig.suptitle("The actor refitted to its encoder (mavca.adapt): held-out SR by DAgger round")
    fig.tight_layout()
    save(fig, str(path))
    plt.close(fig)


def tensorboard(rows: list[dict], folder: Path) -> None:
    """One TensorBoard run per route (scalar held_out_sr/<speed>, step = labelled env steps),
    written afresh from the rows."""
    from torch.utils.tensorboard import SummaryWriter

    folder.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(dir=folder.parent, prefix=".tb_"))
    os.chmod(tmp, 0o755)
    for (route, v), pts in curves(rows).items():
        writer = SummaryWriter(str(tmp / route))
        for steps, sr in pts:
            writer.add_scalar(f"held_out_sr/{v:g}_m_s", sr, steps)
        writer.close()
    if folder.exists():
        shutil.rmtree(folder)
    tmp.replace(folder)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("before", help="the policy the runs started from")
    parser.add_argument("--run", action="append", default=[], help="NAME=FOLDER of an adapt run")
    parser.add_argument("--union", nargs="+", default=[], help="run names whose union to draw")
    parser.add_argument("--seed", type=int, default=0, help="the union fit's seed (adapt --seed)")
    parser.add_argument("--worlds", type=int, default=30)
    parser.add_argument("--speeds", type=float, nargs="+", default=list(paper.EVAL_SPEEDS))
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--work", default="runs/adapt_curves")
    parser.add_argument("--out", required=True, help="CSV of the points")
    parser.add_argument("--figure", default=None)
    parser.add_argument("--tensorboard", default=None, help="folder of the TensorBoard runs")
    args = parser.parse_args()
    if not args.run:
        parser.error("give at least one --run NAME=FOLDER")
    rows = fly(args)
    if args.figure:
        plot(rows, Path(args.figure), args.worlds)
    if args.tensorboard:
        tensorboard(rows, Path(args.tensorboard))


if __name__ == "__main__":
    main()
