"""Evaluation runner: validation, atomic CSVs, resume, and parallel == serial."""

import numpy as np
import pandas as pd
import pytest

from mavca import evaluation, paper

SMALL = (36, 64)


@pytest.fixture(autouse=True)
def _cache(tmp_path, monkeypatch):
    monkeypatch.setenv("MAVCA_CACHE", str(tmp_path / "cache"))


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(method="ppo", scenario="PG", v_d=3.5), "apf"),
        (dict(method="apf", scenario="TL9", v_d=3.5), "TL1"),
        (dict(method="apf", scenario="train", v_d=3.5), "empty"),
        (dict(method="apf", scenario="PG", v_d=-1.0), "3.5"),
        (dict(method="sac", scenario="PG", v_d=2.0), "policy"),
    ],
)
def test_invalid_arguments(kwargs, match, tmp_path):
    with pytest.raises(ValueError, match=match):
        evaluation.run_trials(**kwargs, n_trials=1, out_dir=tmp_path, progress=False)


def test_csv_write_is_atomic(tmp_path):
    target = tmp_path / "r.csv"
    evaluation._write_csv_atomic(pd.DataFrame({"seed": [0, 1]}), target)

    class Broken(pd.DataFrame):
        def to_csv(self, *args, **kwargs):
            args[0].write("seed\n9")
            raise OSError("disk full")

    with pytest.raises(OSError):
        evaluation._write_csv_atomic(Broken({"seed": [5]}), target)
    assert pd.read_csv(target).seed.tolist() == [0, 1]
    assert [p.name for p in tmp_path.iterdir()] == ["r.csv"]


@pytest.mark.slow
def test_apf_trials_resume(tmp_path, monkeypatch):
    df = evaluation.run_trials(
        "apf", "PG", 3.5, n_trials=2, seed=7, out_dir=tmp_path, image_size=SMALL, progress=False
    )
    assert list(df.trial) == [0, 1] and list(df.seed) == [7, 8]
    assert set(evaluation.COLUMNS) <= set(df.columns)
    i_max = paper.i_max_for(paper.X_MAX_PG, 3.5)
    assert (df.steps <= i_max).all() and (
        df.success == ~(df.collision | df.deviation_exceeded)
    ).all()
    csv = evaluation.results_path(tmp_path, "apf", "PG", 3.5)
    pd.testing.assert_frame_equal(pd.read_csv(csv), df, check_dtype=False)
    assert not list(tmp_path.rglob("*.tmp"))
    for seed, steps in zip(df.seed, df.steps, strict=True):
        traj = evaluation.load_trajectory(
            evaluation.trajectory_path(tmp_path, "apf", "PG", 3.5, seed)
        )
        assert traj["p"].shape == (steps + 1, 3) and traj["u"].shape == (steps, 3)
        assert np.all(np.abs(traj["u"]) <= paper.J_MAX)

    flown = []
    real = evaluation.run_spec
    monkeypatch.setattr(evaluation, "run_spec", lambda spec: flown.append(spec.seed) or real(spec))
    again = evaluation.run_trials(
        "apf", "PG", 3.5, n_trials=3, seed=7, out_dir=tmp_path, image_size=SMALL, progress=False
    )
    assert flown == [9]  # seeds 7 and 8 come from disk
    pd.testing.assert_frame_equal(again.iloc[:2], df, check_dtype=False)

    # A row flown under another configuration (world, image size, policy) is flown again.
    table = pd.read_csv(csv)
    table.loc[table.seed == 8, "config"] = "stale"
    table.to_csv(csv, index=False)
    flown.clear()
    with pytest.warns(UserWarning, match="1 trials"):
        kw = dict(n_trials=3, seed=7, out_dir=tmp_path, image_size=SMALL, progress=False)
        third = evaluation.run_trials("apf", "PG", 3.5, **kw)
    assert flown == [8] and len(third) == 3
    same = [c for c in third.columns if c != "wall_s"]
    pd.testing.assert_frame_equal(third[same], again[same], check_dtype=False)


@pytest.mark.slow
def test_parallel_matches_serial(tmp_path):
    kw = dict(n_trials=2, seed=3, image_size=SMALL, progress=False)
    serial = evaluation.run_trials("apf", "PG", 3.5, out_dir=tmp_path / "a", workers=1, **kw)
    parallel = evaluation.run_trials("apf", "PG", 3.5, out_dir=tmp_path / "b", workers=2, **kw)
    cols = ["seed", "success", "collision", "steps", "mean_displacement", "ace", "ace_eq13"]
    pd.testing.assert_frame_equal(serial[cols], parallel[cols])


@pytest.mark.slow
def test_sac_policy_trials(tmp_path):
    import gymnasium as gym
    from stable_baselines3 import SAC

    env = gym.make("mavca/Teleop-v0", scenario="PG", v_d=3.5, image_size=SMALL)
    model = SAC("MultiInputPolicy", env, buffer_size=10, learning_starts=0, seed=0, device="cpu")
    path = tmp_path / "policy.zip"
    model.save(path)
    env.close()
    kw = dict(n_trials=1, seed=0, progress=False)
    with pytest.raises(ValueError, match="does not match"):
        evaluation.run_trials("sac", "PG", 3.5, policy=path, image_size=(72, 128), **kw)
    from_path = evaluation.run_trials("sac", "PG", 3.5, policy=path, out_dir=tmp_path / "a", **kw)
    from_model = evaluation.run_trials("sac", "PG", 3.5, policy=model, out_dir=tmp_path / "b", **kw)
    cols = ["seed", "steps", "collision", "mean_displacement", "ace", "config"]
    pd.testing.assert_frame_equal(from_path[cols], from_model[cols])  # deterministic actions
    assert from_path.method[0] == "sac" and from_path.steps[0] >= 1


def test_worker_init_sets_one_torch_thread_when_torch_is_already_imported(monkeypatch):
    """A forkserver worker whose preloaded __main__ imported torch (python -m mavca.sweep)
    must still run on one thread: the environment variables alone come too late."""
    import torch

    from mavca import evaluation

    before = torch.get_num_threads()
    torch.set_num_threads(2)
    monkeypatch.setenv("OMP_NUM_THREADS", "2")
    try:
        evaluation._worker_init()
        assert torch.get_num_threads() == 1
    finally:
        torch.set_num_threads(before)
