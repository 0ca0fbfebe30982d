"""Profiles: the shipped files load and are what they claim; bad keys and values are
ValueErrors naming the valid ones; changes are checked like the files."""

import dataclasses
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from mavca import profiles as P


@pytest.mark.parametrize("name", P.PROFILE_NAMES)
def test_shipped_profiles_are_valid(name):
    p = P.load_profile(name)
    assert p.name == name
    assert p.policy.net_arch == (256, 128, 64)
    assert p.env.v_d == 2.0


@pytest.mark.parametrize("name", P.PROFILE_NAMES)
def test_to_dict_gives_back_the_file(name):
    raw = yaml.safe_load((P.PROFILES_DIR / f"{name}.yaml").read_text())
    plain = P.load_profile(name).to_dict()
    assert {key: plain[key] for key in raw} == raw  # optional sections left out: their default
    assert P.load_profile(plain) == P.load_profile(raw) == P.load_profile(name)


def test_paper_profile_is_the_paper():
    p = P.load_profile("paper")
    assert p.policy.extractor == "resnet34"
    assert p.env.image_size == (144, 256)
    assert p.sac.batch_size == 256 and p.total_steps == 1_000_000


def test_unknown_profile_names_the_valid_ones():
    with pytest.raises(ValueError, match="smoke, cpu, paper"):
        P.load_profile("gpu")


@pytest.mark.parametrize("bad", ["fast", "", "CPU"])
def test_unknown_profile_name_names_the_valid_ones(bad):
    with pytest.raises(ValueError, match="smoke, cpu, paper"):
        P.check_profile_name(bad)


def test_profile_key_errors():
    p = P.load_profile("smoke").to_dict()
    del p["sac"]["batch_size"]
    with pytest.raises(ValueError, match=r"sac: missing keys \['batch_size'\]"):
        P.load_profile(p)
    p = P.load_profile("smoke").to_dict()
    p["sac"]["batchsize"] = 3
    with pytest.raises(ValueError, match=r"unknown keys \['batchsize'\]"):
        P.load_profile(p)
    p = P.load_profile("smoke").to_dict()
    p["sac"]["batch_size"] = "big"
    with pytest.raises(ValueError, match="sac.batch_size must be int"):
        P.load_profile(p)
    p = P.load_profile("smoke").to_dict()
    p["policy"]["extractor"] = "vgg"
    with pytest.raises(ValueError, match="valid: resnet34, compact, pretrained"):
        P.load_profile(p)
    p = P.load_profile("smoke").to_dict()
    p["pretrain"] = None
    with pytest.raises(ValueError, match="pretrain"):
        P.load_profile(p)


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"device": "tpu"}, "valid: cpu, cuda, auto"),
        ({"env": {"vec_env": "ray"}}, "valid: dummy, subproc"),
        ({"env": {"image_size": [36]}}, "env.image_size must be a list of 2 values"),
        ({"env": {"image_size": [4, 64]}}, "integers >= 8"),
        ({"sac": {"gamma": "0.9"}}, "sac.gamma must be float"),
        ({"sac": {"ent_coef": True}}, "sac.ent_coef must be str or float"),
        ({"eval": {"freq": 0}}, "eval.freq must be positive"),
        ({"memory_fraction": 1.5}, r"memory_fraction must be in \(0, 1\]"),
        ({"pipeline": {"tabels": {}}}, r"unknown keys \['tabels'\].*'tables'"),
        ({"pipeline": {"evaluate": {"methods": ["apf", "ppo"]}}}, "valid: apf, sac, apf_est"),
        ({"policy": {"extractor_kwargs": {"features": 8}}}, "leave extractor_kwargs"),
        ({"pretrain": {"head": "conv"}}, "valid: linear, grid"),
        ({"pretrain": {"embed_dim": 64}}, "embed_dim must be rows \\* cols = 32"),
    ],
)
def test_bad_values_name_the_valid_ones(changes, message):
    with pytest.raises(ValueError, match=message):
        P.with_changes("smoke", **changes)


def test_expert_clearance_gain_is_checked_and_reaches_the_expert():
    from mavca.imitation import collect_kwargs

    with pytest.raises(ValueError, match=r"expert_clearance_gain must be >= 0"):
        P.with_changes("cpu", warm_start={"expert_clearance_gain": -1.0})
    assert collect_kwargs(P.load_profile("cpu"))["expert"]["clearance_gain"] == 12.0
    prof = P.with_changes("cpu", warm_start={"expert_clearance_gain": 4.0})
    assert collect_kwargs(prof)["expert"]["clearance_gain"] == 4.0


def test_expert_path_gain_and_structure_clearance_are_checked_and_reach_the_expert():
    from mavca.imitation import collect_kwargs

    with pytest.raises(ValueError, match=r"expert_path_gain must be >= 0"):
        P.with_changes("cpu", warm_start={"expert_path_gain": -0.1})
    with pytest.raises(ValueError, match=r"expert_path_room must be >= 0"):
        P.with_changes("cpu", warm_start={"expert_path_room": -1.0})
    shipped = collect_kwargs(P.load_profile("cpu"))["expert"]
    assert shipped["path_gain"] == 0.1 and shipped["structure_clearance"] is True
    assert shipped["path_room"] == 1.5
    prof = P.with_changes(
        "cpu", warm_start={"expert_path_gain": 0.3, "expert_structure_clearance": False}
    )
    kwargs = collect_kwargs(prof)["expert"]
    assert kwargs["path_gain"] == 0.3 and kwargs["structure_clearance"] is False


def test_with_changes_updates_only_what_it_names_and_profiles_are_frozen():
    p = P.with_changes("cpu", sac={"batch_size": 32, "gamma": 1}, total_steps=10)
    assert p.sac.batch_size == 32 and p.sac.gamma == 1.0 and isinstance(p.sac.gamma, float)
    assert p.total_steps == 10 and p.sac.tau == P.load_profile("cpu").sac.tau
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.sac.batch_size = 64
    # several changes are checked together: compact without a pretrain section (nor the warm
    # start, which needs it) is valid
    q = P.with_changes("cpu", policy={"extractor": "compact"}, pretrain=None, warm_start=None)
    assert q.pretrain is None and not q.pretrained
    with pytest.raises(ValueError, match="warm_start"):
        P.with_changes("cpu", policy={"extractor": "compact"}, pretrain=None)


def test_gym_kwargs_of_the_env_section():
    env = P.load_profile("cpu").env
    kwargs = env.gym_kwargs(with_depth=True)
    assert kwargs == {
        "scenario": "train",
        "v_d": 2.0,
        "image_size": (36, 64),
        "eval_noise": True,
        "with_depth": True,
    }


def test_warm_start_expert_carries_every_expert_setting():
    changes = {
        "expert_temperature": 3.0,
        "expert_clearance_gain": 8.0,
        "expert_path_gain": 0.3,
        "expert_structure_clearance": False,
        "expert_path_room": 1.5,
    }
    expert = P.with_changes("cpu", warm_start=changes).warm_start.expert()
    got = (
        expert.temperature,
        expert.clearance_gain,
        expert.path_gain,
        expert.structure_clearance,
        expert.path_room,
    )
    assert got == tuple(changes.values())


@pytest.mark.parametrize("dotted", sorted(P.REMOVED_KEYS))
def test_a_removed_key_loads_at_its_old_value_only(dotted):
    section, key = dotted.split(".")
    saved = P.load_profile("cpu").to_dict()
    saved[section][key] = P.REMOVED_KEYS[dotted]
    assert P.load_profile(saved) == P.load_profile("cpu")
    saved[section][key] = 1.5
    with pytest.raises(ValueError, match=rf"{dotted} was removed .* got 1.5"):
        P.load_profile(saved)


SHIPPED = sorted((Path(__file__).resolve().parents[1] / "data" / "models").rglob("profile.yaml"))


@pytest.mark.parametrize("saved", SHIPPED, ids=lambda p: p.parent.name)
def test_a_shipped_models_profile_loads_and_is_its_profile_today(saved):
    from mavca.checkpoints import profile_differences

    run = P.load_profile(str(saved))
    assert profile_differences(saved, P.with_changes(run.name, seed=run.seed)) == []


def test_shipped_models_have_profiles():
    assert len(SHIPPED) >= 4  # data/models/cpu and its three training seeds


def test_profiles_import_without_torch():
    code = "import mavca.profiles, sys; assert 'torch' not in sys.modules, 'torch imported'"
    root = Path(__file__).resolve().parents[1]
    done = subprocess.run([sys.executable, "-c", code], cwd=root, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr


def test_the_network_choices_are_those_the_policy_implements():
    from mavca import policy

    assert tuple(policy.EXTRACTORS) == P.EXTRACTOR_NAMES
    assert policy.ENCODER_DRIVERS == P.ENCODER_DRIVERS and policy.DEPTH_HEADS == P.DEPTH_HEADS
