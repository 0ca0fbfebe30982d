"""Warm start from the privileged expert: collection, behaviour cloning, and SAC resuming it."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch as th
import yaml
from stable_baselines3 import SAC

from mavca import imitation
from mavca.envs import TeleopEnv
from mavca.profiles import load_profile
from mavca.train import train

WARM = {
    "demo_steps": 60,
    "dagger_rounds": 1,
    "dagger_steps": 30,
    "beta": 0.5,
    "speeds": [2.0, 3.5],
    "noise_std": [0.0, 0.3],
    "noise_rho": 0.8,
    "bc_epochs": 3,
    "bc_batch_size": 16,
    "bc_learning_rate": 1.0e-3,
    "log_std": -2.0,
    "critic_warmup_steps": 5,
    "bc_weight": 0.4,
    "workers": 1,
    "refit_epochs": 0,
    "refit_round_epochs": 0,
    "expert_temperature": 6.0,
    "expert_clearance_gain": 4.0,
    "expert_path_gain": 0.0,
    "expert_structure_clearance": True,
    "expert_path_room": 0.0,
}


def _profile(**changes):
    from importlib.resources import files

    spec = yaml.safe_load((files("mavca") / "profiles" / "smoke.yaml").read_text())
    spec["warm_start"] = dict(WARM, **changes)
    spec["total_steps"] = 40
    spec["sac"]["learning_starts"] = 10
    return load_profile(spec)


def test_collect_labels_every_step_with_the_expert_and_keeps_transitions():
    data = imitation.collect(
        0, 25, (36, 64), (4, 8), 20.0, speeds=(2.0, 2.0), noise_std=(0.2, 0.2), noise_rho=0.5
    )
    n = len(data["action"])
    assert n == 25 and data["image"].shape == (n, 36, 64, 3) and data["target"].shape == (n, 4, 8)
    assert np.all(np.abs(data["action"]) <= 1.0) and np.all(np.abs(data["executed"]) <= 1.0)
    assert not np.allclose(data["action"], data["executed"])  # the perturbation was flown
    assert np.allclose(data["next_state"][:-1], data["state"][1:])  # one episode, in order


def test_collect_flies_the_expert_it_is_given():
    with pytest.raises(ValueError, match="temperature must be >= 0"):
        imitation.collect(0, 5, (36, 64), (4, 8), 20.0, (2.0, 2.0), expert={"temperature": -1})
    kwargs = dict(speeds=(2.0, 2.0), noise_std=(0.0, 0.0))
    argmin = imitation.collect(0, 5, (9, 16), (4, 8), 20.0, expert={"temperature": 0.0}, **kwargs)
    softmin = imitation.collect(0, 5, (9, 16), (4, 8), 20.0, expert={"temperature": 6.0}, **kwargs)
    assert not np.allclose(argmin["action"], softmin["action"])


def test_fit_actor_reduces_the_imitation_error():
    model = SAC("MlpPolicy", "Pendulum-v1", policy_kwargs={"net_arch": [32, 32]}, buffer_size=1)
    actor = imitation.Actor(model.policy.actor)
    x = np.random.default_rng(0).normal(size=(512, 3)).astype(np.float32)
    y = np.tanh(x[:, :1] - x[:, 1:2])
    losses = imitation.fit_actor(actor, x, y, epochs=20, batch_size=64, learning_rate=3e-3)
    assert losses[-1] < 0.2 * losses[0]
    with th.no_grad():
        sb3 = model.policy.actor(th.as_tensor(x[:4]), deterministic=True)  # squashed, in [-1, 1]
        assert th.allclose(actor(th.as_tensor(x[:4])), sb3)


@pytest.mark.slow
def test_train_with_a_warm_start_evaluates_it_first_and_ships(tmp_path):
    prof = _profile()
    path = train(prof, tmp_path, progress_bar=False)
    report = json.loads((tmp_path / "warm_start.json").read_text())
    assert report["demos"]["steps"] == 60 and len(report["rounds"]) == 2
    assert report["rounds"][1]["samples"] == 90
    steps = [int(r["step"]) for r in _eval_rows(tmp_path)]
    assert steps[0] == 0  # the warm-started actor is a checkpoint candidate
    # the deployable pixel policy acts as the trained feature model on the encoder's features
    from mavca.checkpoints import latest_checkpoint
    from mavca.heldout import Controller
    from mavca.policy import load_depth_encoder

    ckpt = tmp_path / "checkpoints"
    final = SAC.load(ckpt / latest_checkpoint(ckpt)["model"], device="cpu")
    pixel = SAC.load(path, device="cpu")
    on_features = Controller(final, load_depth_encoder(tmp_path / "encoder.pt"))
    env = TeleopEnv(image_size=tuple(prof.env.image_size))
    obs, _ = env.reset(seed=0)
    for _ in range(3):
        expected = on_features(obs)
        assert np.allclose(pixel.predict(obs, deterministic=True)[0], expected, atol=1e-5)
        obs = env.step(expected)[0]
    env.close()
    with np.load(tmp_path / "transitions.npz") as z:
        assert len(z["reward"]) == 90 and z["obs"].shape[1] == z["next_obs"].shape[1]
    # shipping compresses the zip's members, and the weights are the same
    import zipfile

    from mavca import models
    from mavca.evaluation import policy_fingerprint

    shipped = models.ship(tmp_path, tmp_path / "shipped", "smoke")
    with zipfile.ZipFile(shipped) as z:
        assert {i.compress_type for i in z.infolist()} == {zipfile.ZIP_LZMA}
    best = SAC.load(tmp_path / "best_policy.zip", device="cpu")
    assert policy_fingerprint(models.load(tmp_path / "shipped")) == policy_fingerprint(best)


@pytest.mark.slow
def test_warm_start_refits_the_encoder_on_the_dagger_frames(tmp_path):
    from mavca.imitation import warm_start

    report = warm_start(_profile(refit_epochs=2), tmp_path, log=lambda *_: None)
    refit = report["refit"]
    assert refit["n_extra"] == 30  # every DAgger frame
    assert refit["val_mse"] != report["encoder"]["val_mse"]  # the fit went on
    assert refit["n_val"] == report["encoder"]["n_val"]  # validated on the same frames
    assert report["rounds"][-1]["round"] == "refit" and report["rounds"][-1]["samples"] == 90
    with np.load(tmp_path / "transitions.npz") as z:
        assert len(z["reward"]) == 90
        features = z["obs"]
    # the shipped features are the refitted encoder's
    from mavca.policy import load_depth_encoder
    from mavca.vecenv import encode_batch

    demos = imitation.collect_demonstrations(_profile(), 60, 1, 0)
    encoder = load_depth_encoder(tmp_path / "encoder.pt")
    again = encode_batch(encoder, demos["image"], demos["state"])
    assert np.allclose(features[:60], again, atol=1e-5)
    with pytest.raises(ValueError, match="refit_epochs must be >= 0"):
        _profile(refit_epochs=-1)


@pytest.mark.slow
def test_warm_start_refits_the_encoder_between_dagger_rounds(tmp_path):
    from mavca.imitation import warm_start
    from mavca.policy import load_depth_encoder
    from mavca.vecenv import encode_batch

    prof = _profile(dagger_rounds=2, refit_round_epochs=1)
    report = warm_start(prof, tmp_path, log=lambda *_: None)
    first, last = report["rounds"][0], report["rounds"][1]
    assert "encoder_val_r2" in first  # refitted before the second round was flown
    assert "encoder_val_r2" not in last and "refit" not in report  # none after the last
    assert first["encoder_val_r2"] != report["encoder"]["val_r2"]
    with np.load(tmp_path / "transitions.npz") as z:
        assert len(z["reward"]) == 120
        features = z["obs"]
    demos = imitation.collect_demonstrations(prof, 60, 1, 0)
    encoder = load_depth_encoder(tmp_path / "encoder.pt")  # the refitted one, re-encoded with
    assert np.allclose(
        features[:60], encode_batch(encoder, demos["image"], demos["state"]), atol=1e-5
    )
    with pytest.raises(ValueError, match="refit_round_epochs must be >= 0"):
        _profile(refit_round_epochs=-1)


def _eval_rows(out):
    import csv

    with open(out / "eval.csv") as f:
        return list(csv.DictReader(f))


def test_warm_start_needs_the_pretrained_extractor():
    with pytest.raises(ValueError, match="warm_start"):
        _profile(beta=1.5)


@pytest.mark.slow
def test_bc_term_pulls_the_actor_to_the_expert_labels_and_is_not_saved(tmp_path):
    from mavca.bc_sac import BCRegularizedSAC

    def fitted(weight: float) -> float:
        model = BCRegularizedSAC(
            "MlpPolicy",
            "Pendulum-v1",
            policy_kwargs={"net_arch": [32, 32]},
            seed=0,
            learning_starts=0,
            batch_size=64,
            buffer_size=500,
        )
        model.learn(200)  # fills the buffer (and trains as SAC: no demonstrations yet)
        rng = np.random.default_rng(0)
        obs = rng.normal(size=(256, 3)).astype(np.float32)
        labels = np.full((256, 1), 0.8, np.float32)
        model.set_demonstrations(obs, labels, weight)
        model.train(gradient_steps=300, batch_size=64)
        with th.no_grad():
            mean = model.actor(th.as_tensor(obs), deterministic=True).numpy()
        model.save(tmp_path / f"m{weight}.zip")
        return float(np.mean((mean - labels) ** 2)), model

    err_bc, model = fitted(50.0)
    err_sac, _ = fitted(0.0)
    assert err_bc < 0.01 < err_sac
    loaded = BCRegularizedSAC.load(tmp_path / "m50.0.zip")
    assert loaded.demo_obs is None  # the demonstrations stay in transitions.npz


@pytest.mark.slow
def test_offline_features_equal_those_flown_across_episode_and_worker_ends(tmp_path):
    """The next-step features rebuilt from each frame once (`_features`) are those the DAgger
    actor saw when it flew, across collisions and the ends of both workers' collections."""
    from mavca.policy import save_depth_encoder
    from mavca.pretrain import build_encoder

    prof = _profile()
    th.manual_seed(0)
    encoder = build_encoder(prof).eval()
    save_depth_encoder(encoder, tmp_path / "encoder.pt")
    n_features = encoder.embed_dim + 12
    actor = imitation.Actor(imitation.feature_model(prof, n_features, 0).policy.actor)
    th.save(actor.eval(), tmp_path / "actor.pt")
    kwargs = imitation.collect_kwargs(prof)
    flown = imitation.collect_parallel(
        70,
        2,
        0,
        actor_path=str(tmp_path / "actor.pt"),
        encoder_path=str(tmp_path / "encoder.pt"),
        beta=0.0,
        keep_frames=True,
        **kwargs,
    )
    ends = flown["frame_end"]
    episodes = flown["terminated"] | flown["truncated"]
    assert flown["stats"][0] >= 3 and ends.sum() == len(flown["end_image"])
    assert ends.sum() > episodes.sum() and np.all(ends[episodes])  # worker ends too
    assert np.allclose(flown["next_state"][~ends], flown["state"][1:][~ends[:-1]])
    offline = imitation._features(flown, encoder)
    assert np.allclose(offline["feature"], flown["feature"], atol=1e-5)
    assert np.allclose(offline["next_feature"], flown["next_feature"], atol=1e-5)


@pytest.mark.slow
def test_an_interrupted_warm_start_resumes_to_the_uninterrupted_result(tmp_path, monkeypatch):
    from mavca.imitation import WARM_STATE, warm_start

    prof = _profile(dagger_rounds=2, refit_round_epochs=1, refit_epochs=1)
    whole = warm_start(prof, tmp_path / "whole", log=lambda *_: None)
    assert not (tmp_path / "whole" / WARM_STATE).exists()  # removed once done

    calls = []
    collect = imitation.collect_parallel

    def killed_in_the_second_dagger_round(*args, **kwargs):
        calls.append(1)
        if len(calls) == 3:  # demonstrations, round 0, then round 1
            raise KeyboardInterrupt
        return collect(*args, **kwargs)

    monkeypatch.setattr(imitation, "collect_parallel", killed_in_the_second_dagger_round)
    out = tmp_path / "cut"
    with pytest.raises(KeyboardInterrupt):
        warm_start(prof, out, log=lambda *_: None)
    monkeypatch.setattr(imitation, "collect_parallel", collect)
    assert not (out / "warm_start.json").exists()
    with pytest.raises(ValueError, match="unfinished warm start.*DAgger round 0.*resume=True"):
        warm_start(prof, out, log=lambda *_: None)
    with pytest.raises(ValueError, match="warm_start.beta"):
        warm_start(
            _profile(dagger_rounds=2, refit_round_epochs=1, refit_epochs=1, beta=0.3),
            out,
            log=lambda *_: None,
            resume=True,
        )

    logs = []
    resumed = warm_start(prof, out, log=logs.append, resume=True)
    assert logs[0].startswith("[warm] resumed after DAgger round 0")
    assert [r["round"] for r in resumed["rounds"]] == [0, 1, 2, "refit"]
    for a, b in zip(whole["rounds"], resumed["rounds"], strict=True):
        assert {k: v for k, v in a.items() if k != "seconds"} == {
            k: v for k, v in b.items() if k != "seconds"
        }
    assert resumed["refit"] == whole["refit"] and len(resumed["resumed_at"]) == 1
    with (
        np.load(tmp_path / "whole" / "transitions.npz") as z,
        np.load(out / "transitions.npz") as y,
    ):
        assert z.files == y.files
        for k in z.files:
            assert np.array_equal(z[k], y[k]), k
    a, b = (
        SAC.load(d / "warm_model.zip", device="cpu").policy.actor for d in (tmp_path / "whole", out)
    )
    for (name, x), y in zip(a.state_dict().items(), b.state_dict().values(), strict=True):
        assert th.equal(x, y), name
    assert not (out / WARM_STATE).exists()
