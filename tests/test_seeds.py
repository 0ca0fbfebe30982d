"""Across-seed statistics: hand-computed values on tiny result tables, intervals, seeding,
errors for missing per-seed folders, the writers and the figure."""

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from mavca import evaluation, seeds


def trial_rows(method: str, cells: dict[tuple[str, float], list[int]]) -> pd.DataFrame:
    """Results rows in the evaluation's format: per (scenario, v_d) one row per outcome S_n."""
    rows = []
    for (scenario, v_d), outcomes in cells.items():
        for k, s in enumerate(outcomes):
            row = dict.fromkeys(evaluation.COLUMNS, 0.0)
            row.update(method=method, scenario=scenario, v_d=v_d, trial=k, seed=k, success=s)
            row.update(collision=not s, deviation_exceeded=False, truncated=False, steps=10)
            rows.append(row | {"config": "test"})
    return pd.DataFrame(rows, columns=list(evaluation.COLUMNS))


def write_results(folder: Path, method: str, cells: dict[tuple[str, float], list[int]]) -> None:
    """A results folder (CSVs + manifest) as run_grid leaves it, for `cells` of `method`."""
    folder.mkdir(parents=True, exist_ok=True)
    table = trial_rows(method, cells)
    manifest = []
    for (scenario, v_d), group in table.groupby(["scenario", "v_d"]):
        group.to_csv(evaluation.results_path(folder, method, scenario, v_d), index=False)
        manifest.append(
            {
                "method": method,
                "scenario": scenario,
                "v_d": v_d,
                "config": "test",
                "seeds": [int(k) for k in group.seed],
            }
        )
    (folder / evaluation.MANIFEST).write_text(json.dumps({"cells": manifest}))


# 2 training seeds x 2 scenarios x 4 trials, and APF-CATF on the same cells.
POLICY = {
    0: {("TL1", 2.0): [1, 1, 0, 0], ("FP", 2.0): [1, 1, 1, 1]},  # SR 0.5, 1.0 -> mean 0.75
    1: {("TL1", 2.0): [1, 0, 0, 0], ("FP", 2.0): [0, 0, 0, 0]},  # SR 0.25, 0.0 -> 0.125
}
APF = {("TL1", 2.0): [1, 0, 0, 0], ("FP", 2.0): [1, 1, 0, 0]}  # SR 0.25, 0.5


@pytest.fixture
def results(tmp_path):
    for k, cells in POLICY.items():
        write_results(tmp_path / "seeds" / f"seed_{k}", "sac", cells)
    write_results(tmp_path, "apf", APF)
    return tmp_path


def stat(table, statistic, method="sac", training_seed=None):
    rows = table[(table.statistic == statistic) & (table.method == method)]
    if training_seed is not None:
        rows = rows[rows.training_seed == training_seed]
    assert len(rows) == 1
    return rows.iloc[0]


@pytest.mark.slow
def test_hand_computed_statistics(results):
    policy = seeds.load_seed_results(results)
    assert sorted(set(policy.training_seed)) == [0, 1] and len(policy) == 16
    table = seeds.across_seeds(policy, seeds.load_baseline(results), n_boot=2000, reps=300)
    assert stat(table, "seed_SR", training_seed=0).value == pytest.approx(0.75)
    assert stat(table, "seed_SR", training_seed=1).value == pytest.approx(0.125)
    assert stat(table, "mean_SR").value == pytest.approx(0.4375)
    # IQM of the four cell SRs {0, 0.25, 0.5, 1}: drop one at each end -> (0.25 + 0.5) / 2.
    assert stat(table, "IQM").value == pytest.approx(0.375)
    assert stat(table, "mean_SR", "apf").value == pytest.approx(0.375)
    assert stat(table, "IQM", "apf").value == pytest.approx(0.375)  # mean of 0.25, 0.5
    # TL1: seeds 0.5 > 0.25 (1) and 0.25 = 0.25 (1/2) -> 0.75; FP: 1.0 > 0.5, 0.0 < 0.5 -> 0.5.
    assert stat(table, "P_improvement").value == pytest.approx(0.625)
    assert set(table.statistic) == set(seeds.STATISTICS)
    row = stat(table, "mean_SR")
    assert (row.n_runs, row.n_scenarios, row.n_trials) == (2, 2, 16)


@pytest.mark.slow
def test_intervals_contain_the_point_estimates(results):
    table = seeds.across_seeds(
        seeds.load_seed_results(results), seeds.load_baseline(results), n_boot=2000, reps=300
    )
    assert (table.lo <= table.value + 1e-12).all() and (table.value <= table.hi + 1e-12).all()
    assert (table.lo >= 0).all() and (table.hi <= 1).all()
    assert stat(table, "mean_SR").hi - stat(table, "mean_SR").lo > 0.1  # not degenerate
    apf_iqm = stat(table, "IQM", "apf")
    assert apf_iqm.lo == apf_iqm.hi == apf_iqm.value  # one run: nothing to resample


def test_interval_shrinks_with_more_trials():
    sr = np.array([[0.5, 0.8], [0.4, 0.7], [0.6, 0.9]])
    widths = []
    for trials in (4, 40, 400):
        _, lo, hi = seeds.mean_sr(sr, np.full(sr.shape, trials), n_boot=4000, seed=1)
        widths.append(hi - lo)
    assert widths[0] > widths[1] > widths[2] > 0  # seeds still vary with endless trials


def test_bootstrap_resamples_seeds_and_trials():
    rng = np.random.default_rng(0)
    one_seed = seeds.bootstrap_cells(np.array([[0.5]]), np.array([[10]]), 5000, rng)
    assert one_seed.std() == pytest.approx(np.sqrt(0.25 / 10), rel=0.05)  # trials only
    certain = seeds.bootstrap_cells(np.array([[0.0], [1.0]]), np.array([[10], [10]]), 5000, rng)
    assert set(np.unique(certain)) == {0.0, 1.0}  # seeds only: cells are certain
    assert certain.mean() == pytest.approx(0.5, abs=0.02)


def test_degenerate_cases_one_seed_one_trial(tmp_path):
    write_results(tmp_path / "seeds" / "seed_3", "sac", {("PG", 3.5): [1]})
    write_results(tmp_path, "apf", {("PG", 3.5): [0]})
    table = seeds.across_seeds(
        seeds.load_seed_results(tmp_path), seeds.load_baseline(tmp_path), n_boot=200, reps=50
    )
    assert (table.lo == table.value).all() and (table.hi == table.value).all()
    assert stat(table, "P_improvement").value == 1.0


@pytest.mark.slow
def test_seeded_and_reproducible(results):
    policy, apf = seeds.load_seed_results(results), seeds.load_baseline(results)
    state = np.random.get_state()[1].copy()
    a = seeds.across_seeds(policy, apf, n_boot=500, reps=100, seed=3)
    assert (np.random.get_state()[1] == state).all()  # rliable's global draws are put back
    b = seeds.across_seeds(policy, apf, n_boot=500, reps=100, seed=3)
    pd.testing.assert_frame_equal(a, b)
    c = seeds.across_seeds(policy, apf, n_boot=500, reps=100, seed=4)
    assert not np.allclose(a[["lo", "hi"]], c[["lo", "hi"]])


def test_missing_or_empty_seed_folders_name_what_exists(results):
    with pytest.raises(ValueError, match=r"seeds \[2\].*seeds with results: \[0, 1\]"):
        seeds.load_seed_results(results, seeds=[0, 1, 2])
    (results / "seeds" / "seed_5").mkdir()  # empty: no manifest, so not a seed with results
    assert list(seeds.seed_dirs(results)) == [0, 1]
    with pytest.raises(ValueError, match=r"seeds \[5\]"):
        seeds.load_seed_results(results, seeds=[5])
    with pytest.raises(ValueError, match="seeds with results: none"):
        seeds.load_seed_results(results / "nowhere")
    assert not seeds.has_seed_results(results / "nowhere") and seeds.has_seed_results(results)


def test_a_seed_that_lacks_a_cell_is_an_error(tmp_path):
    write_results(tmp_path / "seeds" / "seed_0", "sac", POLICY[0])
    write_results(tmp_path / "seeds" / "seed_1", "sac", {("TL1", 2.0): [1, 0, 0, 0]})
    with pytest.raises(ValueError, match="FP"):
        seeds.across_seeds(seeds.load_seed_results(tmp_path))
    write_results(tmp_path / "seeds" / "seed_2", "sac", {("TL1", 3.0): [1], ("FP", 3.0): [1]})
    with pytest.raises(ValueError, match=r"v_d = 2: .*\(2, 'TL1'\)"):  # seed 2 lacks 2.0 m/s
        seeds.across_seeds(seeds.load_seed_results(tmp_path, seeds=[0, 2]))
    write_results(tmp_path, "apf", {("TL1", 2.0): [1]})
    policy = seeds.load_seed_results(tmp_path, seeds=[0])
    with pytest.raises(ValueError, match="FP"):  # APF-CATF must cover the policy's scenarios
        seeds.across_seeds(policy, seeds.load_baseline(tmp_path))


def test_writers_and_figure(results, tmp_path):
    from mavca import figures, tables

    table = seeds.across_seeds(
        seeds.load_seed_results(results), seeds.load_baseline(results), n_boot=200, reps=50
    )
    paths = seeds.write_tables(table, tmp_path / "out", tables.load_paper_table())
    back = pd.read_csv(paths[0])
    assert list(back.columns) == list(seeds.COLUMNS) and len(back) == len(table)
    md = paths[1].read_text()
    assert "| 2 | 0.75 | 0.12 | 0.44 [" in md and "paper SAC mean SR" in md and "0.86" in md
    fig = figures.across_seeds(table, tables.load_paper_table())
    assert len(fig.axes) == 2
    figures.save(fig, str(tmp_path / "out" / "across_seeds.png"))
    assert (tmp_path / "out" / "across_seeds.png").stat().st_size > 1000
