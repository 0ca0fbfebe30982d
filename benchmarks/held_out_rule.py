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
    python benchmarks/held_out_rule.py P.log [Q.log ...]

Each log holds one policy's lines (all four groups, each at the same three speeds); a log that
lacks a group is reported incomplete, with no rule.
"""

from __future__ import annotations

import argparse
import re
from pathlib import Path

WEIGHTS = {"train": 4, "tu": 4, "fp": 1, "pg": 1}
LINE = re.compile(
    r"(?P<group>train|tu|fp|pg|hb) (?P<speed>[\d.]+) m/s: SR [\d.]+ \((?P<k>\d+)/(?P<n>\d+)\)"
    r".*?successes' mean e_z (?P<ez>[+-][\d.]+|-)"
)


def read_log(text: str) -> dict[str, list[tuple[float, int, int, float | None]]]:
    """Per group, the (speed, successes, trials, successes' mean e_z or None) of every line."""
    rows: dict[str, list[tuple[float, int, int, float | None]]] = {}
    for m in LINE.finditer(text):
        ez = None if m["ez"] == "-" else float(m["ez"])
        rows.setdefault(m["group"], []).append((float(m["speed"]), int(m["k"]), int(m["n"]), ez))
    return rows


def rule(rows: dict[str, list[tuple[float, int, int, float | None]]]) -> float:
    """The 4 / 4 / 1 / 1 weighted mean of the groups' SR averaged over their speeds."""
    missing = [g for g in WEIGHTS if g not in rows]
    if missing:
        raise ValueError(f"no lines for group(s) {', '.join(missing)}")
    mean = {g: sum(k / n for _, k, n, _ in rows[g]) / len(rows[g]) for g in WEIGHTS}
    return sum(WEIGHTS[g] * mean[g] for g in WEIGHTS) / sum(WEIGHTS.values())


def success_height(rows: dict, groups: tuple[str, ...]) -> float | None:
    """Successes' mean e_z over `groups` and speeds, each line weighted by its successes."""
    pairs = [(k, ez) for g in groups for _, k, _, ez in rows.get(g, []) if ez is not None]
    total = sum(k for k, _ in pairs)
    return sum(k * ez for k, ez in pairs) / total if total else None


def _fmt(height: float | None) -> str:
    return "-" if height is None else f"{height:+.2f} m"


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("logs", nargs="+", type=Path, help="held_out_check.py logs, one a policy")
    args = parser.parse_args(argv)
    for path in args.logs:
        rows = read_log(path.read_text())
        rates = " | ".join(
            f"{g} " + " / ".join(f"{k / n:.2f}" for _, k, n, _ in rows[g]) for g in rows
        )
        try:
            value = f"rule {rule(rows):.3f}"
        except ValueError as err:
            value = f"incomplete ({err})"
        heights = ", ".join(
            f"{name} {_fmt(success_height(rows, groups))}"
            for name, groups in (("outdoor", ("fp", "pg")), ("fp", ("fp",)), ("pg", ("pg",)))
        )
        print(f"{path}: {rates} | {value} | successes' e_z: {heights}")


if __name__ == "__main__":
    main()
