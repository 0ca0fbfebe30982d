"""Bad state and concurrent runs: each case here once gave a wrong table, a traceback or a lost
file with no warning (issue: "make results, stamps and resumes trustworthy")."""

import json
import os
import shutil
import stat
import subprocess
import sys
import textwrap
import warnings
from pathlib import Path

import pandas as pd
import pytest

from mavca import atomic, evaluation, metrics

SMALL = (36, 64)
CELL = ("apf", "PG", 3.5)
RUN = dict(image_size=SMALL, progress=False)


@pytest.fixture(autouse=True)
def _cache(tmp_path_factory, monkeypatch):
    monkeypatch.setenv("MAVCA_CACHE", str(tmp_path_factory.getbasetemp() / "cache"))


@pytest.fixture(scope="module")
def flown(tmp_path_factory):
    """Four APF trials of PG at 3.5 m/s (seeds 0-3), flown once for the module."""
    os.environ.setdefault("MAVCA_CACHE", str(tmp_path_factory.getbasetemp() / "cache"))
    out = tmp_path_factory.mktemp("flown")
    evaluation.run_trials(*CELL, n_trials=4, seed=0, out_dir=out, **RUN)
    return out


@pytest.fixture
def results(flown, tmp_path):
    """A private copy of the four flown trials."""
    return Path(shutil.copytree(flown, tmp_path / "results"))


def _csv(out: Path) -> Path:
    return evaluation.results_path(out, *CELL)


def _fly_spy(monkeypatch) -> list[int]:
    seeds = []
    real = evaluation.run_spec
    monkeypatch.setattr(evaluation, "run_spec", lambda spec: seeds.append(spec.seed) or real(spec))
    return seeds


# --- 1. tables use exactly the current evaluation's rows -------------------------------------
@pytest.mark.slow
def test_stray_copy_is_ignored_with_a_warning(results):
    shutil.copy(_csv(results), results / "apf_PG_v3.5.backup.csv")
    with pytest.warns(UserWarning, match=r"ignoring .*apf_PG_v3\.5\.backup\.csv"):
        trials = evaluation.load_results(results)
    assert len(trials) == 4
    assert metrics.summarize(trials).n_trials.tolist() == [4]


def test_fewer_trials_in_the_profile_means_fewer_rows_in_the_table(results, monkeypatch):
    seeds = _fly_spy(monkeypatch)
    evaluation.run_trials(*CELL, n_trials=2, seed=0, out_dir=results, **RUN)
    assert seeds == []  # both are on disk
    trials = evaluation.load_results(results)
    assert sorted(trials.seed) == [0, 1]
    assert metrics.summarize(trials).n_trials.tolist() == [2]


def test_rows_of_another_configuration_are_never_mixed_in(results):
    table = pd.read_csv(_csv(results))
    table.loc[table.seed == 2, "config"] = "0123456789ab"  # e.g. flown by an older policy
    table.to_csv(_csv(results), index=False)
    with pytest.raises(ValueError, match=r"no valid row for seeds \[2\]"):
        evaluation.load_results(results)


def test_a_newer_grid_of_a_method_replaces_its_older_one(results, monkeypatch):
    """Re-evaluating one scenario: the table holds that run only, not the rest of the old one."""
    monkeypatch.setattr(evaluation, "run_spec", lambda spec: pytest.fail("nothing to fly"))
    other = evaluation.results_path(results, "apf", "PG", 3.0)
    shutil.copy(_csv(results), other)  # an older cell of apf that the new grid leaves out
    manifest = json.loads((results / evaluation.MANIFEST).read_text())
    old = dict(manifest["cells"][0], v_d=3.0)
    (results / evaluation.MANIFEST).write_text(json.dumps({"cells": [*manifest["cells"], old]}))
    evaluation.run_trials(*CELL, n_trials=4, seed=0, out_dir=results, **RUN)
    with pytest.warns(UserWarning, match="ignoring"):
        trials = evaluation.load_results(results)
    assert set(trials.v_d) == {3.5} and len(trials) == 4


def test_duplicate_rows_are_refused(results):
    with _csv(results).open("a") as f:
        f.write(_csv(results).read_text().splitlines()[1] + "\n")  # seed 0 twice
    with pytest.raises(ValueError, match=r"seeds \[0\] appear more than once"):
        evaluation.load_results(results)


# --- 2. one bad cell never flips a success rate ---------------------------------------------
@pytest.mark.slow
@pytest.mark.parametrize("bad", ["F", "Flase", ""])
def test_a_mistyped_bool_is_reported_by_line_and_flown_again(results, flown, monkeypatch, bad):
    lines = _csv(results).read_text().splitlines()
    fields = lines[3].split(",")  # seed 2
    assert fields[6] == "False"  # collision
    fields[6] = bad
    lines[3] = ",".join(fields)
    _csv(results).write_text("\n".join(lines) + "\n")
    with pytest.warns(UserWarning, match=rf"apf_PG_v3\.5\.csv:4: collision={bad!r}"):
        with pytest.raises(ValueError, match=r"no valid row for seeds \[2\]"):
            evaluation.load_results(results)
    seeds = _fly_spy(monkeypatch)
    with pytest.warns(UserWarning, match="flying that trial again"):
        evaluation.run_trials(*CELL, n_trials=4, seed=0, out_dir=results, **RUN)
    assert seeds == [2]
    repaired = metrics.summarize(evaluation.load_results(results))
    reference = metrics.summarize(evaluation.load_results(flown))
    assert repaired.SR.tolist() == reference.SR.tolist()


def test_a_truncated_row_is_reported_not_read_as_success(results):
    text = _csv(results).read_text()
    _csv(results).write_text(text[: text.rindex(",False,")])  # the last row cut mid-way
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        table, problems = evaluation.read_results(_csv(results), CELL)
    assert len(table) == 3 and problems == [f"{_csv(results)}:5: 8 fields, expected 18"]
    assert table.collision.dtype == bool and not caught


def test_garbage_bytes_name_the_file_and_line(results):
    with _csv(results).open("ab") as f:
        f.write(b"\xff\xfe\x00garbage\x9c,1,2\n")
    table, problems = evaluation.read_results(_csv(results), CELL)
    assert len(table) == 4
    assert problems == [f"{_csv(results)}:6: bytes that are not UTF-8 text"]


def test_a_damaged_header_loses_the_rows_not_the_run(results):
    _csv(results).write_bytes(b"\x00\x01 not a csv\n1,2,3\n")
    table, problems = evaluation.read_results(_csv(results), CELL)
    assert table.empty and "not a results header" in problems[0]


# --- 3. concurrent runs lose nothing --------------------------------------------------------
@pytest.mark.slow
def test_two_processes_on_one_cell_keep_every_row(tmp_path):
    script = textwrap.dedent(
        f"""
        import sys
        from mavca import evaluation
        evaluation.run_trials("apf", "PG", 3.5, n_trials=3, seed=int(sys.argv[1]),
                              out_dir=sys.argv[2], image_size={SMALL}, progress=False)
        """
    )
    env = dict(os.environ, OMP_NUM_THREADS="1")
    procs = [
        subprocess.Popen([sys.executable, "-c", script, str(s), str(tmp_path)], env=env)
        for s in (0, 3)
    ]
    assert [p.wait(timeout=120) for p in procs] == [0, 0]
    table, problems = evaluation.read_results(_csv(tmp_path), CELL)
    assert not problems and sorted(table.seed) == [0, 1, 2, 3, 4, 5]
    trajectories = sorted(p.name for p in _csv(tmp_path).parent.rglob("seed*.npz"))
    assert len(trajectories) == 6
    assert not [p for p in tmp_path.rglob("*") if ".tmp" in p.name]


def test_atomic_writers_use_unique_temporary_files(tmp_path):
    target = tmp_path / "stamp.json"
    with atomic.atomic_path(target) as a, atomic.atomic_path(target) as b:
        assert a != b and a.parent == b.parent == tmp_path
        a.write_text("first")
        b.write_text("second")
    assert target.read_text() == "first"  # a finished last (outer context)
    assert [p.name for p in tmp_path.iterdir()] == ["stamp.json"]


def test_files_get_the_usual_permissions(results, tmp_path):
    umask = os.umask(0o022)
    os.umask(umask)
    expected = 0o666 & ~umask
    atomic.write_atomic(tmp_path / "a.txt", "x")
    atomic.copy_atomic(tmp_path / "a.txt", tmp_path / "b.txt")
    atomic.savez_atomic(tmp_path / "c.npz", x=[1])
    for path in (_csv(results), tmp_path / "a.txt", tmp_path / "b.txt", tmp_path / "c.npz"):
        assert stat.S_IMODE(path.stat().st_mode) == expected, path


# --- 4. missing outputs are flown again -----------------------------------------------------
def test_a_deleted_trajectory_is_flown_again(results, monkeypatch):
    evaluation.trajectory_path(results, *CELL, 1).unlink()
    seeds = _fly_spy(monkeypatch)
    with pytest.warns(UserWarning, match=r"trajectories of seeds \[1\] are missing"):
        evaluation.run_trials(*CELL, n_trials=4, seed=0, out_dir=results, **RUN)
    assert seeds == [1] and evaluation.trajectory_path(results, *CELL, 1).exists()
    assert len(evaluation.load_results(results)) == 4


# --- 5. a failed trial never poisons a worker --------------------------------------------------
@pytest.mark.parametrize("seed", [-1, 1.5, True, "0"])
def test_a_bad_seed_is_a_value_error(tmp_path, seed):
    with pytest.raises(ValueError, match="seed must be an integer >= 0"):
        evaluation.run_trials(*CELL, n_trials=1, seed=seed, out_dir=tmp_path, **RUN)


@pytest.mark.slow
def test_a_failed_trial_drops_the_cached_env(tmp_path, monkeypatch):
    def crash(env, controller, seed):
        raise RuntimeError("boom")

    monkeypatch.setattr(evaluation, "fly_trial", crash)
    with pytest.raises(RuntimeError, match="boom"):
        evaluation.run_trials(*CELL, n_trials=1, seed=0, out_dir=tmp_path, **RUN)
    assert evaluation._CACHE == {}
    monkeypatch.undo()
    monkeypatch.setenv("MAVCA_CACHE", str(tmp_path / "cache"))
    assert len(evaluation.run_trials(*CELL, n_trials=1, seed=0, out_dir=tmp_path, **RUN)) == 1


def test_the_table_states_its_trial_count_per_cell(results):
    from mavca import tables

    summary = metrics.summarize(evaluation.load_results(results))
    assert tables.to_markdown(tables.table1(summary)).endswith("\n\nTrials per cell: 4.\n")
    uneven = pd.concat([summary, summary.assign(v_d=3.0), summary.assign(v_d=2.0, n_trials=3)])
    assert tables.trials_note(uneven) == "Trials per cell: 4, except APF-CATF PG 2: 3."


def test_string_outcomes_are_refused_not_read_as_true(results):
    from mavca import tables

    trials = evaluation.load_results(results).astype({"collision": str})
    with pytest.raises(ValueError, match="'collision' must hold booleans"):
        tables.bootstrap_sr(trials, n_boot=10)


# --- 6. the env's arguments and life cycle --------------------------------------------------
@pytest.mark.parametrize("flag", ["with_depth", "eval_noise", "body_fixed_camera"])
@pytest.mark.parametrize("value", ["False", "false", 0, None])
def test_env_switches_must_be_bools(flag, value):
    from mavca.envs import TeleopEnv

    with pytest.raises(ValueError, match=f"{flag} must be True or False"):
        TeleopEnv(scenario="empty", image_size=SMALL, **{flag: value})


@pytest.mark.parametrize("v_d", [1e-9, 0.49, True, "2.0"])
def test_a_vanishing_speed_is_refused(v_d):
    from mavca.envs import TeleopEnv

    with pytest.raises(ValueError, match=r"v_d must be a finite positive speed >= 0\.5"):
        TeleopEnv(scenario="empty", v_d=v_d, image_size=SMALL)


def test_reset_after_close_flies_the_same_world():
    from mavca.envs import TeleopEnv

    env = TeleopEnv(scenario="PG", v_d=3.5, image_size=SMALL)
    first, _ = env.reset(seed=1)
    env.close()
    again, _ = env.reset(seed=1)
    env.close()
    assert (again["image"] == first["image"]).all()  # the world is drawn, not an empty scene


# --- 7. the pipeline trusts its outputs, not only its stamps --------------------------------
@pytest.fixture
def fake_stages(monkeypatch):
    """The pipeline with each notebook replaced by writing the files the stage declares."""
    from mavca import pipeline

    calls = []

    def execute(stage, params, executed):
        calls.append(stage)
        where = pipeline.paths(params["profile"], executed.parents[3])
        if stage == "02_evaluate":
            where["results"].mkdir(parents=True, exist_ok=True)
            (where["results"] / evaluation.MANIFEST).write_text('{"cells": []}')
        for path in pipeline.stage_outputs(stage, where):
            path.parent.mkdir(parents=True, exist_ok=True)
            if not path.exists():
                path.write_text(f"{stage} output")

    monkeypatch.setattr(pipeline, "_execute", execute)
    return calls


def test_a_corrupt_stamp_is_stale_with_a_one_line_notice(tmp_path, fake_stages, capsys):
    from mavca import pipeline

    pipeline.run("smoke", out_root=tmp_path)
    stamp = pipeline.paths("smoke", tmp_path)["stamps"] / "03_tables.json"
    stamp.write_text('{"key": "abc", "outp')
    fake_stages.clear()
    assert pipeline.run("smoke", out_root=tmp_path) == ["03_tables"]
    notice = [line for line in capsys.readouterr().out.splitlines() if "unreadable" in line]
    assert notice == [
        f"[03_tables] running with profile 'smoke' (stamp {stamp} is unreadable "
        "(JSONDecodeError), so the stage is stale)"
    ]


def test_deleted_or_changed_outputs_make_their_stage_run_again(tmp_path, fake_stages):
    from mavca import pipeline

    where = pipeline.paths("smoke", tmp_path)
    assert pipeline.run("smoke", out_root=tmp_path) == list(pipeline.STAGES)
    assert pipeline.run("smoke", out_root=tmp_path) == []
    shutil.rmtree(where["results"])
    shutil.rmtree(where["tables"])
    # 04 reads 02's outputs, which came back byte for byte: it stays current
    assert pipeline.run("smoke", out_root=tmp_path) == ["02_evaluate", "03_tables"]
    (where["figures"] / "fig3_maps.png").write_text("edited")
    assert pipeline.run("smoke", out_root=tmp_path) == ["00_environments"]


def test_evaluating_without_a_policy_fails_before_any_trial(tmp_path, fake_stages):
    from mavca import cli, pipeline

    with pytest.raises(cli.CLIError, match=r"no policy at .*policy\.zip: stage 02_evaluate"):
        pipeline.run("cpu", only="02", out_root=tmp_path)
    assert fake_stages == []


def _cli(*args, cwd=None, env=None):
    return subprocess.run(
        [sys.executable, "-m", "mavca.pipeline", *args],
        capture_output=True,
        text=True,
        cwd=cwd,
        env=dict(os.environ, **(env or {})),
    )


@pytest.mark.slow
def test_an_unwritable_out_root_is_one_line_and_nothing_runs(tmp_path):
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    out = _cli("--profile", "smoke", "--out-root", str(blocker / "out"))
    assert out.returncode == 1 and out.stdout == ""
    assert out.stderr.count("\n") == 1 and "cannot write the outputs under" in out.stderr
    assert str(blocker) in out.stderr and "Traceback" not in out.stderr
    debug = _cli("--profile", "smoke", "--out-root", str(blocker / "out"), "--debug")
    assert debug.returncode == 1 and "Traceback" in debug.stderr


def test_a_relative_out_root_is_the_callers(tmp_path, monkeypatch):
    from mavca import pipeline

    monkeypatch.setenv("MAVCA_CALLER_CWD", str(tmp_path))
    assert pipeline.resolve_out_root("scratch") == tmp_path / "scratch"
    assert pipeline.resolve_out_root("/abs/olute") == Path("/abs/olute")
    assert 'MAVCA_CALLER_CWD="$PWD"' in (pipeline.ROOT / "reproduce.sh").read_text()


def test_a_failing_notebook_is_one_line_naming_the_kept_notebook(tmp_path, monkeypatch):
    import papermill as pm

    from mavca import pipeline

    def fail(source, output, **kwargs):
        Path(output).write_text("{}")
        raise pm.PapermillExecutionError(3, 3, "1/0", "ZeroDivisionError", "division by zero", [])

    monkeypatch.setattr(pm, "execute_notebook", fail)
    executed = tmp_path / "03_tables.ipynb"
    with pytest.raises(pipeline.StageError) as err:
        pipeline._execute("03_tables", {}, executed)
    failed = tmp_path / "03_tables.failed.ipynb"
    assert str(err.value) == (
        f"stage 03_tables failed: ZeroDivisionError: division by zero (the notebook: {failed})"
    )
    assert failed.exists() and not executed.exists()
    assert [p.name for p in tmp_path.iterdir()] == [failed.name]


# --- 8. training: one-line errors, honest checkpoints, one profile per run ------------------
def _train_cli(*args):
    return subprocess.run(
        [sys.executable, "-m", "mavca.train", *args], capture_output=True, text=True
    )


@pytest.mark.parametrize(
    "args, message",
    [
        (["--total-steps", "0"], "--total-steps: must be an integer >= 1, got '0'"),
        (["--seed", "-1"], "--seed: must be an integer >= 0, got '-1'"),
    ],
)
@pytest.mark.slow
def test_train_cli_refuses_bad_numbers_in_one_line(tmp_path, args, message):
    out = _train_cli("--profile", "smoke", "--out", str(tmp_path / "run"), *args)
    assert out.returncode == 2 and message in out.stderr and "Traceback" not in out.stderr
    assert not (tmp_path / "run").exists()


def test_a_negative_seed_is_refused_by_train(tmp_path):
    from mavca import train

    with pytest.raises(ValueError, match="seed must be an integer >= 0, got -1"):
        train.train("smoke", tmp_path / "run", seed=-1)


def _checkpoint(run: Path, model: bytes | None = None, buffer: bytes = b"\x80\x04N.") -> Path:
    import io
    import zipfile

    ckpt = run / "checkpoints"
    ckpt.mkdir(parents=True)
    if model is None:
        data = io.BytesIO()
        with zipfile.ZipFile(data, "w") as z:
            z.writestr("data", "{}")
        model = data.getvalue()
    (ckpt / "model_200.zip").write_bytes(model)
    (ckpt / "buffer_200.pkl").write_bytes(buffer)
    names = {"step": 200, "model": "model_200.zip", "buffer": "buffer_200.pkl"}
    (ckpt / "latest.json").write_text(json.dumps(names))
    return ckpt


@pytest.mark.parametrize("damaged", ["model", "buffer", "latest"])
def test_a_damaged_checkpoint_names_the_right_file(tmp_path, damaged):
    from mavca import train

    ckpt = _checkpoint(tmp_path / "run")
    target = {"model": "model_200.zip", "buffer": "buffer_200.pkl", "latest": "latest.json"}
    (ckpt / target[damaged]).write_bytes(b"\x00garbage")
    with pytest.raises(ValueError) as err:
        train.train("smoke", tmp_path / "run", resume=True)
    assert str(ckpt / target[damaged]) in str(err.value)
    assert ".zip.zip" not in str(err.value) and ".pkl.pkl" not in str(err.value)


def test_resume_refuses_another_profile_naming_the_keys(tmp_path):
    import yaml

    from mavca import train
    from mavca.profiles import load_profile

    _checkpoint(tmp_path / "run")
    saved = load_profile("smoke").to_dict()
    saved["sac"]["batch_size"] = 64
    saved["env"]["image_size"] = [72, 128]
    saved["total_steps"] = 100  # a resumed run may train further
    (tmp_path / "run" / "profile.yaml").write_text(yaml.safe_dump(saved))
    with pytest.raises(ValueError, match=r"differs .* in env\.image_size, sac\.batch_size;"):
        train.train("smoke", tmp_path / "run", resume=True)


def test_a_key_added_later_at_its_old_behaviour_does_not_make_a_run_stale(tmp_path):
    import yaml

    from mavca import train
    from mavca.profiles import with_changes

    old = with_changes("cpu", warm_start={"refit_epochs": 0, "refit_round_epochs": 0})
    saved = old.to_dict()
    del saved["warm_start"]["refit_epochs"]  # saved before the keys existed
    del saved["warm_start"]["refit_round_epochs"]
    saved["pretrain"]["near_weight"] = 0.0  # saved before the key was removed, at its old value
    path = tmp_path / "profile.yaml"
    path.write_text(yaml.safe_dump(saved))
    assert train.profile_differences(path, old) == []
    changed = with_changes(old, warm_start={"refit_epochs": 5, "refit_round_epochs": 2})
    assert train.profile_differences(path, changed) == [
        "warm_start.refit_epochs",
        "warm_start.refit_round_epochs",
    ]
    saved["pretrain"]["near_weight"] = 4.0  # a run that used the removed option differs
    path.write_text(yaml.safe_dump(saved))
    assert train.profile_differences(path, old) == ["pretrain.near_weight"]


def test_the_memory_guard_is_one_line(tmp_path, monkeypatch, capsys):
    from mavca import cli, memory, train

    def too_big(*args, **kwargs):
        memory.check_replay_buffer_fits(2**40, 0.5, available=2**30)

    monkeypatch.setattr(train, "train", too_big)
    assert cli.run(train.main, ["--out", str(tmp_path)], "mavca.train") == 1
    err = capsys.readouterr().err
    assert err.startswith("mavca.train: error: the replay buffer needs 1024.0 GiB")
    assert err.count("\n") == 1


# --- 9. a stopped run leaves no process behind ----------------------------------------------
# Each run gets a tag in its environment, which every process it starts inherits (workers,
# forkserver, kernels): what still carries the tag after the run ended outlived it.
def _tagged(tag: str) -> list[str]:
    """The processes whose environment holds MAVCA_RUN_TAG=tag: "pid cmdline" each."""
    found = []
    for name in os.listdir("/proc"):
        try:
            environ = Path(f"/proc/{name}/environ").read_bytes().split(b"\0")
            cmdline = Path(f"/proc/{name}/cmdline").read_bytes().replace(b"\0", b" ")
        except (OSError, ValueError):
            continue
        if f"MAVCA_RUN_TAG={tag}".encode() in environ:
            found.append(f"{name} {cmdline.decode(errors='replace')[:120]}")
    return found


def _tagged_env(tag: str) -> dict:
    root = str(Path(__file__).resolve().parents[1])
    path = os.pathsep.join(p for p in (root, os.environ.get("PYTHONPATH")) if p)
    return dict(os.environ, MAVCA_RUN_TAG=tag, PYTHONPATH=path, OMP_NUM_THREADS="1")


def _wait_for(condition, timeout: float, what: str) -> None:
    import time

    end = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > end:
            pytest.fail(f"timed out after {timeout} s waiting for {what}")
        time.sleep(0.2)


def _left_after(tag: str, seconds: float = 10.0) -> list[str]:
    """What still carries the tag `seconds` after the run ended (polled, so usually sooner)."""
    import time

    end = time.monotonic() + seconds
    while _tagged(tag) and time.monotonic() < end:
        time.sleep(0.2)
    return _tagged(tag)


def _start_tagged(args: list[str], tmp_path: Path, **kwargs) -> tuple[subprocess.Popen, str]:
    import uuid

    tag = uuid.uuid4().hex
    proc = subprocess.Popen(
        args,
        env=_tagged_env(tag),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=tmp_path,
        **kwargs,
    )
    return proc, tag


FLY_WITH_A_POOL = textwrap.dedent(
    f"""
    import sys
    from mavca import evaluation
    if __name__ == "__main__":
        evaluation.run_trials("apf", "PG", 3.5, n_trials=600, seed=0, out_dir=sys.argv[1],
                              image_size={SMALL}, progress=False, workers=2)
    """
)


@pytest.mark.parametrize("sig", ["SIGTERM", "SIGKILL"])
def test_a_stopped_evaluation_leaves_no_process(tmp_path, sig):
    """The driver, its forkserver and both workers are gone at most 10 s after the signal; the
    rows on disk are whole and the next run flies only what is missing."""
    import signal

    script = tmp_path / "fly.py"
    script.write_text(FLY_WITH_A_POOL)
    proc, tag = _start_tagged([sys.executable, str(script), str(tmp_path)], tmp_path)
    # driver + resource tracker + forkserver + 2 workers, and a first row recorded
    _wait_for(lambda: len(_tagged(tag)) >= 5 and _csv(tmp_path).exists(), 60, "the pool")
    proc.send_signal(getattr(signal, sig))
    _, err = proc.communicate(timeout=10)
    assert proc.returncode != 0
    if sig == "SIGTERM":
        assert err.strip().splitlines()[-1].endswith("stopped; run it again to resume")
    assert _left_after(tag) == []
    table, problems = evaluation.read_results(_csv(tmp_path), CELL)
    assert problems == [] and 0 < len(table) < 600 and table.seed.is_unique


def test_training_envs_end_with_a_killed_trainer(tmp_path):
    """SB3's SubprocVecEnv workers (the cpu profile trains with two) end with their trainer."""
    import signal

    script = textwrap.dedent(
        """
        import time
        from mavca.profiles import load_profile
        from mavca.vecenv import make_vec_env
        if __name__ == "__main__":
            venv = make_vec_env(load_profile("cpu"), image_size=(36, 64))
            venv.reset()
            print("ready", flush=True)
            time.sleep(600)
        """
    )
    (tmp_path / "envs.py").write_text(script)
    proc, tag = _start_tagged([sys.executable, str(tmp_path / "envs.py")], tmp_path)
    assert proc.stdout.readline() == "ready\n"
    assert len(_tagged(tag)) >= 3  # trainer + 2 env workers (+ forkserver)
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=10)
    assert _left_after(tag) == []


def test_sigterm_stops_a_cli_like_ctrl_c(tmp_path):
    """Every entry point goes through cli.run: SIGTERM is one line and exit status 143."""
    import signal

    script = textwrap.dedent(
        """
        import sys, time
        from mavca import cli
        def main(argv):
            print("ready", flush=True)
            time.sleep(600)
        sys.exit(cli.run(main, [], "mavca.demo"))
        """
    )
    proc, _ = _start_tagged([sys.executable, "-c", script], tmp_path)
    assert proc.stdout.readline() == "ready\n"
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=10)
    assert proc.returncode == 143
    assert err == "mavca.demo: stopped; run it again to resume\n"


def _smoke_out_root_with_a_policy(tmp_path: Path) -> Path:
    """An out-root whose smoke models are the committed cpu policy (same image size), so that
    stage 02 runs without training first."""
    from mavca import pipeline

    out = tmp_path / "out"
    shutil.copytree(pipeline.paths("cpu")["models"], pipeline.paths("smoke", out)["models"])
    return out


@pytest.mark.parametrize("sig", ["SIGTERM", "SIGKILL"])
def test_a_stopped_pipeline_leaves_no_process(tmp_path, sig):
    """SIGTERM or SIGKILL while stage 02's kernel flies trials on a worker pool: the pipeline,
    the kernel, its forkserver and its workers are gone at most 10 s later; SIGTERM says so in
    one line and exits 143. (./reproduce.sh execs the pipeline: its PID is the pipeline's.)"""
    import signal

    out = _smoke_out_root_with_a_policy(tmp_path)
    args = [sys.executable, "-m", "mavca.pipeline", "--profile", "smoke", "--only", "02"]
    proc, tag = _start_tagged([*args, "--out-root", str(out)], tmp_path)
    forkserver = "multiprocessing.forkserver"
    _wait_for(lambda: any(forkserver in p for p in _tagged(tag)), 90, "the kernel's pool")
    proc.send_signal(getattr(signal, sig))
    _, err = proc.communicate(timeout=20)
    if sig == "SIGTERM":
        assert proc.returncode == 143
        assert err.strip().splitlines()[-1] == "mavca.pipeline: stopped; run it again to resume"
    assert _left_after(tag) == []


# --- 10. one pipeline at a time per out-root -----------------------------------------------
HOLD = textwrap.dedent(
    """
    import sys, time
    from pathlib import Path
    from mavca import pipeline
    with pipeline.hold_out_root(Path(sys.argv[1]), "smoke") as mark:
        mark("01_train")
        print("holding", flush=True)
        time.sleep(600)
    """
)


def test_a_busy_out_root_is_refused_with_its_holder_and_taken_over_once_it_dies(tmp_path):
    import signal

    from mavca import pipeline

    holder, _ = _start_tagged([sys.executable, "-c", HOLD, str(tmp_path)], tmp_path)
    assert holder.stdout.readline() == "holding\n"
    out = _cli("--profile", "smoke", "--no-wait", "--out-root", str(tmp_path))
    assert out.returncode == 1 and out.stdout == ""
    assert out.stderr == (
        f"mavca.pipeline: error: out-root {tmp_path} is in use by PID {holder.pid} "
        "(profile smoke, stage 01_train); not waiting (--no-wait) (--debug shows the traceback)\n"
    )
    holder.send_signal(signal.SIGKILL)  # no clean-up: the kernel drops its flock
    holder.wait(timeout=10)
    with pipeline.hold_out_root(tmp_path, "smoke", wait=False):
        assert json.loads((tmp_path / pipeline.HOLDER).read_text())["pid"] == os.getpid()
    assert not (tmp_path / pipeline.HOLDER).exists()


def test_a_second_pipeline_waits_saying_for_whom(tmp_path, fake_stages, capsys):
    import threading
    import time

    from mavca import pipeline

    holder, _ = _start_tagged([sys.executable, "-c", HOLD, str(tmp_path)], tmp_path)
    assert holder.stdout.readline() == "holding\n"
    threading.Timer(2.0, holder.kill).start()
    t0 = time.monotonic()
    assert pipeline.run("smoke", out_root=tmp_path) == list(pipeline.STAGES)
    assert time.monotonic() - t0 > 1.5
    holder.wait(timeout=10)
    waiting = [line for line in capsys.readouterr().out.splitlines() if "in use" in line]
    assert waiting == [
        f"waiting: out-root {tmp_path} is in use by PID {holder.pid} "
        "(profile smoke, stage 01_train)"
    ]


@pytest.mark.slow
def test_two_pipelines_on_one_out_root_train_each_seed_once(tmp_path):
    """Two `--only 01` smoke runs 3 s apart on one out-root (smoke retrains): the second waits,
    then finds the stage current. Both exit 0; every seed has one training segment."""
    import time

    from mavca import pipeline

    args = [sys.executable, "-m", "mavca.pipeline", "--profile", "smoke", "--only", "01"]
    first, _ = _start_tagged([*args, "--out-root", str(tmp_path)], tmp_path)
    time.sleep(3)
    second, _ = _start_tagged([*args, "--out-root", str(tmp_path)], tmp_path)
    outs = [p.communicate(timeout=300) for p in (first, second)]
    assert [first.returncode, second.returncode] == [0, 0], [err[-2000:] for _, err in outs]
    assert "[01_train] up to date, skipped" in outs[1][0]
    assert f"is in use by PID {first.pid} (profile smoke" in outs[1][0]
    models = pipeline.paths("smoke", tmp_path)["models"]
    for seed_dir in [models, *sorted(models.glob("seeds/seed_*"))]:
        info = json.loads((seed_dir / "train_info.json").read_text())
        assert [(s["from_step"], s["to_step"]) for s in info["segments"]] == [(0, 300)]


# --- 11. a rerun changes no byte -------------------------------------------------------------
@pytest.mark.slow
def test_a_rerun_writes_the_same_executed_notebook(tmp_path):
    """Stage 00 (pybullet's renders) run twice from scratch: the same bytes. pybullet's C-level
    prints ("argv[0]=", its build time) once landed in cell outputs in timing-dependent chunks.
    The pipeline runs as from a shell: ipykernel does not capture file descriptor output when
    it sees PYTEST_CURRENT_TEST, which would hide the problem."""
    from mavca import pipeline

    where = pipeline.paths("smoke", tmp_path)
    executed = where["executed"] / "00_environments.ipynb"
    env = _tagged_env("rerun")
    env.pop("PYTEST_CURRENT_TEST", None)
    args = [sys.executable, "-m", "mavca.pipeline", "--profile", "smoke", "--only", "00"]
    runs = []
    for _ in range(2):
        (where["stamps"] / "00_environments.json").unlink(missing_ok=True)
        out = subprocess.run(
            [*args, "--out-root", str(tmp_path)], env=env, capture_output=True, text=True
        )
        assert out.returncode == 0, out.stderr[-2000:]
        runs.append(executed.read_bytes())
    assert b"argv[0]" not in runs[0] and b"build time" not in runs[0]
    assert runs[1] == runs[0]


def test_outputs_with_variable_names_are_stamped(tmp_path):
    """fig5_<scenario>.png and the trial videos (04), the seeds' logs (01): each is in its
    stage's stamp, so deleting or editing one makes the stage run again."""
    from mavca import pipeline

    where = pipeline.paths("smoke", tmp_path)
    for name in ("fig5_PG.png", "trial_sac_PG_v3.5_seed0.mp4", "across_seeds.png"):
        (where["figures"] / name).parent.mkdir(parents=True, exist_ok=True)
        (where["figures"] / name).write_text("x")
    (where["models"] / "seeds" / "seed_1").mkdir(parents=True)
    (where["models"] / "seeds" / "seed_1" / "progress.csv").write_text("x")
    figures = pipeline.stage_outputs("04_figures", where)
    assert {p.name for p in figures} >= {"fig5_PG.png", "trial_sac_PG_v3.5_seed0.mp4"}
    assert where["models"] / "seeds" / "seed_1" / "progress.csv" in pipeline.stage_outputs(
        "01_train", where
    )


# --- 12. errors name what the user gave ------------------------------------------------------
def test_a_missing_policy_is_named_as_given(tmp_path):
    from mavca import cli

    missing = tmp_path / "policy.zip"
    with pytest.raises(FileNotFoundError) as err:
        evaluation.load_policy(str(missing))
    assert cli.describe(err.value) == f"no saved policy: {missing}"
    with pytest.raises(FileNotFoundError, match="no saved policy"):
        evaluation.run_trials("sac", "PG", 3.5, n_trials=1, policy=missing, out_dir=tmp_path)
