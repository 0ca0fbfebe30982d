"""The held-out rule and the outdoor successes' height, read from `held_out_check.py` logs.

A route is chosen by the groups' mean SR over the three speeds, weighted 4 / 4 / 1 / 1 for
training-like corridors, TU-like, FP-like and PG-like scenes (as Table I weights its groups;
docs/experiments.md, "The held-out rule"). Outdoors a success can be a flight over the obstacles,
so beside the rule this prints the FP- and PG-like successes' mean height above the line (e_z),
pooled over both groups and the speeds (weighted by successes, the height guard declared on
2026-12-21) and per group: pooled, a route whose successes shift towards the pitches (2-3 m up)
from the playgrounds (1-1.5 m) reads higher without climbing.

    python benchmarks/held_out_check.py P.zip --worlds 60 --first 180 > P.log
    for g in tu fp pg; do python benchmarks/held_out_check.py P.zip --worlds 40 --first 60 \
        --group $g >> P.log; done
    python benchmarks/held_out_rule.py P.log [NAME=Q.log ...] [--figure heights.png]

Each log holds one policy's lines (all four groups, each at the same three speeds); a log that
lacks a group is reported incomplete, with no rule. `teacher_check.py` logs read the same way
(the expert's lines). `--figure` draws, per group, each log's SR (mean over the speeds) above
its successes' mean height: a gain that comes with a climb shows as both bars rising.
"""

from __future__ import annotations

import argparse
import re
from pathlib import Path

WEIGHTS = {"train": 4, "tu": 4, "fp": 1, "pg": 1}
GROUP_NAMES = {"train": "corridors", "tu": "TU-like", "fp": "FP-like", "pg": "PG-like"}
LINE = re.compile(
    r"(?P<group>train|tu|fp|pg|hb) (?P<speed>[\d.]+) m/s: SR [\d.]+ \((?P<k>\d+)/(?P<n>\d+)\)"
    r".*?successes' mean e_z (?P<ez>[+-][\d.]+|-)"
)


# per group, the (speed, successes, trials, successes' mean e_z or None) of every line
Rows = dict[str, list[tuple[float, int, int, float | None]]]


def read_log(text: str) -> Rows:
    """The rows of every held_out_check / teacher_check line in a log."""
    rows: Rows = {}
    for m in LINE.finditer(text):
        ez = None if m["ez"] == "-" else float(m["ez"])
        rows.setdefault(m["group"], []).append((float(m["speed"]), int(m["k"]), int(m["n"]), ez))
    return rows


def group_sr(rows: Rows, group: str) -> float:
    """A group's SR averaged over its speeds."""
    return sum(k / n for _, k, n, _ in rows[group]) / len(rows[group])


def rule(rows: Rows) -> float:
    """The 4 / 4 / 1 / 1 weighted mean of the groups' SR averaged over their speeds."""
    missing = [g for g in WEIGHTS if g not in rows]
    if missing:
        raise ValueError(f"no lines for group(s) {', '.join(missing)}")
    return sum(WEIGHTS[g] * group_sr(rows, g) for g in WEIGHTS) / sum(WEIGHTS.values())


def success_height(rows: Rows, groups: tuple[str, ...]) -> float | None:
    """Successes' mean e_z over `groups` and speeds, each line weighted by its successes."""
    pairs = [(k, ez) for g in groups for _, k, _, ez in rows.get(g, []) if ez is not None]
    total = sum(k for k, _ in pairs)
    return sum(k * ez for k, ez in pairs) / total if total else None


def plot(named: list[tuple[str, Rows]], path: str | Path) -> None:
    """Per group, each log's SR (mean over speeds) and its successes' mean e_z, as bars."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    groups = [g for g in WEIGHTS if any(g in rows for _, rows in named)]
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(7, 5), sharex=True)
    width = 0.8 / len(named)
    for i, (name, rows) in enumerate(named):
        x = np.arange(len(groups)) + (i - (len(named) - 1) / 2) * width
        sr = [group_sr(rows, g) if g in rows else np.nan for g in groups]
        ez = [success_height(rows, (g,)) for g in groups]
        top.bar(x, sr, width, label=name)
        bottom.bar(x, [np.nan if e is None else e for e in ez], width)
    top.set(ylabel="SR (mean over speeds)", ylim=(0, 1.05))
    top.legend(fontsize=7, ncol=3, loc="lower center", bbox_to_anchor=(0.5, 1.0))
    bottom.set(ylabel="successes' mean e_z [m]")
    bottom.set_xticks(range(len(groups)), [GROUP_NAMES[g] for g in groups])
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120, bbox_inches="tight")
    plt.close(fig)


def _fmt(height: float | None) -> str:
    return "-" if height is None else f"{height:+.2f} m"


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("logs", nargs="+", help="held_out_check.py logs, one a policy: [NAME=]PATH")
    parser.add_argument("--figure", help="write the SR and height bars here (.png)")
    args = parser.parse_args(argv)
    named = []
    for given in args.logs:
        name, _, path = given.rpartition("=")
        path = Path(path)
        rows = read_log(path.read_text())
        named.append((name or path.stem, rows))
        rates = " | ".join(
            f"{g} " + " / ".join(f"{k / n:.2f}" for _, k, n, _ in rows[g]) for g in rows
        )
        try:
            value = f"rule {rule(rows):.3f}"
        except ValueError as err:
            value = f"incomplete ({err})"
        heights = ", ".join(
            f"{label} {_fmt(success_height(rows, groups))}"
            for label, groups in (("outdoor", ("fp", "pg")), ("fp", ("fp",)), ("pg", ("pg",)))
        )
        print(f"{path}: {rates} | {value} | successes' e_z: {heights}")
    if args.figure:
        plot(named, args.figure)


if __name__ == "__main__":
    main()
