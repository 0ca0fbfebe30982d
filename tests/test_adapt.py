"""DAgger of a trained student's actor on its own frozen encoder (mavca.adapt)."""

from __future__ import annotations

import dataclasses
import zipfile

import numpy as np
import pytest
import torch as th
from stable_baselines3 import SAC
from test_imitation import _profile  # tests/, on sys.path as pytest runs them

from mavca import imitation
from mavca.adapt import adapt, round_policy
from mavca.envs import TeleopEnv
from mavca.randomization import load_settings
from mavca.vecenv import encode_batch


@pytest.fixture(scope="module")
def smoke_policy(tmp_path_factory):
    """A warm-started smoke policy (pixel SAC with a frozen depth encoder) and its profile."""
    prof = _profile()  # test_imitation's: the smoke profile with a tiny warm start
    out = tmp_path_factory.mktemp("warm")
    imitation.warm_start(prof, out, log=lambda *_: None)
    return prof, out / "warm_policy.zip"


def _params(module: th.nn.Module) -> list[np.ndarray]:
    return [p.detach().numpy().copy() for p in module.parameters()]


@pytest.mark.slow
def test_adapt_refits_the_actor_only_and_resumes(smoke_policy, tmp_path):
    prof, policy = smoke_policy
    before = SAC.load(policy, device="cpu")
    report = adapt(policy, tmp_path, prof, rounds=1, demo_steps=30, dagger_steps=20, log=print)
    assert [r["samples"] for r in report["rounds"]] == [30, 50]
    after = SAC.load(tmp_path / "policy.zip", device="cpu")
    with zipfile.ZipFile(tmp_path / "policy.zip") as z:  # compressed as shipped policies are
        assert {i.compress_type for i in z.infolist()} == {zipfile.ZIP_LZMA}
    actor_b, actor_a = before.policy.actor, after.policy.actor
    changed = [
        not np.allclose(a, b) for a, b in zip(_params(actor_a.mu), _params(actor_b.mu), strict=True)
    ]
    assert any(changed)
    same = zip(
        _params(actor_a.features_extractor), _params(actor_b.features_extractor), strict=True
    )
    assert all(np.array_equal(a, b) for a, b in same)  # the encoder is frozen
    same = zip(_params(after.policy.critic), _params(before.policy.critic), strict=True)
    assert all(np.array_equal(a, b) for a, b in same)

    # the shipped policy flies the fitted actor on the encoder's features
    env = TeleopEnv(image_size=tuple(prof.env.image_size))
    obs, _ = env.reset(seed=3)
    env.close()
    fitted = th.load(tmp_path / "actor_1.pt", weights_only=False)
    encoder = actor_a.features_extractor.encoder
    with th.no_grad():
        feature = th.as_tensor(encode_batch(encoder, obs["image"][None], obs["state"][None]))
        expected = fitted(feature).numpy()[0]
    action, _ = after.predict(obs, deterministic=True)
    assert np.allclose(action, expected, atol=1e-5)

    # resume: the rounds' data is read back, the fit redone the same way
    mtime = (tmp_path / "round_1.npz").stat().st_mtime_ns
    (tmp_path / "actor_1.pt").unlink()
    (tmp_path / "policy.zip").unlink()
    adapt(policy, tmp_path, prof, rounds=1, demo_steps=30, dagger_steps=20, log=lambda *_: None)
    assert (tmp_path / "round_1.npz").stat().st_mtime_ns == mtime
    again = SAC.load(tmp_path / "policy.zip", device="cpu")
    same = zip(_params(again.policy.actor.mu), _params(actor_a.mu), strict=True)
    assert all(np.allclose(a, b, atol=1e-6) for a, b in same)

    # a round's actor put back into the starting policy flies as that round would have shipped
    round_policy(policy, tmp_path / "actor_1.pt", tmp_path / "round_1.zip")
    as_round = SAC.load(tmp_path / "round_1.zip", device="cpu")
    assert np.allclose(as_round.predict(obs, deterministic=True)[0], expected, atol=1e-5)
    round_policy(policy, tmp_path / "actor_0.pt", tmp_path / "round_0.zip")
    first = SAC.load(tmp_path / "round_0.zip", device="cpu")
    assert not np.allclose(first.predict(obs, deterministic=True)[0], expected, atol=1e-5)

    # another run's rounds join the fit; a round of another encoder is refused
    rounds = [tmp_path / "round_0.npz", tmp_path / "round_1.npz"]
    union = adapt(policy, tmp_path / "union", prof, rounds=0, demo_steps=0, extra=rounds)
    assert union["rounds"][0]["samples"] == 50
    with np.load(rounds[0]) as z:
        foreign = dict(z, encoder=np.array("0123456789ab"))
    np.savez(tmp_path / "foreign.npz", **foreign)
    with pytest.raises(ValueError, match="encoded by encoder 0123456789ab"):
        adapt(policy, tmp_path / "no", prof, demo_steps=0, extra=[tmp_path / "foreign.npz"])


def test_collect_draws_randomized_episodes_when_asked():
    args = dataclasses.replace(load_settings(), texture_bank=4, plain_fraction=0.0)
    common = dict(seed=0, n_steps=15, image_size=(36, 64), grid=(4, 8), depth_max=20.0)
    plain = imitation.collect(**common, speeds=(2.0, 2.0))
    drawn = imitation.collect(**common, speeds=(2.0, 2.0), randomize=args)
    assert len(drawn["action"]) == 15 and drawn["image"].shape == plain["image"].shape
    assert not np.array_equal(plain["image"], drawn["image"])
    assert np.all(np.abs(drawn["action"]) <= 1.0)


def test_adapt_refuses_bad_counts(tmp_path):
    prof = _profile()
    with pytest.raises(ValueError, match="rounds must be >= 0"):
        adapt("missing.zip", tmp_path, prof, rounds=-1)
    with pytest.raises(ValueError, match="step counts >= 1"):
        adapt("missing.zip", tmp_path, prof, demo_steps=0)
    with pytest.raises(ValueError, match="no warm_start section"):
        adapt("missing.zip", tmp_path, "smoke")
