"""The calibration report and the failure kinds, on hand-made trials with known answers."""

from __future__ import annotations

import pandas as pd
import pytest

from mavca import calibration, metrics, paper
from mavca.worlds import SCENARIOS


def _trial(scenario: str, v_d: float, seed: int, kind: str) -> dict:
    steps = 100
    x_final = v_d * steps * paper.DT - (30.0 if kind == "stall" else 0.0)
    return dict(
        method="apf", scenario=scenario, v_d=v_d, seed=seed, steps=steps, x_final=x_final,
        collision=kind == "collision", deviation_exceeded=kind in ("stall", "drift"),
        mean_displacement=1.0, d_opt=0.5, ace=1.0, ace_eq13=1.0,
    )  # fmt: skip


def test_failure_kind_tells_a_stall_from_a_drift_and_a_collision():
    for kind in metrics.FAILURE_KINDS:
        assert metrics.failure_kind(_trial("TL1", 2.0, 0, kind)) == kind


def test_report_compares_group_means_with_the_paper_and_its_bands():
    # every TL trial succeeds, every other one collides: TL 1.0, TU 0.0, outdoor 0.0, mean 0.4
    rows = [
        _trial(s, 2.0, k, "success" if s.startswith("TL") else "collision")
        for s in SCENARIOS
        for k in range(2)
    ]
    paper_table = pd.DataFrame([dict(v_d=2.0, scenario=s, method="apf", SR=0.5) for s in SCENARIOS])
    report = calibration.report(pd.DataFrame(rows), paper_table).set_index("group")
    assert report.loc["TL", "ours"] == 1.0 and not report.loc["TL", "inside"]
    assert report.loc["TU", "ours"] == 0.0 and not report.loc["TU", "inside"]
    assert report.loc["mean", "ours"] == pytest.approx(0.4)
    assert report.loc["mean", "inside"]  # |0.4 - 0.5| <= 0.10
    assert report.loc["mean", "band"] == calibration.MEAN_BAND


def test_failures_counts_each_kind_per_cell():
    rows = [_trial("FP", 3.0, k, kind) for k, kind in enumerate(["stall", "stall", "success"])]
    table = calibration.failures(pd.DataFrame(rows))
    assert table.loc[(3.0, "FP")].to_dict() == dict(success=1, collision=0, stall=2, drift=0)


def test_knobs_name_every_style_and_outdoor_knob_once():
    knobs = calibration.knobs()
    assert knobs.knob.is_unique
    assert {"furnished.line_fraction", "barriers.barriers", "FP_TYPE_WEIGHTS"} <= set(knobs.knob)
