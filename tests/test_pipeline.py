"""The pipeline: argument checking, and the smoke profile end to end through papermill."""

import json
import subprocess
import sys

import pytest

from mavca import pipeline
from mavca.profiles import PROFILE_NAMES


def test_stage_names():
    assert pipeline.check_stage("02") == "02_evaluate"
    assert pipeline.check_stage("3") == "03_tables"
    assert pipeline.check_stage("figures") == "04_figures"
    with pytest.raises(ValueError, match="00_environments, 01_train"):
        pipeline.check_stage("05")


@pytest.mark.slow
def test_cli_rejects_bad_arguments():
    for args in (["--profile", "nope"], ["--only", "plots"]):
        out = subprocess.run(
            [sys.executable, "-m", "mavca.pipeline", *args], capture_output=True, text=True
        )
        assert out.returncode == 2 and "valid" in out.stderr


def test_every_profile_gives_every_stage_its_parameters():
    for profile in PROFILE_NAMES:
        for stage in pipeline.STAGES:
            params = pipeline.stage_parameters(profile, stage)
            assert params["profile"] == profile
            assert all(
                v.endswith(profile) for k, v in params.items() if k in ("figures", "results")
            )


def test_a_parameter_the_notebook_does_not_declare_is_an_error(monkeypatch):
    import yaml

    real = yaml.safe_load

    def with_typo(text):
        spec = real(text)
        spec.setdefault("pipeline", {}).setdefault("evaluate", {})["n_trails"] = 3
        return spec

    monkeypatch.setattr(yaml, "safe_load", with_typo)
    with pytest.raises(ValueError, match="n_trails.*valid:.*n_trials"):
        pipeline.stage_parameters("cpu", "02_evaluate")


def test_apf_est_on_a_policy_without_a_depth_encoder_stops_before_any_stage(monkeypatch, tmp_path):
    """The paper profile's ResNet-34 policy has no proximity grid for APF-CATF to fly on."""
    import yaml

    real = yaml.safe_load

    def with_apf_est(text):
        spec = real(text)
        if spec.get("name") == "paper":
            spec["pipeline"]["evaluate"]["methods"] = ["apf", "sac", "apf_est"]
        return spec

    monkeypatch.setattr(yaml, "safe_load", with_apf_est)
    with pytest.raises(pipeline.cli.CLIError, match="'apf_est'.*'resnet34' has none"):
        pipeline.preflight("paper", ["02_evaluate"], False, tmp_path)


@pytest.mark.slow
def test_smoke_pipeline_runs_end_to_end_then_skips(tmp_path):
    ran = pipeline.run("smoke", out_root=tmp_path)
    assert ran == list(pipeline.STAGES)
    where = pipeline.paths("smoke", tmp_path)
    for stage in pipeline.STAGES:
        executed = json.loads((where["executed"] / f"{stage}.ipynb").read_text())
        assert executed["metadata"]["papermill"]["parameters"]["profile"] == "smoke"
    assert (where["tables"] / "table1.md").read_text().count("|") > 10
    assert (where["figures"] / "fig3_scenarios.png").stat().st_size > 10_000
    assert (where["figures"] / "sr_bars.png").exists()
    from mavca import evaluation, models

    # the policy stage 01 trained is a deployable pixel policy at the smoke profile's size
    assert evaluation.policy_image_size(models.load(where["models"])) == (36, 64)
    assert pipeline.run("smoke", out_root=tmp_path) == []  # nothing changed: all skipped
    assert pipeline.run("smoke", only="03", out_root=tmp_path) == []
