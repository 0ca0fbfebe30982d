"""Table I regeneration: shape, the paper's own marking, bootstrap intervals."""

import numpy as np
import pandas as pd
import pytest

from mavca import tables


def test_paper_table_reproduces_the_headline_means():
    mean = tables.mean_sr(tables.load_paper_table()).round(2)
    assert mean.loc[2.0, "apf"] == 0.39 and mean.loc[2.0, "sac"] == 0.86
    assert mean.loc[3.0, "apf"] == 0.45 and mean.loc[3.0, "sac"] == 0.82
    assert mean.loc[3.5, "apf"] == 0.46 and mean.loc[3.5, "sac"] == 0.67


def test_marking_matches_the_papers_bold_cells():
    wide = tables.table1(tables.load_paper_table())
    assert wide.shape == (30, 6)
    md = tables.to_markdown(wide).splitlines()
    tl4 = next(line for line in md if line.startswith("| 2.0 | TL4 |"))
    # Table I: TL4 at 2.0 m/s bolds both SRs (tie) and APF-CATF's S-DOD, never ACE.
    assert tl4 == "| 2.0 | TL4 | **1.0** | **0.31** | 0.51 | **1.0** | 0.13 | 5.13 |"
    assert r"\textbf{1.0}" in tables.to_latex(wide)


def trials(method, scenario, outcomes):
    n = len(outcomes)
    return pd.DataFrame(
        {
            "method": method,
            "scenario": scenario,
            "v_d": 2.0,
            "collision": [not o for o in outcomes],
            "deviation_exceeded": False,
        },
        index=range(n),
    )


def test_bootstrap_interval_is_degenerate_for_certain_outcomes_and_brackets_sr():
    df = pd.concat(
        [trials("apf", "TL1", [True] * 10), trials("apf", "TL2", [True, False] * 5)],
        ignore_index=True,
    )
    ci = tables.bootstrap_sr(df, n_boot=2000).set_index("scenario")
    assert (ci.loc["TL1", "lo"], ci.loc["TL1", "hi"]) == (1.0, 1.0)
    assert ci.loc["TL2", "SR"] == 0.5 and ci.loc["TL2", "lo"] < 0.5 < ci.loc["TL2", "hi"]
    assert ci.loc["mean", "SR"] == pytest.approx(0.75)
    assert 0.5 < ci.loc["mean", "lo"] < 0.75 < ci.loc["mean", "hi"] <= 1.0
    assert np.isclose(ci.loc["TL2", "hi"] - ci.loc["TL2", "lo"], 0.6, atol=0.21)


def test_three_methods_make_three_column_groups_and_bold_the_best_of_three():
    rows = [
        ("apf", 2.0, "TL1", 0.6, 0.20, 1.0),
        ("sac", 2.0, "TL1", 0.4, 0.30, 2.0),
        ("apf_est", 2.0, "TL1", 0.6, 0.10, 3.0),
        ("apf", 2.0, "FP", 0.2, 0.05, 1.0),
        ("sac", 2.0, "FP", 0.1, 0.05, 1.0),
        ("apf_est", 2.0, "FP", 0.3, 0.01, 1.0),
    ]
    summary = pd.DataFrame(rows, columns=["method", "v_d", "scenario", "SR", "S_DOD", "ACE"])
    wide = tables.table1(summary)
    assert list(wide.columns.get_level_values(0).unique()) == ["apf", "sac", "apf_est"]
    md = tables.to_markdown(wide).splitlines()
    assert md[0].endswith(
        "| APF-CATF (est. depth) SR | APF-CATF (est. depth) S-DOD | APF-CATF (est. depth) ACE |"
    )
    # SR tie between APF-CATF on true and on estimated depth: both bold; S-DOD: Ours alone
    tl1 = "| 2.0 | TL1 | **0.6** | 0.20 | 1.00 | 0.4 | **0.30** | 2.00 | **0.6** | 0.10 | 3.00 |"
    fp = "| 2.0 | FP | 0.2 | **0.05** | 1.00 | 0.1 | **0.05** | 1.00 | **0.3** | 0.01 | 1.00 |"
    assert tl1 in md and fp in md
    tex = tables.to_latex(wide)
    assert r"\multicolumn{3}{c}{APF-CATF (est. depth)}" in tex and "{lrrrrrrrrr}" in tex
    assert r"\multicolumn{10}{c}{$v_{d,x} = 2.0$ m/s}" in tex
