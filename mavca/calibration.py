"""The scenes' calibration against the paper's APF-CATF: the knobs, the bands and the report.

APF-CATF follows the paper (its gains unchanged) and reads ground-truth depth, so its success
rate measures the scenes rather than a learner. The scene knobs (`KNOBS`) were set so that our
APF-CATF lands near the paper's: the Table I mean within `MEAN_BAND` of the paper's at each
speed, and each group (TL, TU, outdoor) within `GROUP_BAND`. `report` says where it lands;
docs/calibration.md gives the values measured and what was tried.
"""

from __future__ import annotations

import pandas as pd

from mavca import metrics
from mavca.worlds import scenes
from mavca.worlds.scenarios import SCENARIOS

GROUPS = {
    "TL": ("TL1", "TL2", "TL3", "TL4"),
    "TU": ("TU1", "TU2", "TU3", "TU4"),
    "outdoor": ("FP", "PG"),
}
MEAN_BAND = 0.10  # |ours - paper| of the mean SR over the ten scenarios, at most
GROUP_BAND = 0.20  # |ours - paper| of a group's mean SR, at most
METHOD = "apf"


def knobs() -> pd.DataFrame:
    """Every layout knob of the scenes: name, value, unit, meaning (one place each, in scenes)."""
    rows = []
    for style in (scenes.FURNISHED, scenes.BARRIERS):
        rows += [
            (f"{style.name}.barriers", style.barriers, "count", "barriers per corridor"),
            (f"{style.name}.min_walls", style.min_walls, "count", "of which partition walls"),
            (f"{style.name}.n_objects", style.n_objects, "count", "objects per corridor"),
            (f"{style.name}.line_fraction", round(style.line_fraction, 3), "share",
             "objects within 1 m of the line"),
            (f"{style.name}.line_blocks", style.line_blocks, "count",
             "separate blocks of the straight line, at least"),
        ]  # fmt: skip
    rows += [
        ("FP_N_OBJECTS", scenes.FP_N_OBJECTS, "count", "boxes on the pitch"),
        ("FP_LINE_FRACTION", scenes.FP_LINE_FRACTION, "share", "boxes on the line"),
        ("FP_TYPE_WEIGHTS", scenes.FP_TYPE_WEIGHTS, "weights",
         "box, stack, pyramid, barricade"),
        ("FP_SPREAD_Y", scenes.FP_SPREAD_Y, "m", "boxes off the line within |y| <= this"),
        ("PG_LINE_FRACTION", round(scenes.PG_LINE_FRACTION, 3), "share", "pieces on the line"),
    ]  # fmt: skip
    return pd.DataFrame(rows, columns=["knob", "value", "unit", "meaning"])


def group_sr(summary: pd.DataFrame) -> pd.DataFrame:
    """APF-CATF's mean SR per group and speed (rows: TL, TU, outdoor, mean; columns: v_d),
    from a frame with an SR per (method, scenario, v_d): `metrics.summarize` or the paper's."""
    apf = summary[(summary.method == METHOD) & summary.scenario.isin(SCENARIOS)]
    sr = apf.pivot_table(index="scenario", columns="v_d", values="SR")
    rows = {g: sr.loc[[s for s in names if s in sr.index]].mean() for g, names in GROUPS.items()}
    rows["mean"] = sr.mean()
    return pd.DataFrame(rows).T


def report(trials: pd.DataFrame, paper: pd.DataFrame) -> pd.DataFrame:
    """Ours beside the paper's per group and speed, with the band and whether ours is inside.

    `trials`: result rows; `paper`: the paper's Table I (`mavca.tables.load_paper_table`)."""
    ours, theirs = group_sr(metrics.summarize(trials)), group_sr(paper)
    rows = []
    for group in ours.index:
        band = MEAN_BAND if group == "mean" else GROUP_BAND
        for v_d in ours.columns:
            a, b = float(ours.at[group, v_d]), float(theirs.at[group, v_d])
            rows.append((group, v_d, round(a, 3), round(b, 3), band, abs(a - b) <= band + 1e-9))
    return pd.DataFrame(rows, columns=["group", "v_d", "ours", "paper", "band", "inside"])


def failures(trials: pd.DataFrame) -> pd.DataFrame:
    """APF-CATF's trials per scenario and speed by how they ended (`metrics.failure_kind`)."""
    apf = trials[trials.method == METHOD]
    kinds = apf.apply(metrics.failure_kind, axis=1)
    table = apf.assign(kind=kinds).pivot_table(
        index=["v_d", "scenario"], columns="kind", values="seed", aggfunc="count", fill_value=0
    )
    return table.reindex(columns=list(metrics.FAILURE_KINDS), fill_value=0)
