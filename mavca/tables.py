"""Table I, regenerated from the per-trial results, beside the paper's.

`table1` puts a `metrics.summarize` frame in Table I's shape (rows: speed, scenario; columns:
method x metric, in `METHOD_NAMES` order: APF-CATF, Ours, then APF-CATF on estimated depth,
beyond the paper); `to_markdown` / `to_latex` mark the best SR and S-DOD per row as the paper
does (all on a tie; ACE is not marked). `bootstrap_sr` adds 95 % confidence intervals.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from mavca import metrics
from mavca.worlds import SCENARIOS
from mavca.worlds.scenarios import HARD_SUITE

PAPER_TABLE = Path(__file__).resolve().parents[1] / "data" / "paper" / "table1.csv"
# Table I's columns, in this order
METHOD_NAMES = {"apf": "APF-CATF", "sac": "Ours", "apf_est": "APF-CATF (est. depth)"}
METRICS = ("SR", "S_DOD", "ACE")
HIGHER_IS_BETTER = ("SR", "S_DOD")


def load_paper_table(path: str | Path = PAPER_TABLE) -> pd.DataFrame:
    """The paper's Table I in long form: v_d, scenario, method, SR, S_DOD, ACE."""
    return pd.read_csv(path)


def suite(trials: pd.DataFrame, name: str) -> pd.DataFrame:
    """The rows of one suite: "table1" (the paper's ten scenarios) or "hard" (HB1-HB4)."""
    suites = {"table1": SCENARIOS, "hard": HARD_SUITE}
    if name not in suites:
        raise ValueError(f"unknown suite {name!r}; valid: {tuple(suites)}")
    return trials[trials.scenario.isin(suites[name])].reset_index(drop=True)


def table1(summary: pd.DataFrame) -> pd.DataFrame:
    """Wide Table I: index (v_d, scenario) in the paper's order, columns (method, metric).

    Also shapes the hard suite's table (its scenarios follow the paper's, in HB order)."""
    wide = summary.pivot_table(index=["v_d", "scenario"], columns="method", values=list(METRICS))
    wide = wide.swaplevel(0, 1, axis=1)
    methods = [m for m in METHOD_NAMES if m in wide.columns.get_level_values(0)]
    wide = wide.reindex(columns=pd.MultiIndex.from_product([methods, METRICS]))
    rank = {s: i for i, s in enumerate(SCENARIOS + HARD_SUITE)}
    order = sorted(wide.index, key=lambda vs: (vs[0], rank.get(vs[1], len(rank))))
    out = wide.loc[order]
    if "n_trials" in summary.columns:
        out.attrs["note"] = trials_note(summary)
    return out


def trials_note(summary: pd.DataFrame) -> str:
    """The trial count behind the cells of a `metrics.summarize` frame, in one sentence."""
    counts = summary["n_trials"].astype(int)
    usual = int(counts.mode().max())
    other = summary[counts != usual]
    text = f"Trials per cell: {usual}"
    if len(other):
        cells = ", ".join(
            f"{METHOD_NAMES.get(r.method, r.method)} {r.scenario} {r.v_d:g}: {int(r.n_trials)}"
            for r in other.itertuples()
        )
        text += f", except {cells}"
    return text + "."


def mean_sr(summary: pd.DataFrame) -> pd.DataFrame:
    """Mean SR over the scenarios, per speed (rows) and method (columns)."""
    return summary.pivot_table(index="v_d", columns="method", values="SR", aggfunc="mean")


def _better(wide: pd.DataFrame) -> pd.DataFrame:
    """True where a cell holds the best value of its row for SR or S-DOD (ties: all)."""
    best = pd.DataFrame(False, index=wide.index, columns=wide.columns)
    methods = wide.columns.get_level_values(0).unique()
    if len(methods) < 2:
        return best
    for metric in HIGHER_IS_BETTER:
        values = wide.xs(metric, axis=1, level=1).round(2)
        top = values.max(axis=1)
        for m in methods:
            best[(m, metric)] = values[m].eq(top) & values.notna().all(axis=1)
    return best


def _cells(wide: pd.DataFrame, bold: str) -> list[list[str]]:
    best = _better(wide)
    rows = []
    for idx in wide.index:
        row = []
        for col in wide.columns:
            v = wide.at[idx, col]
            text = "–" if pd.isna(v) else (f"{v:.1f}" if col[1] == "SR" else f"{v:.2f}")
            row.append(bold.format(text) if best.at[idx, col] else text)
        rows.append(row)
    return rows


def _header(wide: pd.DataFrame) -> list[str]:
    names = {"S_DOD": "S-DOD"}
    return [f"{METHOD_NAMES.get(m, m)} {names.get(k, k)}" for m, k in wide.columns]


def to_markdown(wide: pd.DataFrame) -> str:
    """Table I as a Markdown table, one block per speed, the better SR / S-DOD in bold."""
    lines = ["| v_d | scenario | " + " | ".join(_header(wide)) + " |"]
    lines.append("|---|---|" + "---:|" * len(wide.columns))
    for (v_d, scenario), cells in zip(wide.index, _cells(wide, "**{}**"), strict=True):
        lines.append(f"| {v_d:.1f} | {scenario} | " + " | ".join(cells) + " |")
    if "note" in wide.attrs:
        lines += ["", wide.attrs["note"]]
    return "\n".join(lines) + "\n"


def to_latex(wide: pd.DataFrame) -> str:
    """Table I as a LaTeX tabular, the better SR / S-DOD in bold."""
    methods = list(wide.columns.get_level_values(0).unique())
    cols = "l" + "rrr" * len(methods)
    head = " & ".join(rf"\multicolumn{{3}}{{c}}{{{METHOD_NAMES.get(m, m)}}}" for m in methods)
    sub = " & ".join(["SR & S-DOD & ACE"] * len(methods))
    out = [rf"\begin{{tabular}}{{{cols}}}", r"\hline", f"Scenario & {head} \\\\", f" & {sub} \\\\"]
    cells = _cells(wide, r"\textbf{{{}}}")
    current = None
    for (v_d, scenario), row in zip(wide.index, cells, strict=True):
        if v_d != current:
            out += [
                r"\hline",
                rf"\multicolumn{{{1 + 3 * len(methods)}}}{{c}}{{$v_{{d,x}} = {v_d:.1f}$ m/s}} \\",
                r"\hline",
            ]
            current = v_d
        out.append(f"{scenario} & " + " & ".join(row) + r" \\")
    out.append(r"\hline")
    if "note" in wide.attrs:
        out += [rf"\multicolumn{{{1 + 3 * len(methods)}}}{{l}}{{{wide.attrs['note']}}} \\"]
    out.append(r"\end{tabular}")
    return "\n".join(out) + "\n"


def bootstrap_sr(
    trials: pd.DataFrame, n_boot: int = 10_000, level: float = 0.95, seed: int = 0
) -> pd.DataFrame:
    """SR with a percentile-bootstrap confidence interval, per (method, scenario, v_d).

    Rows with scenario "mean" give the mean SR over the scenarios of each (method, v_d), its
    interval from resampling trials within every scenario (a stratified bootstrap).
    """
    rng = np.random.default_rng(seed)
    for column in ("collision", "deviation_exceeded"):
        if trials[column].dtype != bool:  # astype(bool) would read the string "False" as True
            raise ValueError(
                f"trial column {column!r} must hold booleans, got dtype {trials[column].dtype} "
                "(read results with mavca.evaluation.load_results)"
            )
    df = trials.assign(S_n=metrics.success(trials).astype(float))
    alpha = (1.0 - level) / 2.0
    rows = []
    for (method, v_d), group in df.groupby(["method", "v_d"], sort=True):
        per_scenario = []
        for scenario, g in group.groupby("scenario", sort=False):
            s = g["S_n"].to_numpy()
            boots = rng.choice(s, size=(n_boot, len(s)), replace=True).mean(axis=1)
            per_scenario.append(boots)
            lo, hi = np.quantile(boots, [alpha, 1.0 - alpha])
            rows.append((method, scenario, v_d, s.mean(), lo, hi, len(s)))
        means = np.mean(per_scenario, axis=0)
        sr = group.groupby("scenario")["S_n"].mean().mean()
        lo, hi = np.quantile(means, [alpha, 1.0 - alpha])
        rows.append((method, "mean", v_d, sr, lo, hi, len(group)))
    return pd.DataFrame(rows, columns=["method", "scenario", "v_d", "SR", "lo", "hi", "n"])


def side_by_side(summary: pd.DataFrame, paper: pd.DataFrame | None = None) -> pd.DataFrame:
    """Ours next to the paper's, long form: v_d, scenario, method, metric, ours, paper."""
    paper = load_paper_table() if paper is None else paper
    ours = summary.melt(
        id_vars=["method", "scenario", "v_d"],
        value_vars=list(METRICS),
        var_name="metric",
        value_name="ours",
    )
    theirs = paper.melt(
        id_vars=["method", "scenario", "v_d"],
        value_vars=list(METRICS),
        var_name="metric",
        value_name="paper",
    )
    return ours.merge(theirs, on=["method", "scenario", "v_d", "metric"], how="left")
