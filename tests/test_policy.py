"""Extractors of Fig. 2: shapes, the torchvision-compatible ResNet-34 loader, the frozen depth
encoder and the critic-driven shared encoder of SharedEncoderSACPolicy."""

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from stable_baselines3 import SAC

from mavca.policy import (
    IMAGENET_MEAN,
    IMAGENET_STD,
    CompactCNNExtractor,
    DepthEncoder,
    PretrainedEncoderExtractor,
    ResNet34,
    ResNet34Extractor,
    SharedEncoderSACPolicy,
    load_depth_encoder,
    load_resnet34_weights,
    save_depth_encoder,
    to_nchw,
)
from mavca.vecenv import encode_batch

th.set_num_threads(1)


def obs_space(h: int, w: int, channels_first: bool = False) -> spaces.Dict:
    shape = (3, h, w) if channels_first else (h, w, 3)
    return spaces.Dict(
        {
            "image": spaces.Box(0, 255, shape, np.uint8),
            "state": spaces.Box(-np.inf, np.inf, (12,), np.float32),
        }
    )


def batch(space: spaces.Dict, n: int, seed: int = 0) -> dict[str, th.Tensor]:
    rng = np.random.default_rng(seed)
    image = rng.integers(0, 256, (n, *space["image"].shape), dtype=np.uint8)
    state = rng.standard_normal((n, 12)).astype(np.float32)
    return {"image": th.as_tensor(image).float(), "state": th.as_tensor(state)}


def torchvision_resnet34_keys() -> set[str]:
    """The state-dict keys of torchvision's resnet34 without fc, written out from its layout."""

    def bn(prefix):
        return {
            f"{prefix}.{k}"
            for k in ("weight", "bias", "running_mean", "running_var", "num_batches_tracked")
        }

    keys = {"conv1.weight"} | bn("bn1")
    for layer, blocks in zip((1, 2, 3, 4), (3, 4, 6, 3), strict=True):
        for b in range(blocks):
            p = f"layer{layer}.{b}"
            keys |= {f"{p}.conv1.weight", f"{p}.conv2.weight"} | bn(f"{p}.bn1") | bn(f"{p}.bn2")
            if layer > 1 and b == 0:
                keys |= {f"{p}.downsample.0.weight"} | bn(f"{p}.downsample.1")
    return keys


# --- ResNet-34 ---------------------------------------------------------------------------


def test_resnet34_matches_torchvision_layout():
    model = ResNet34()
    assert set(model.state_dict()) == torchvision_resnet34_keys()
    # torchvision's resnet34 has 21,797,672 parameters, of which fc holds 512 * 1000 + 1000
    assert sum(p.numel() for p in model.parameters()) == 21_797_672 - 513_000
    assert model(th.zeros(2, 3, 64, 64)).shape == (2, 512)


@pytest.mark.slow
def test_resnet34_loader_roundtrip_drops_fc(tmp_path):
    th.manual_seed(0)
    source = ResNet34()
    state = source.state_dict()
    state["fc.weight"], state["fc.bias"] = th.zeros(1000, 512), th.zeros(1000)  # as torchvision's
    path = tmp_path / "resnet34.pth"
    th.save(state, path)
    th.manual_seed(1)
    target = ResNet34()
    load_resnet34_weights(target, path)
    for key, value in source.state_dict().items():
        assert th.equal(target.state_dict()[key], value), key


@pytest.mark.slow
def test_resnet34_loader_rejects_wrong_keys_and_shapes(tmp_path):
    state = ResNet34().state_dict()
    state["layer9.0.conv1.weight"] = state.pop("layer1.0.conv1.weight")
    th.save(state, tmp_path / "bad_keys.pth")
    with pytest.raises(
        ValueError, match="missing keys.*layer1.0.conv1.weight.*unexpected keys.*layer9"
    ):
        load_resnet34_weights(ResNet34(), tmp_path / "bad_keys.pth")
    state = ResNet34().state_dict()
    state["conv1.weight"] = th.zeros(64, 3, 3, 3)
    th.save(state, tmp_path / "bad_shape.pth")
    with pytest.raises(ValueError, match="shapes"):
        load_resnet34_weights(ResNet34(), tmp_path / "bad_shape.pth")


@pytest.mark.slow
def test_resnet34_extractor_normalises_and_concatenates(tmp_path):
    space = obs_space(32, 48)
    th.save(ResNet34().state_dict(), tmp_path / "w.pth")
    extractor = ResNet34Extractor(space, weights_path=str(tmp_path / "w.pth")).eval()
    assert extractor.features_dim == 512 + 12 and extractor.freeze_bn
    obs = batch(space, 3)
    out = extractor(obs)
    assert out.shape == (3, 524)
    image = obs["image"].permute(0, 3, 1, 2) / 255.0
    mean, std = th.tensor(IMAGENET_MEAN).view(1, 3, 1, 1), th.tensor(IMAGENET_STD).view(1, 3, 1, 1)
    th.testing.assert_close(out[:, :512], extractor.backbone((image - mean) / std))
    th.testing.assert_close(out[:, 512:], obs["state"])


@pytest.mark.slow
def test_resnet34_extractor_frozen_batchnorm_stays_in_eval_mode(tmp_path):
    th.save(ResNet34().state_dict(), tmp_path / "w.pth")
    frozen = ResNet34Extractor(obs_space(32, 32), weights_path=str(tmp_path / "w.pth")).train()
    assert all(not m.training for m in frozen.modules() if isinstance(m, th.nn.BatchNorm2d))
    scratch = ResNet34Extractor(obs_space(32, 32)).train()  # no weights: statistics are learnt
    assert not scratch.freeze_bn
    assert all(m.training for m in scratch.modules() if isinstance(m, th.nn.BatchNorm2d))


# --- Compact and pretrained extractors ------------------------------------------------------


def test_compact_extractor_shapes_and_layouts_agree():
    last, first = obs_space(36, 64), obs_space(36, 64, channels_first=True)
    th.manual_seed(0)
    a = CompactCNNExtractor(last, features=32)
    th.manual_seed(0)
    b = CompactCNNExtractor(first, features=32)
    obs = batch(last, 4)
    out = a(obs)
    assert a.features_dim == 44 and out.shape == (4, 44)
    th.testing.assert_close(out[:, 32:], obs["state"])
    transposed = {"image": obs["image"].permute(0, 3, 1, 2), "state": obs["state"]}
    th.testing.assert_close(b(transposed), out)


def test_extractors_reject_spaces_without_image_and_state():
    with pytest.raises(ValueError, match="'image' and 'state'"):
        CompactCNNExtractor(spaces.Dict({"image": obs_space(36, 64)["image"]}))
    bad = spaces.Dict(
        {"image": spaces.Box(0, 255, (36, 64), np.uint8), "state": obs_space(8, 8)["state"]}
    )
    with pytest.raises(ValueError, match="RGB image"):
        CompactCNNExtractor(bad)


def test_pretrained_extractor_is_frozen_and_equals_the_encoder(tmp_path):
    th.manual_seed(0)
    encoder = DepthEncoder((36, 64), grid=(4, 8), embed_dim=16)
    assert encoder(th.zeros(2, 3, 36, 64)).shape == (2, 4, 8)
    save_depth_encoder(encoder, tmp_path / "enc.pt")
    assert (
        load_depth_encoder(tmp_path / "enc.pt").state_dict().keys() == encoder.state_dict().keys()
    )
    space = obs_space(36, 64)
    kwargs = {"grid": [4, 8], "embed_dim": 16}
    extractor = PretrainedEncoderExtractor(
        space, encoder_kwargs=kwargs, encoder_path=str(tmp_path / "enc.pt")
    )
    extractor.train()
    assert not extractor.encoder.training
    assert not any(p.requires_grad for p in extractor.parameters())
    obs = batch(space, 2)
    expected = encoder.eval().embed(obs["image"].permute(0, 3, 1, 2) / 255.0)
    th.testing.assert_close(extractor(obs)[:, :16], expected)
    with pytest.raises(ValueError, match="embed"):
        PretrainedEncoderExtractor(
            space, encoder_kwargs={"embed_dim": 8}, encoder_path=str(tmp_path / "enc.pt")
        )


def test_grid_head_gives_the_policy_the_predicted_grid(tmp_path):
    th.manual_seed(0)
    kwargs = {"grid": (9, 16), "channels": (8, 8), "kernels": (5, 3), "strides": (2, 2)}
    encoder = DepthEncoder((36, 64), embed_dim=144, head="grid", **kwargs).eval()
    x = th.rand(3, 3, 36, 64)
    assert encoder(x).shape == (3, 9, 16)
    th.testing.assert_close(encoder.embed(x), encoder(x).flatten(1))
    save_depth_encoder(encoder, tmp_path / "grid.pt")
    loaded = load_depth_encoder(tmp_path / "grid.pt")
    assert loaded.head_kind == "grid"
    th.testing.assert_close(loaded.embed(x), encoder.embed(x))
    # a grid coarser than the feature map is pooled to it
    coarse = DepthEncoder((36, 64), embed_dim=32, head="grid", **{**kwargs, "grid": (4, 8)})
    assert coarse(x).shape == (3, 4, 8)
    with pytest.raises(ValueError, match="embed_dim must be 144"):
        DepthEncoder((36, 64), embed_dim=64, head="grid", **kwargs)
    with pytest.raises(ValueError, match="head must be one of"):
        DepthEncoder((36, 64), head="conv")
    space = obs_space(36, 64)
    with pytest.raises(ValueError, match="head 'linear'"):  # a file of another head is refused
        PretrainedEncoderExtractor(
            space,
            encoder_kwargs={"grid": [9, 16], "embed_dim": 144},
            encoder_path=str(tmp_path / "grid.pt"),
        )


# --- The shared encoder ----------------------------------------------------------------------


class SpacesEnv(gym.Env):
    """Random observations of the Teleop spaces, 10-step episodes."""

    def __init__(self, h: int = 24, w: int = 32) -> None:
        self.observation_space = obs_space(h, w)
        self.action_space = spaces.Box(-1, 1, (3,), np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.observation_space.seed(seed)
        self.t = 0
        return self.observation_space.sample(), {}

    def step(self, action):
        self.t += 1
        return (
            self.observation_space.sample(),
            float(-np.abs(action).sum()),
            False,
            self.t >= 10,
            {},
        )


def sac(driver: str) -> SAC:
    kwargs = {
        "features_extractor_class": CompactCNNExtractor,
        "features_extractor_kwargs": {
            "channels": (4, 8),
            "kernels": (3, 3),
            "strides": (2, 2),
            "features": 16,
        },
        "net_arch": [32, 16],
        "normalize_images": False,
        "encoder_driver": driver,
    }
    return SAC(
        SharedEncoderSACPolicy,
        SpacesEnv(),
        policy_kwargs=kwargs,
        batch_size=8,
        buffer_size=100,
        learning_starts=20,
        seed=0,
    )


def encoder_params(model: SAC) -> set[int]:
    return {id(p) for p in model.policy.critic.features_extractor.parameters()}


def optimised(optimizer: th.optim.Optimizer) -> set[int]:
    return {id(p) for group in optimizer.param_groups for p in group["params"]}


@pytest.mark.parametrize("driver", ["critic", "actor"])
def test_one_encoder_shared_and_trained_by_the_chosen_loss(driver):
    model = sac(driver)
    policy = model.policy
    assert policy.actor.features_extractor is policy.critic.features_extractor
    assert policy.critic_target.features_extractor is not policy.critic.features_extractor
    encoder = encoder_params(model)
    by_critic = encoder <= optimised(policy.critic.optimizer)
    by_actor = encoder <= optimised(policy.actor.optimizer)
    assert (by_critic, by_actor) == ((True, False) if driver == "critic" else (False, True))
    before = [p.detach().clone() for p in policy.critic.features_extractor.parameters()]
    model.learn(40)
    after = list(policy.critic.features_extractor.parameters())
    assert any(not th.equal(a, b) for a, b in zip(before, after, strict=True))


def test_critic_driver_keeps_the_actor_loss_out_of_the_encoder():
    model = sac("critic")
    policy = model.policy
    obs, _ = model.policy.obs_to_tensor(SpacesEnv().reset(seed=1)[0])
    actions, _ = policy.actor.action_log_prob(obs)
    q = th.cat(policy.critic(obs, actions), dim=1).min()
    q.backward()
    assert all(p.grad is None for p in policy.critic.features_extractor.parameters())
    assert any(p.grad is not None for p in policy.actor.latent_pi.parameters())
    td = th.cat(policy.critic(obs, actions.detach()), dim=1).sum()  # replay actions: no grad
    td.backward()
    assert all(p.grad is not None for p in policy.critic.features_extractor.parameters())


def test_unknown_encoder_driver():
    with pytest.raises(ValueError, match="valid: \\('critic', 'actor'\\)"):
        sac("both")


def test_saved_policy_reloads_with_its_driver(tmp_path):
    model = sac("critic")
    model.save(tmp_path / "m.zip")
    loaded = SAC.load(tmp_path / "m.zip")
    assert loaded.policy.encoder_driver == "critic"
    obs = SpacesEnv().reset(seed=3)[0]
    np.testing.assert_allclose(
        loaded.predict(obs, deterministic=True)[0],
        model.predict(obs, deterministic=True)[0],
        atol=1e-6,
    )


def test_encode_batch_in_chunks_equals_one_pass():
    th.manual_seed(0)
    encoder = DepthEncoder((36, 64), grid=(4, 8), embed_dim=16).eval()
    rng = np.random.default_rng(0)
    images = rng.integers(0, 256, (7, 36, 64, 3), dtype=np.uint8)
    states = rng.normal(size=(7, 12)).astype(np.float32)
    whole = encode_batch(encoder, images, states)
    assert whole.shape == (7, 16 + 12)
    np.testing.assert_allclose(encode_batch(encoder, images, states, chunk=3), whole, atol=1e-6)
    np.testing.assert_array_equal(whole[:, 16:], states)


@pytest.mark.parametrize("name", ["smoke", "cpu"])
def test_build_encoder_follows_the_profile(name):
    from mavca.pretrain import build_encoder
    from mavca.profiles import load_profile

    pre = load_profile(name).pretrain
    encoder = build_encoder(name).eval()
    assert encoder.head_kind == pre.head and encoder.embed_dim == pre.embed_dim
    h, w = load_profile(name).env.image_size
    assert encoder.embed(th.rand(2, 3, h, w)).shape == (2, pre.embed_dim)


def tiny_pretrained_sac(tmp_path, seed: int = 0) -> tuple[SAC, dict]:
    """A SAC with a frozen grid-head DepthEncoder on 24 x 32 images, as the shipped policy's."""
    kwargs = dict(grid=(2, 4), channels=(4, 4), kernels=(3, 3), strides=(2, 2), embed_dim=8)
    kwargs["head"] = "grid"
    th.manual_seed(seed)
    save_depth_encoder(DepthEncoder((24, 32), **kwargs), tmp_path / "old.pt")
    extractor_kwargs = {"encoder_kwargs": kwargs, "encoder_path": str(tmp_path / "old.pt")}
    policy_kwargs = {
        "features_extractor_class": PretrainedEncoderExtractor,
        "features_extractor_kwargs": extractor_kwargs,
        "share_features_extractor": True,
        "net_arch": [16],
        "normalize_images": False,
    }
    model = SAC("MultiInputPolicy", SpacesEnv(), policy_kwargs=policy_kwargs, buffer_size=10)
    return model, kwargs


def test_replace_encoder_swaps_every_frozen_copy_and_nothing_else(tmp_path):
    from mavca.models import replace_encoder
    from mavca.policy import frozen_encoders, policy_encoder

    model, kwargs = tiny_pretrained_sac(tmp_path)
    assert len(frozen_encoders(model)) == 2  # actor = critic, and the target critic's copy
    model.save(tmp_path / "policy.zip")
    th.manual_seed(1)
    new = DepthEncoder((24, 32), **kwargs)
    save_depth_encoder(new, tmp_path / "new.pt")
    replace_encoder(tmp_path / "policy.zip", tmp_path / "new.pt", tmp_path / "out.zip")
    (tmp_path / "old.pt").unlink()  # the copy names no encoder file: its weights are inside
    out = SAC.load(tmp_path / "out.zip", device="cpu")
    new_weights = new.state_dict()
    for encoder in frozen_encoders(out) + [policy_encoder(tmp_path / "out.zip")]:
        assert all(th.equal(encoder.state_dict()[k], v) for k, v in new_weights.items())
    heads = {k: v for k, v in model.policy.state_dict().items() if ".encoder." not in k}
    assert all(th.equal(out.policy.state_dict()[k], v) for k, v in heads.items())
    obs = SpacesEnv().reset(seed=0)[0]
    action_old = model.predict(obs, deterministic=True)[0]
    assert not np.allclose(out.predict(obs, deterministic=True)[0], action_old)
    other = DepthEncoder((24, 32), **{**kwargs, "channels": (4, 8)})
    save_depth_encoder(other, tmp_path / "other.pt")
    with pytest.raises(ValueError, match="same layers"):
        replace_encoder(tmp_path / "out.zip", tmp_path / "other.pt", tmp_path / "bad.zip")
    assert not (tmp_path / "bad.zip").exists()


def test_replace_encoder_with_other_layers_builds_them_and_keeps_the_heads(tmp_path):
    from mavca.models import replace_encoder
    from mavca.policy import frozen_encoders

    model, kwargs = tiny_pretrained_sac(tmp_path)
    obs = SpacesEnv().reset(seed=0)[0]
    observation = model.policy.obs_to_tensor(obs)[0]
    model.actor(observation).sum().backward()  # one Adam step: the heads get moments
    model.actor.optimizer.step()
    moments = [v["exp_avg"] for v in model.actor.optimizer.state.values()]
    model.save(tmp_path / "policy.zip")
    th.manual_seed(2)
    wide = DepthEncoder(
        (24, 32), **{**kwargs, "channels": (8, 6, 6), "kernels": (3, 3, 3), "strides": (2, 2, 1)}
    )
    save_depth_encoder(wide, tmp_path / "wide.pt")
    replace_encoder(
        tmp_path / "policy.zip", tmp_path / "wide.pt", tmp_path / "out.zip", any_layers=True
    )
    (tmp_path / "old.pt").unlink()
    out = SAC.load(tmp_path / "out.zip", device="cpu")
    assert out.policy_kwargs["features_extractor_kwargs"]["encoder_kwargs"]["channels"] == [8, 6, 6]
    encoders = frozen_encoders(out)
    assert len(encoders) == 2 and all(not p.requires_grad for e in encoders for p in e.parameters())
    for encoder in encoders:
        assert all(th.equal(encoder.state_dict()[k], v) for k, v in wide.state_dict().items())
    heads = {k: v for k, v in model.policy.state_dict().items() if ".encoder." not in k}
    assert all(th.equal(out.policy.state_dict()[k], v) for k, v in heads.items())
    kept = [v["exp_avg"] for v in out.actor.optimizer.state.values()]
    assert moments and len(kept) == len(moments)
    assert all(th.equal(a, b) for a, b in zip(kept, moments, strict=True))
    with th.no_grad():  # the heads read the new encoder's grid: the actor's mean by hand
        image = to_nchw(th.as_tensor(obs["image"])[None], False)
        feature = th.cat([wide.eval().embed(image), th.as_tensor(obs["state"])[None]], 1)
        mean = out.actor.mu(out.actor.latent_pi(feature))
    np.testing.assert_allclose(out.predict(obs, deterministic=True)[0], th.tanh(mean)[0], atol=1e-5)
    other_grid = DepthEncoder((24, 32), **{**kwargs, "grid": (1, 8)})
    save_depth_encoder(other_grid, tmp_path / "grid.pt")
    with pytest.raises(ValueError, match="grid"):
        replace_encoder(
            tmp_path / "out.zip", tmp_path / "grid.pt", tmp_path / "bad.zip", any_layers=True
        )
    assert not (tmp_path / "bad.zip").exists()
