"""mavca.perception: the metrics on hand-computed grids, and the benchmark end to end with a
tiny untrained encoder."""

from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pandas as pd
import pytest

from mavca import perception
from mavca.policy import DepthEncoder, policy_encoder, save_depth_encoder


def test_depth_of_inverts_the_proximity_and_clips_it():
    prox = np.array([0.0, 0.5, 1.0, 1.2, -0.1])
    assert np.allclose(perception.depth_of(prox), [20.0, 10.0, 0.0, 0.0, 20.0])


def test_r2_is_against_each_cells_mean_over_frames():
    true = np.array([[[0.2, 0.4]], [[0.6, 0.8]]])  # cell means 0.4, 0.6; SS_tot = 4 x 0.04
    pred = true + np.array([[[0.1, -0.1]], [[0.1, -0.1]]])  # SSE = 4 x 0.01
    assert perception.proximity_r2(pred, true) == pytest.approx(0.75)
    assert perception.proximity_r2(np.broadcast_to(true.mean(0), true.shape), true) == 0.0
    assert perception.proximity_r2(true, true) == 1.0
    assert np.isnan(perception.proximity_r2(pred, np.ones_like(true)))


def test_near_mae_and_bias_stand_on_near_cells_only():
    true = np.array([0.9, 0.6, 0.5, 0.2])
    pred = np.array([0.8, 0.9, 0.5, 0.0])
    near = perception.near_cells(true)
    assert near.tolist() == [True, True, True, False]
    assert perception.masked_mae(pred, true, near) == pytest.approx(0.4 / 3)
    assert perception.masked_bias(pred, true, near) == pytest.approx(0.2 / 3)
    assert np.isnan(perception.masked_mae(pred, true, np.zeros(4, bool)))


def test_false_far_counts_near_cells_predicted_at_least_one_and_a_half_times_as_deep():
    # true depths 5, 5, 10, 2.5 m; predicted 7.5 (x1.5: counts), 6, 15 (x1.5: counts), 0 m
    true = np.array([0.75, 0.75, 0.5, 0.875, 0.25])
    pred = np.array([0.625, 0.7, 0.25, 1.0, 1.0])
    near = perception.near_cells(true)
    assert perception.false_far_rate(pred, true, near) == 0.5
    assert np.isnan(perception.false_far_rate(pred, true, np.zeros(5, bool)))


def test_false_near_counts_far_cells_predicted_at_most_two_thirds_as_deep():
    # true depths 20, 15, 15 m; predicted 10 (counts), 10 (x2/3 exactly: counts), 12 m
    true = np.array([0.0, 0.25, 0.25])
    pred = np.array([0.5, 0.5, 0.4])
    assert perception.false_near_rate(pred, true, ~perception.near_cells(true)) == pytest.approx(
        2 / 3
    )


def test_thin_cells_are_near_cells_between_two_deeper_neighbours():
    far, near = 0.0, 0.75  # 20 m and 5 m
    pole = np.full((3, 3), far)
    pole[:, 1] = near  # a column: each of its cells has deeper neighbours left and right
    assert perception.thin_cells(pole).tolist() == [[False, True, False]] * 3
    bar = np.full((3, 3), far)
    bar[1] = near  # a row: deeper above and below, the border cells included
    assert perception.thin_cells(bar)[1].tolist() == [True, True, True]
    assert perception.thin_cells(bar).sum() == 3
    floor = np.array([[0.0] * 3, [0.5] * 3, [0.75] * 3])  # nearer downwards: nothing is thin
    assert not perception.thin_cells(floor).any()
    edge = np.array([[near, far, far]] * 3)  # at the grid's edge: one neighbour only
    assert not perception.thin_cells(edge).any()
    just = np.array([[0.625, 0.75, 0.625]])  # 7.5, 5, 7.5 m: exactly 1.5 x as deep counts
    assert perception.thin_cells(just).tolist() == [[False, True, False]]


def test_scene_interval_resamples_whole_scenes():
    true = np.full((4, 1, 1), 0.75)  # near cells at 5 m
    pred = np.array([0.75, 0.75, 0.0, 0.0]).reshape(4, 1, 1)  # scene 1's frames: seen at 20 m
    one_scene = perception.scene_interval(pred, true, np.zeros(4, int), n_boot=50)
    assert one_scene == (0.5, 0.5)  # one scene: every resample is the whole group
    lo, hi = perception.scene_interval(pred, true, np.array([0, 0, 1, 1]), n_boot=200)
    assert (lo, hi) == (0.0, 1.0)  # two scenes, rates 0 and 1: both extremes drawn


def test_grid_metrics_gives_every_metric_column_with_its_counts():
    true = np.array([[[0.0, 0.75, 0.0]], [[0.5, 0.5, 0.25]]])
    values = perception.grid_metrics(true, true)
    assert tuple(values) == perception.COLUMNS[4:-2]  # the interval is the benchmark's
    assert (values["cells"], values["near_cells"], values["thin_cells"]) == (6, 3, 1)
    assert values["r2"] == 1.0 and values["false_far"] == 0.0 and values["near_mae"] == 0.0


def test_bad_names_are_value_errors_naming_the_valid_ones():
    with pytest.raises(ValueError, match="valid: .*'TU'"):
        perception.check_group("TL1")
    with pytest.raises(ValueError, match="valid: .*'perturbed'"):
        perception.check_flier("apf")
    not_pretrained = SimpleNamespace(actor=SimpleNamespace(features_extractor=object()))
    with pytest.raises(ValueError, match="DepthEncoder"):
        policy_encoder(SimpleNamespace(policy=not_pretrained))


def test_bad_arguments_are_argparse_errors_or_one_line_value_errors(tmp_path, capsys):
    with pytest.raises(SystemExit):
        perception.main(["--encoder", "x.pt", "--groups", "TL1"])
    assert "invalid choice: 'TL1'" in capsys.readouterr().err
    with pytest.raises(ValueError, match="--frames must be"):
        perception.main(["--encoder", "x.pt", "--frames", "0"])
    with pytest.raises(ValueError, match="give --policy"):
        perception.main(["--encoder", "x.pt", "--fliers", "policy"])


def tiny_encoder(path):
    """An untrained DepthEncoder for 18 x 32 frames (2 x 2 pixels a cell), saved to path."""
    import torch as th

    th.manual_seed(0)
    encoder = DepthEncoder((18, 32), (9, 16), (4,), (3,), (2,), embed_dim=144, head="grid")
    save_depth_encoder(encoder, path)
    return path


def test_a_scenes_frames_are_seeded(tmp_path):
    args = ("PG", "perturbed", 3, 1, (18, 32), (9, 16))
    a = perception.collect_group(*args, seed=1, steps_per_scene=6)
    b = perception.collect_group(*args, seed=1, steps_per_scene=6)
    assert a["image"].shape == (3, 18, 32, 3) and a["true"].shape == (3, 9, 16)
    assert all(np.array_equal(a[k], b[k]) for k in a)


@pytest.mark.slow
def test_the_shipped_policy_flies_its_own_frames_and_holds_a_9_by_16_encoder():
    from mavca.evaluation import load_policy

    model = load_policy(Path(__file__).resolve().parents[1] / "data/models/cpu/policy.zip")
    encoder = policy_encoder(model)
    assert encoder.grid == (9, 16) and encoder.image_hw == (36, 64)
    data = perception.collect_group(
        "PG", "policy", 2, 1, encoder.image_hw, encoder.grid, steps_per_scene=4, model=model
    )
    assert perception.predict_grids(encoder, data["image"]).shape == (2, 9, 16)


def test_the_command_writes_the_table_markdown_and_figure(tmp_path):
    out, fig = tmp_path / "perception", tmp_path / "perception.png"
    argv = ["--encoder", str(tiny_encoder(tmp_path / "enc.pt")), "--groups", "train", "FP"]
    argv += ["--frames", "3", "--scenes", "2", "--steps-per-scene", "4", "--seed", "3"]
    argv += ["--out", str(out), "--figure", str(fig), "--no-progress"]
    table = perception.main(argv)
    csv = pd.read_csv(out / "perception.csv")
    assert tuple(csv.columns) == perception.COLUMNS
    assert csv.group.tolist() == ["train", "FP"] and csv.flier.tolist() == ["perturbed"] * 2
    assert csv.frames.tolist() == [3, 3] and csv.cells.tolist() == [3 * 144] * 2
    assert np.allclose(csv.r2, table.r2, atol=1e-4)
    markdown = (out / "perception.md").read_text()
    assert "| perturbed | FP | 2 | 3 |" in markdown and "false-far" in markdown
    assert ((csv.false_far_lo <= csv.false_far + 1e-4) | csv.false_far.isna()).all()
    assert fig.stat().st_size > 0


def test_load_encoder_reads_an_encoder_file_and_a_policys_zip(tmp_path):
    import torch as th

    from mavca.policy import load_encoder

    saved = th.load(tiny_encoder(tmp_path / "e.pt"), weights_only=True)["state_dict"]
    from_file = load_encoder(tmp_path / "e.pt")
    assert all(th.equal(from_file.state_dict()[k], v) for k, v in saved.items())
    shipped = Path(__file__).resolve().parents[1] / "data/models/cpu/policy.zip"
    from_zip = load_encoder(str(shipped))
    assert from_zip.grid == (9, 16) and from_zip.image_hw == (36, 64)
    assert not from_file.training and not from_zip.training  # both ready to predict
