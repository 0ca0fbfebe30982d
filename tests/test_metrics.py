"""Metrics of Sec. IV-C on hand-computed cases."""

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from mavca import metrics, paper
from mavca.worlds.primitives import Primitive, World

TABLE1 = Path(__file__).resolve().parents[1] / "data" / "paper" / "table1.csv"


def trial(**kw):
    row = dict(method="apf", scenario="TL1", v_d=2.0, collision=False, deviation_exceeded=False)
    row.update(mean_displacement=1.0, d_opt=0.5, ace=1.0, ace_eq13=1.0)
    row.update(kw)
    return row


def one_box_world() -> World:
    """A single plane z = 0, a box covering y in [-1.5, 0.5] at x in [2.25, 2.75]."""
    box = Primitive("box", (2.5, -0.5, 0.0), (0.25, 1.0, 1.0))
    return World("one_box", (box,), ((-1.0, -2.0, 0.0), (6.0, 2.0, 0.0)), x_max=5.0)


def test_success():
    assert metrics.success(trial()) == 1
    assert metrics.success(trial(collision=True)) == 0
    assert metrics.success(trial(deviation_exceeded=True)) == 0


def test_trial_on_the_line():
    p_r = np.stack([np.linspace(0, 10, 51), np.zeros(51), np.zeros(51)], axis=1)
    assert metrics.mean_displacement(p_r, p_r) == 0.0
    assert metrics.mean_displacement(p_r + [0.0, 3.0, 4.0], p_r) == pytest.approx(5.0)
    # On a free line d_opt = 0: both are floored at one DOD voxel, so the ratio is exactly 1.
    summary = metrics.summarize(pd.DataFrame([trial(mean_displacement=0.0, d_opt=0.0)]))
    assert summary.loc[0, "S_DOD"] == 1.0


def test_collided_trial_counts_zero():
    rows = [trial(mean_displacement=2.0, d_opt=1.0), trial(collision=True, mean_displacement=1.0)]
    s = metrics.summarize(pd.DataFrame(rows)).iloc[0]
    assert s["SR"] == 0.5
    assert s["S_DOD"] == pytest.approx(0.5 * 1.0 / 2.0)
    assert s["n_trials"] == 2


def test_dod_ratio_floor_and_cap():
    assert metrics.dod_ratio(1.0, 4.0) == pytest.approx(0.25)
    assert metrics.dod_ratio(0.0, 2.0) == pytest.approx(paper.DOD_FLOOR / 2.0)
    assert metrics.dod_ratio(2.0, 1.0) == paper.DOD_RATIO_MAX


def test_summarize_groups_and_orders():
    rows = [trial(scenario="PG"), trial(scenario="TL1"), trial(scenario="TL1", v_d=3.0)]
    rows.append(trial(scenario="TL1", collision=True, ace=3.0, ace_eq13=5.0))
    s = metrics.summarize(pd.DataFrame(rows))
    assert list(zip(s.scenario, s.v_d, strict=True)) == [("TL1", 2.0), ("PG", 2.0), ("TL1", 3.0)]
    assert s.loc[0, "SR"] == 0.5 and s.loc[0, "ACE"] == 2.0 and s.loc[0, "ACE_eq13"] == 3.0
    with pytest.raises(ValueError, match="ace"):
        metrics.summarize(pd.DataFrame(rows).drop(columns="ace"))


def test_ace_saturated_jerk_is_twelve():
    u = np.full((450, 3), paper.J_MAX)
    assert metrics.ace(u, paper.DT) == 12.0
    assert metrics.ace_eq13(u, paper.DT) == pytest.approx(np.sqrt(12.0) * 450 * paper.DT)
    assert metrics.ace(np.zeros((5, 3))) == 0.0
    with pytest.raises(ValueError):
        metrics.ace(np.zeros((0, 3)))


def test_primitive_distance():
    box = Primitive("box", (0, 0, 0), (1.0, 2.0, 3.0), rpy=(0, 0, np.pi / 2))  # long axis -> x
    pts = np.array([[0, 0, 0], [3, 0, 0], [0, 2, 0], [3, 2, 4]], float)
    np.testing.assert_allclose(box.distance(pts), [0, 1, 1, np.sqrt(3)])
    cyl = Primitive("cylinder", (1, 0, 0), (0.5, 1.0))
    pts = np.array([[1, 2, 0], [1, 0, 3], [1, 1.5, 2]], float)
    np.testing.assert_allclose(cyl.distance(pts), [1.5, 2, np.sqrt(2)])
    sph = Primitive("sphere", (0, 0, 1), (0.5,))
    np.testing.assert_allclose(sph.distance([[0, 0, 3]]), [1.5])


def test_optimal_path_around_one_box():
    path, d = metrics.optimal_path(one_box_world())
    # Inflated by 0.3 m the box blocks x in {2.0, 2.5, 3.0} for y <= 0.5: the path keeps to the
    # line, steps sideways just before the box, hugs it at y = 1.0 and comes straight back.
    y = [0, 0, 0, 0, 0.5, 1, 1, 1, 0.5, 0, 0, 0, 0]
    x = [0, 0.5, 1, 1.5, 1.5, 2, 2.5, 3, 3.5, 3.5, 4, 4.5, 5]
    np.testing.assert_allclose(path, np.stack([x, y, np.zeros(13)], axis=1), atol=1e-12)
    assert d == pytest.approx(4.0 / 13.0)


def test_optimal_path_free_line():
    world = World("free", (), ((-1.0, -2.0, -1.0), (4.0, 2.0, 1.0)), x_max=3.0)
    path, d = metrics.optimal_path(world)
    assert d == 0.0
    np.testing.assert_allclose(path[:, 0], np.arange(0.0, 3.01, 0.5))


def test_start_inside_obstacle_raises():
    box = Primitive("box", (0, 0, 0), (0.5, 0.5, 0.5))
    world = World("bad", (box,), ((-1.0, -2.0, -1.0), (4.0, 2.0, 1.0)), x_max=3.0)
    with pytest.raises(ValueError, match="start"):
        metrics.optimal_path(world)


def test_d_opt_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("MAVCA_CACHE", str(tmp_path))
    world = one_box_world()
    assert metrics.d_opt(world, "one_box") == pytest.approx(4.0 / 13.0)
    files = list((tmp_path / "dopt").glob("*.npz"))
    assert len(files) == 1 and "one_box" in files[0].name

    def fail(*args, **kwargs):
        raise AssertionError("cache not used")

    monkeypatch.setattr(metrics, "optimal_path", fail)
    assert metrics.d_opt(world, "one_box") == pytest.approx(4.0 / 13.0)
    moved = World(
        "one_box", (Primitive("box", (2.5, 0.5, 0.0), (0.25, 1.0, 1.0)),), world.bounds, 5.0
    )
    assert metrics.world_hash(moved) != metrics.world_hash(world)
    with pytest.raises(AssertionError, match="cache"):
        metrics.d_opt(moved, "one_box")


def test_paper_table1_means_match_spec():
    table = pd.read_csv(TABLE1)
    assert len(table) == 60 and set(table.method) == {"apf", "sac"}
    mean_sr = table.groupby(["method", "v_d"]).SR.mean().round(2)
    assert mean_sr["apf"].tolist() == [0.39, 0.45, 0.46]
    assert mean_sr["sac"].tolist() == [0.86, 0.82, 0.67]
    assert table.ACE.max() == 12.0
