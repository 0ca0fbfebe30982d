"""Training: the memory guard, encoder pre-training, end-to-end runs on a fake env of
the Teleop spaces, the pixel-policy export and exact resume."""

import json

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from stable_baselines3 import SAC

from mavca import memory, pretrain, randomization, vecenv
from mavca import profiles as P
from mavca import train as T
from mavca.policy import (
    DepthEncoder,
    PretrainedEncoderExtractor,
    ResNet34Extractor,
    load_depth_encoder,
    to_nchw,
)

th.set_num_threads(1)
FAKE_ID = "mavca-test/FakeTeleop-v0"


class FakeTeleopEnv(gym.Env):
    """The Teleop spaces and kwargs, cheap dynamics: the state is a point that drifts; the image
    shows a bright column whose depth is its distance. 25-step episodes; |e_p| > 3 fails."""

    def __init__(
        self,
        scenario="train",
        v_d=2.0,
        image_size=(36, 64),
        with_depth=False,
        eval_noise=True,
        world=None,
    ):
        h, w = image_size
        obs = {
            "image": spaces.Box(0, 255, (h, w, 3), np.uint8),
            "state": spaces.Box(-np.inf, np.inf, (12,), np.float32),
        }
        if with_depth:
            obs["depth"] = spaces.Box(0.0, 60.0, (h, w), np.float32)
        self.observation_space = spaces.Dict(obs)
        self.action_space = spaces.Box(-1.0, 1.0, (3,), np.float32)
        self.with_depth, self.size = with_depth, (h, w)

    def _obs(self):
        h, w = self.size
        col = int(self.column) % w  # the column drawn at reset
        depth = np.full((h, w), 20.0, np.float32)
        depth[:, col] = self.distance
        image = np.zeros((h, w, 3), np.uint8)
        image[:, col] = int(255 * (1 - self.distance / 20))
        state = np.zeros(12, np.float32)
        state[:3] = self.p
        obs = {"image": image, "state": state}
        if self.with_depth:
            obs["depth"] = depth
        return obs

    def _info(self, failed=False):  # what APF-CATF reads, plus the failure flags
        return {
            "position": self.p.copy(),
            "reference": np.zeros(3),
            "v_d": np.array([2.0, 0, 0]),
            "velocity": np.zeros(3),
            "acceleration": np.zeros(3),
            "rotation": np.eye(3),
            "fov_deg": 90.0,
            "collision": False,
            "deviation_exceeded": failed,
        }

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t, self.p = 0, self.np_random.normal(0, 0.5, 3)
        self.column = self.np_random.integers(0, self.size[1])
        self.distance = self.np_random.uniform(1, 20)
        return self._obs(), self._info()

    def step(self, action):
        self.t += 1
        self.p = self.p + 0.3 * np.asarray(action) + self.np_random.normal(0, 0.05, 3)
        self.distance = max(0.5, self.distance - 1.0)
        failed = bool(np.linalg.norm(self.p) > 3.0)
        reward = -25.0 if failed else 1.0 - float(np.linalg.norm(self.p)) / 3
        return self._obs(), reward, failed, (not failed) and self.t >= 25, self._info(failed)


gym.register(FAKE_ID, entry_point=FakeTeleopEnv)


def fake(profile: str, **changes) -> P.Profile:
    """A named profile pointed at the fake env, at toy sizes (no warm start: its expert flies
    the real corridors; tests/test_imitation.py covers it)."""
    p = P.with_changes(
        profile,
        env={"id": FAKE_ID, "image_size": [36, 64], "n_envs": 1, "vec_env": "dummy"},
        eval={"freq": 100, "n_worlds": 2},
        checkpoint_freq=100,
        warm_start=None,
    )
    return P.with_changes(p, **changes)


# --- Memory guard ------------------------------------------------------------------------


def test_replay_buffer_bytes_closed_form():
    obs = FakeTeleopEnv(image_size=(36, 64)).observation_space
    act = spaces.Box(-1, 1, (3,), np.float32)
    per_obs = 36 * 64 * 3 + 12 * 4
    assert memory.replay_buffer_bytes(obs, act, 1000) == 1000 * (2 * per_obs + 6 * 4)
    flat = spaces.Box(-np.inf, np.inf, (76,), np.float32)
    assert memory.replay_buffer_bytes(flat, act, 10) == 10 * (2 * 76 * 4 + 24)


def test_memory_guard_raises_and_paper_buffer_fits_128_gb():
    with pytest.raises(MemoryError, match="lower sac.buffer_size"):
        memory.check_replay_buffer_fits(2 * 2**30, fraction=0.5, available=3 * 2**30)
    memory.check_replay_buffer_fits(1 * 2**30, fraction=0.5, available=3 * 2**30)
    p = P.load_profile("paper")
    obs = FakeTeleopEnv(image_size=p.env.image_size).observation_space
    needed = memory.replay_buffer_bytes(obs, spaces.Box(-1, 1, (3,)), p.sac.buffer_size)
    memory.check_replay_buffer_fits(needed, p.memory_fraction, available=128 * 10**9)


def test_train_stops_before_allocating_a_too_large_buffer(tmp_path):
    p = fake("smoke", sac={"buffer_size": 10**12})
    with pytest.raises(MemoryError):
        T.train(p, tmp_path / "run", progress_bar=False)


# --- Pre-training ------------------------------------------------------------------------


def test_depth_targets_closed_form():
    depth = np.full((1, 4, 6), 30.0)
    depth[0, 0, 0] = 5.0  # cell (0, 0) of a 2 x 3 grid
    depth[0, 3, 5] = 0.0  # cell (1, 2)
    target = pretrain.depth_targets(depth, (2, 3), depth_max=20.0)
    np.testing.assert_allclose(target, [[[0.75, 0, 0], [0, 0, 1.0]]])


def test_frames_cache_is_reused_and_refused_for_other_settings(tmp_path):
    small = {"n_frames": 12, "max_episode_steps": 4}
    p = fake("smoke", pretrain=small)
    cache = tmp_path / "frames.npz"
    images, targets = pretrain.cached_frames(p, cache)
    assert images.shape[0] == 12 and cache.exists()
    mtime = cache.stat().st_mtime_ns
    # the fit's own settings (epochs, learning rate) do not change the frames: read back
    # nor does the encoder's architecture (a wider encoder is fitted on the same frames)
    again = fake(
        "smoke", pretrain={**small, "learning_rate": 1e-4, "epochs": 3, "channels": [8, 8, 8]}
    )
    images2, targets2 = pretrain.cached_frames(again, cache)
    assert cache.stat().st_mtime_ns == mtime
    np.testing.assert_array_equal(images, images2)
    np.testing.assert_array_equal(targets, targets2)
    with pytest.raises(ValueError, match="other collection settings"):
        pretrain.cached_frames(fake("smoke", pretrain={**small, "seed": 5}), cache)
    # a cache written when the key still named the architecture is read as well
    old_key = {**json.loads(pretrain._collection_key(p)), "channels": [32, 64, 64]}
    np.savez(cache, images=images, targets=targets, key=np.array(json.dumps(old_key)))
    np.testing.assert_array_equal(pretrain.cached_frames(again, cache)[0], images)


@pytest.mark.slow
@pytest.mark.parametrize("head, embed_dim", [("linear", 16), ("grid", 8)])
def test_pretrain_encoder_learns_the_fake_depth(tmp_path, head, embed_dim):
    p = fake(
        "smoke",
        pretrain={
            "n_frames": 600,
            "max_episode_steps": 5,  # many episodes: many column positions
            "epochs": 30,
            "grid": [1, 8],
            "embed_dim": embed_dim,
            "head": head,
            "channels": [8, 16],
            "kernels": [3, 3],
            "strides": [2, 2],
        },
    )
    report = pretrain.pretrain_encoder(p, tmp_path / "enc.pt", progress=False)
    assert report["n_frames"] == 600 and report["n_val"] == 120
    assert report["val_r2"] > 0.3
    assert json.loads((tmp_path / "enc.json").read_text())["val_mse"] == report["val_mse"]


# --- End to end --------------------------------------------------------------------------


@pytest.mark.slow
def test_smoke_profile_end_to_end_and_export(tmp_path):
    p = fake("smoke", total_steps=250)
    path = T.train(p, tmp_path / "run", progress_bar=False)
    run = tmp_path / "run"
    for name in (
        "policy.zip",
        "best_policy.zip",
        "encoder.pt",
        "encoder.json",
        "eval.csv",
        "profile.yaml",
    ):
        assert (run / name).is_file(), name
    assert [int(r["step"]) for r in T.read_eval_csv(run / "eval.csv")] == [100, 200]
    assert list((run / "logs" / "from_0").glob("progress.csv"))
    pixel = SAC.load(path)
    assert pixel.num_timesteps == 250
    assert isinstance(pixel.policy.actor.features_extractor, PretrainedEncoderExtractor)
    # the exported policy acts like the feature-space model it came from
    features = SAC.load(run / "checkpoints" / f"model_{250}.zip")
    encoder = load_depth_encoder(run / "encoder.pt")
    env = FakeTeleopEnv()
    for seed in range(3):
        obs, _ = env.reset(seed=seed)
        a = pixel.predict(obs, deterministic=True)[0]
        b = T.Controller(features, encoder)(obs)
        np.testing.assert_allclose(a, b, atol=1e-5)
    # a policy's (frozen) encoder can be fitted further
    more = P.with_changes(p, pretrain={"n_frames": 40, "max_episode_steps": 10})
    pretrain.pretrain_encoder(more, tmp_path / "more.pt", False, path, epochs=1)
    refit = load_depth_encoder(tmp_path / "more.pt").state_dict()
    assert any(not th.equal(refit[k], v) for k, v in encoder.state_dict().items())


@pytest.mark.slow
def test_resume_continues_with_the_same_step_count_and_buffer(tmp_path):
    p = fake("smoke", total_steps=200)
    run = tmp_path / "run"
    T.train(p, run, progress_bar=False)
    assert T.latest_checkpoint(run / "checkpoints")["step"] == 200
    with pytest.raises(ValueError, match="resume=True"):
        T.train(p, run, progress_bar=False)
    T.train(p, run, resume=True, total_steps=300, progress_bar=False)
    latest = T.latest_checkpoint(run / "checkpoints")
    assert latest["step"] == 300
    model = SAC.load(run / "checkpoints" / latest["model"])
    model.load_replay_buffer(run / "checkpoints" / latest["buffer"])
    assert model.num_timesteps == 300 and model.replay_buffer.size() == 300  # 200 kept + 100 new
    assert (run / "logs" / "from_200" / "progress.csv").is_file()
    assert [r["step"] for r in T.read_eval_csv(run / "eval.csv")] == [100, 200, 300]
    info = json.loads((run / "train_info.json").read_text())
    assert info["num_timesteps"] == 300
    assert [(s["from_step"], s["to_step"]) for s in info["segments"]] == [(0, 200), (200, 300)]


def test_compact_pixel_sac_on_fake_env(tmp_path):
    p = fake(
        "cpu",
        total_steps=120,
        policy={
            "extractor": "compact",
            "extractor_kwargs": {
                "channels": [4, 8],
                "kernels": [3, 3],
                "strides": [2, 2],
                "features": 16,
            },
        },
        pretrain=None,
        warm_start=None,
        sac={"buffer_size": 200, "batch_size": 8, "learning_starts": 50},
    )
    model = SAC.load(T.train(p, tmp_path / "run", progress_bar=False))
    assert model.num_timesteps == 120 and model.policy.encoder_driver == "critic"


@pytest.mark.slow
def test_paper_profile_runs_a_few_steps_at_tiny_size(tmp_path):
    p = P.with_changes(
        "paper",
        env={"id": FAKE_ID, "image_size": [32, 32]},
        sac={"buffer_size": 100, "batch_size": 4, "learning_starts": 20},
        eval={"freq": 10**6, "n_worlds": 1},
        checkpoint_freq=10**6,
    )
    model = SAC.load(T.train(p, tmp_path / "run", total_steps=24, progress_bar=False))
    assert model.num_timesteps == 24
    extractor = model.policy.actor.features_extractor
    assert isinstance(extractor, ResNet34Extractor) and extractor.features_dim == 524
    assert model.policy_kwargs["features_extractor_kwargs"].get("weights_path") is None


def test_encode_observations_wrapper_shapes():
    from stable_baselines3.common.vec_env import DummyVecEnv

    encoder = DepthEncoder(
        (36, 64), grid=(1, 8), channels=(4,), kernels=(3,), strides=(2,), embed_dim=8
    )
    venv = vecenv.EncodeObservations(DummyVecEnv([FakeTeleopEnv, FakeTeleopEnv]), encoder)
    assert venv.observation_space.shape == (20,)
    obs = venv.reset()
    assert obs.shape == (2, 20) and obs.dtype == np.float32
    for _ in range(30):  # through an episode end: the terminal observation is encoded too
        obs, _, dones, infos = venv.step(np.zeros((2, 3), np.float32))
        for done, info in zip(dones, infos, strict=True):
            if done:
                assert info["terminal_observation"].shape == (20,)


def test_pretrain_cli_passes_its_fit_settings_on(monkeypatch, tmp_path):
    seen = {}

    def fake_pretrain(
        profile, out, init_encoder=None, epochs=None, frames_path=None, mix_frames=None
    ):
        seen.update(pre=profile.pretrain, out=out, epochs=epochs, frames=frames_path)
        seen.update(mix=mix_frames)
        return {"n_frames": 0}

    monkeypatch.setattr(pretrain, "pretrain_encoder", fake_pretrain)
    args = ["--profile", "smoke", "--frames", "7", "--epochs", "2", "--seed", "3"]
    args += ["--randomize", str(randomization.DEFAULT_SETTINGS), "--out", str(tmp_path / "e.pt")]
    pretrain.main([*args, "--frames-cache", str(tmp_path / "f.npz"), "--mix-frames", "m.npz"])
    pre = seen["pre"]
    assert (pre.n_frames, pre.seed) == (7, 3)
    assert pre.randomize == randomization.load_settings()
    assert seen["epochs"] == 2 and seen["frames"] == str(tmp_path / "f.npz")
    assert seen["mix"] == "m.npz"


def test_mixed_frames_are_trained_on_and_never_validated_on(tmp_path):
    small = {"n_frames": 20, "max_episode_steps": 5, "epochs": 15, "channels": [4, 4]}
    small.update(kernels=[3, 3], strides=[2, 2], grid=[1, 8], embed_dim=8, head="linear")
    p = fake("smoke", pretrain=small)
    images, targets = pretrain.cached_frames(p, tmp_path / "frames.npz")
    # the same frames again, every cell touching: a fit that trains on them reads nearer
    mix = tmp_path / "mix.npz"
    np.savez(mix, images=np.repeat(images, 4, 0), targets=np.ones((80, *targets.shape[1:])))
    plain = pretrain.pretrain_encoder(
        p, tmp_path / "plain.pt", False, frames_path=tmp_path / "frames.npz"
    )
    mixed = pretrain.pretrain_encoder(
        p, tmp_path / "mixed.pt", False, mix_frames=mix, frames_path=tmp_path / "frames.npz"
    )
    assert mixed["n_extra"] == 80 and mixed["mix_frames"] == str(mix)
    assert mixed["n_val"] == plain["n_val"] > 0 and "n_extra" not in plain
    x = th.as_tensor(images)
    near = {}
    for name in ("plain", "mixed"):
        with th.no_grad():
            encoder = load_depth_encoder(tmp_path / f"{name}.pt")
            near[name] = float(encoder(to_nchw(x, False)).mean())
    assert near["mixed"] > near["plain"] + 0.2
    np.savez(mix, images=images[:, :16], targets=targets[:, :, :4])
    with pytest.raises(ValueError, match="the fit's are"):
        pretrain.pretrain_encoder(
            p, tmp_path / "bad.pt", False, mix_frames=mix, frames_path=tmp_path / "frames.npz"
        )
