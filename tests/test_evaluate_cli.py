"""`python -m mavca.evaluation`: the documented example runs, bad choices are one line."""

import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest

from mavca import evaluate_cli

ROOT = Path(__file__).resolve().parents[1]


def test_the_documented_apf_example_writes_a_row_and_prints_sr(tmp_path):
    out = tmp_path / "eval"
    cmd = [sys.executable, "-m", "mavca.evaluation", "--method", "apf", "--scenarios", "PG"]
    cmd += ["--speeds", "3.5", "--trials", "1", "--no-progress", "--out-root", str(out)]
    done = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    rows = pd.read_csv(out / "apf_PG_v3.5.csv")
    assert len(rows) == 1 and rows.seed.tolist() == [0]
    header = next(line for line in done.stdout.splitlines() if "SR" in line)
    assert header.split()[:4] == ["method", "scenario", "v_d", "SR"]
    sr_line = next(line for line in done.stdout.splitlines() if line.split()[:2] == ["apf", "PG"])
    assert float(sr_line.split()[3]) == float(rows.success.iloc[0])


def test_seed_and_no_trajectories_fly_the_given_seeds_and_keep_rows_only(tmp_path):
    out = tmp_path / "eval"
    argv = ["--method", "apf", "--scenarios", "PG", "--speeds", "3.5", "--trials", "2"]
    argv += ["--seed", "10", "--no-trajectories", "--no-progress", "--out-root", str(out)]
    table = evaluate_cli.main(argv)
    rows = pd.read_csv(out / "apf_PG_v3.5.csv")
    assert rows.seed.tolist() == [10, 11] and int(table.n_trials.iloc[0]) == 2
    assert not (out / "trajectories").exists()


def test_help_names_every_option():
    text = evaluate_cli.parser().format_help()
    for option in ("--policy", "--method", "--scenarios", "--speeds", "--trials", "--workers"):
        assert option in text
    assert "--out-root" in text and "TL1" in text and "empty" in text


@pytest.mark.parametrize(
    ("argv", "named"),
    [
        (["--method", "apf", "--scenarios", "XX"], "'TL1', 'TL2'"),
        (["--method", "apf", "--speeds", "fast"], "positive numbers"),
        (["--method", "pid"], "'apf', 'sac', 'apf_est'"),
        (["--scenarios", "PG"], "--policy PATH"),
        (["--method", "apf_est"], "--policy PATH (method apf_est)"),
        (["--method", "apf", "--trials", "0"], "--trials must be an integer >= 1"),
        (["--method", "apf", "--seed", "-1"], "--seed must be an integer >= 0"),
    ],
)
def test_a_bad_choice_is_one_line_naming_the_valid_ones(argv, named, capsys, tmp_path):
    status = evaluate_cli.run([*argv, "--out-root", str(tmp_path)])
    err = capsys.readouterr().err
    assert status == 1 and err.count("\n") == 1
    assert err.startswith("mavca.evaluation: error: ") and named in err
    assert not any(tmp_path.iterdir())  # nothing flown, nothing written
