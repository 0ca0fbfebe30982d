"""mavca.sweep: training seeds and their evaluation on worker processes and on Ray (the same
rows), resumable; the backend's validation; the process path needs no Ray."""

import json
import subprocess
import sys

import pandas as pd
import pytest

from mavca import evaluation, models, pipeline, sweep
from mavca import profiles as P

SCENARIO, SPEED, N_TRIALS = "PG", 3.5, 2
SEEDS = [0, 1]
TIMING = ["wall_s"]  # the only columns that may differ between two runs of a trial


def tiny() -> P.Profile:
    """The smoke profile at the smallest size that still pre-trains, trains and evaluates."""
    return P.with_changes(
        "smoke",
        total_steps=120,
        checkpoint_freq=120,
        sac={"learning_starts": 60},
        pretrain={"n_frames": 100},
        eval={"freq": 120},
        pipeline={"evaluate": {"scenarios": [SCENARIO], "speeds": [SPEED], "n_trials": N_TRIALS}},
    )


def rows(results_root, seed) -> pd.DataFrame:
    table = evaluation.load_results(sweep.results_dir(results_root, seed))
    return table.drop(columns=TIMING).sort_values("seed").reset_index(drop=True)


def same_rows(a_root, b_root, seed) -> None:
    """The same rows, exactly: as pandas reads them, and as text in the CSV (all but TIMING)."""
    pd.testing.assert_frame_equal(rows(a_root, seed), rows(b_root, seed), check_exact=True)
    a, b = (sweep.results_dir(root, seed) for root in (a_root, b_root))
    assert (a / "manifest.json").read_text() == (b / "manifest.json").read_text()
    for path in a.glob("*.csv"):
        texts = [pd.read_csv(f, dtype=str).drop(columns=TIMING) for f in (path, b / path.name)]
        pd.testing.assert_frame_equal(*texts)


def fingerprint(models_root, seed) -> str:
    return evaluation.policy_fingerprint(models.load(sweep.model_dir(models_root, seed)))


@pytest.fixture(scope="module")
def process_sweep(tmp_path_factory):
    """Both seeds trained and evaluated by the default backend, in this process."""
    root = tmp_path_factory.mktemp("process")
    p = tiny()
    sweep.train_seeds(p, SEEDS, root / "runs", root / "models")
    sweep.evaluate_seeds(p, SEEDS, root / "models", root / "results", workers=1, progress=False)
    return p, root


@pytest.mark.slow
def test_ray_sweep_matches_the_process_path(process_sweep, tmp_path):
    import ray

    p, proc = process_sweep
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, logging_level="WARNING")
    try:
        sweep.train_seeds(p, SEEDS, tmp_path / "runs", tmp_path / "models", backend="ray")
        for k in SEEDS:  # Ray trained the same weights, so the results' config matches too
            assert fingerprint(tmp_path / "models", k) == fingerprint(proc / "models", k)
        assert fingerprint(proc / "models", 0) != fingerprint(proc / "models", 1)
        got = sweep.evaluate_seeds(
            p, SEEDS, tmp_path / "models", tmp_path / "results", backend="ray", progress=False
        )
        assert ray.is_initialized()  # not started by the sweep, so not shut down by it
    finally:
        ray.shutdown()
    assert sorted(got.training_seed.unique()) == SEEDS and len(got) == len(SEEDS) * N_TRIALS
    for k in SEEDS:
        same_rows(tmp_path / "results", proc / "results", k)
        assert not (sweep.results_dir(tmp_path / "results", k) / "trajectories").exists()
        info = models.info(sweep.model_dir(tmp_path / "models", k))
        assert (info["seed"], info["num_timesteps"]) == (k, p.total_steps)

    # Done is done: a second sweep trains nothing and flies nothing.
    policy = sweep.model_dir(tmp_path / "models", 0) / "policy.zip"
    before = policy.stat().st_mtime_ns
    sweep.train_seeds(p, SEEDS, tmp_path / "runs", tmp_path / "models", backend="process")
    assert policy.stat().st_mtime_ns == before


@pytest.mark.slow  # the module's process sweep trains two seeds
def test_a_seed_shipped_under_another_profile_is_not_trained(process_sweep):
    p, root = process_sweep
    assert all(sweep.is_trained(p, root / "models", k) for k in SEEDS)
    assert not sweep.is_trained(p, root / "models", 5)  # never trained
    # the notebook parameters do not count; a hyperparameter does
    assert sweep.is_trained(
        P.with_changes(p, pipeline={"tables": {"n_boot": 7}}), root / "models", 0
    )
    assert not sweep.is_trained(P.with_changes(p, sac={"gamma": 0.9}), root / "models", 0)


@pytest.mark.slow
def test_a_killed_sweep_flies_only_the_missing_trials(process_sweep, tmp_path):
    """A results CSV with one of the two trials (what a kill leaves): the restarted Ray sweep
    keeps that row as it is (its marked wall time) and flies only the other one."""
    import ray

    p, proc = process_sweep
    done = evaluation.results_path(sweep.results_dir(proc / "results", 0), "sac", SCENARIO, SPEED)
    partial = pd.read_csv(done, float_precision="round_trip").iloc[:1].assign(wall_s=12345.0)
    target = sweep.results_dir(tmp_path, 0) / done.name
    target.parent.mkdir(parents=True)
    partial.to_csv(target, index=False)
    got = sweep.evaluate_seeds(
        p, [0], proc / "models", tmp_path, backend="ray", workers=2, progress=False
    )
    assert not ray.is_initialized()  # the sweep started its own instance and shut it down
    assert got.set_index("seed").wall_s.loc[0] == 12345.0  # kept, not flown again
    assert got.set_index("seed").wall_s.loc[1] != 12345.0  # flown
    same_rows(tmp_path, proc / "results", 0)


@pytest.mark.slow  # the module's process sweep trains two seeds
def test_pipeline_outputs_and_key_of_the_seeds(process_sweep, tmp_path):
    _, proc = process_sweep
    where = pipeline.paths("smoke", tmp_path)
    where.update(executed=tmp_path, models=proc / "models", results=proc / "results")
    trained = pipeline.stage_outputs("01_train", where)
    assert sweep.model_dir(proc / "models", 1) / "policy.zip" in trained
    flown = pipeline.stage_outputs("02_evaluate", where)
    seed_dir = sweep.results_dir(proc / "results", 0)
    assert seed_dir / "manifest.json" in flown
    assert evaluation.results_path(seed_dir, "sac", SCENARIO, SPEED) in flown
    assert not [f for f in flown if "trajectories" in f.parts]  # none were written
    cells = json.loads((seed_dir / "manifest.json").read_text())["cells"]
    assert [c["trajectories"] for c in cells] == [False]

    # The backend is passed to 01 and 02 but is not part of their key (same rows either way).
    for stage in ("01_train", "02_evaluate"):
        params = {
            b: pipeline.stage_parameters("smoke", stage, backend=b) for b in ("process", "ray")
        }
        assert params["ray"]["backend"] == "ray" and params["process"]["backend"] == "process"
        keys = {pipeline.stage_key("smoke", stage, v, "src", tmp_path) for v in params.values()}
        assert len(keys) == 1
    assert pipeline.stage_parameters("smoke", "02_evaluate")["training_seeds"] == [0, 1]


def test_invalid_backends_and_training_seeds(tmp_path, capsys):
    with pytest.raises(ValueError, match="valid: process, ray"):
        evaluation.run_trials("apf", "PG", 3.5, n_trials=1, out_dir=tmp_path, backend="dask")
    with pytest.raises(ValueError, match="valid: process, ray"):
        sweep.train_seeds("smoke", [0], tmp_path, tmp_path, backend="dask")
    with pytest.raises(ValueError, match="valid: process, ray"):
        sweep.evaluate_seeds("smoke", [0], tmp_path, tmp_path, backend="mpi")
    with pytest.raises(ValueError, match="pipeline.evaluate.backend 'dask'; valid: process, ray"):
        P.with_changes("smoke", pipeline={"evaluate": {"backend": "dask"}})
    for bad, match in (([0, -1], "integers >= 0"), ("0", "integers >= 0"), ([1, 1], "once")):
        with pytest.raises(ValueError, match=f"pipeline.train.training_seeds.*{match}"):
            P.with_changes("smoke", pipeline={"train": {"training_seeds": bad}})
    for main, args in (
        (sweep.main, ["--stage", "fly"]),
        (sweep.main, ["--backend", "dask"]),
        (pipeline.main, ["--backend", "x"]),
    ):
        with pytest.raises(SystemExit) as exit_:
            main(args)
        assert exit_.value.code == 2 and "valid" in capsys.readouterr().err


@pytest.mark.slow
def test_the_process_path_does_not_import_ray(tmp_path):
    script = f"""
import sys
from mavca import evaluation, pipeline, sweep
evaluation.run_trials("apf", "PG", 3.5, n_trials=1, out_dir={str(tmp_path)!r},
                      image_size=(36, 64), progress=False, save_trajectories=False)
sweep.evaluate_seeds("smoke", [0], {str(tmp_path / "none")!r}, {str(tmp_path)!r})
assert "ray" not in sys.modules, "ray was imported"
print("no ray")
"""
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True)
    assert out.returncode == 0 and "no ray" in out.stdout, out.stderr[-2000:]
    assert "seed 0: no shipped policy" in out.stdout
    assert not list(tmp_path.rglob("*.npz"))


@pytest.mark.slow
def test_a_results_file_does_not_depend_on_the_order_its_trials_finish(tmp_path):
    kw = dict(image_size=(36, 64), progress=False, save_trajectories=False)
    evaluation.run_trials("apf", "PG", 3.5, n_trials=2, seed=0, out_dir=tmp_path / "a", **kw)
    evaluation.run_trials("apf", "PG", 3.5, n_trials=1, seed=1, out_dir=tmp_path / "b", **kw)
    evaluation.run_trials("apf", "PG", 3.5, n_trials=2, seed=0, out_dir=tmp_path / "b", **kw)
    a, b = (evaluation.results_path(tmp_path / d, "apf", "PG", 3.5) for d in "ab")
    # b flew seed 1 first (as trial 0 of base seed 1), then merged seed 0 into its file
    texts = [pd.read_csv(f, dtype=str).drop(columns=[*TIMING, "trial"]) for f in (a, b)]
    pd.testing.assert_frame_equal(*texts)
