"""The SB3 SAC models a profile trains: constructor arguments, the pixel policy (Fig. 2), the
model on a frozen encoder's features, and the export of the latter as the former.

    model = new_model(profile, venv)                       # what mavca.train fine-tunes
    pixel = export_pixel_policy(model, encoder, image_space, profile)   # RGB + state in
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

import gymnasium as gym
from gymnasium import spaces
from stable_baselines3 import SAC
from stable_baselines3.common.vec_env import VecEnv

from mavca.bc_sac import BCRegularizedSAC
from mavca.policy import (
    EXTRACTORS,
    DepthEncoder,
    PretrainedEncoderExtractor,
    SharedEncoderSACPolicy,
)
from mavca.profiles import Profile


def sac_kwargs(profile: Profile) -> dict:
    """SAC constructor arguments from the profile's `sac` section."""
    s = profile.sac
    return {
        "learning_rate": s.learning_rate,
        "buffer_size": s.buffer_size,
        "batch_size": s.batch_size,
        "learning_starts": s.learning_starts,
        "train_freq": s.train_freq,
        "gradient_steps": s.gradient_steps,
        "gamma": s.gamma,
        "tau": s.tau,
        "ent_coef": s.ent_coef,
        "target_entropy": s.target_entropy,
    }


def pixel_policy(profile: Profile, portable: bool = False) -> tuple[type, dict]:
    """(policy class, policy_kwargs) of the pixel policy. portable=True drops file paths (the
    weights they name live in the saved model's state dict)."""
    pol = profile.policy
    name = pol.extractor
    kwargs: dict[str, Any] = {
        "net_arch": list(pol.net_arch),
        "normalize_images": False,  # the extractors scale and normalise themselves
        "features_extractor_class": EXTRACTORS[name],
    }
    if name == "pretrained":
        pre = profile.pretrain
        arch = {k: list(getattr(pre, k)) for k in ("grid", "channels", "kernels", "strides")}
        kwargs["features_extractor_kwargs"] = {
            "encoder_kwargs": {**arch, "embed_dim": pre.embed_dim, "head": pre.head}
        }
        kwargs["share_features_extractor"] = True
        return SAC.policy_aliases["MultiInputPolicy"], kwargs
    fx = dict(pol.extractor_kwargs)
    if portable and "weights_path" in fx:
        fx["weights_path"] = None
    elif fx.get("weights_path") and not Path(fx["weights_path"]).is_file():
        print(
            f"[train] no weights file at {fx['weights_path']}: random initialisation",
            file=sys.stderr,
        )
        fx["weights_path"] = None
    kwargs["features_extractor_kwargs"] = fx
    if pol.encoder_driver == "separate":
        kwargs["share_features_extractor"] = False
        return SAC.policy_aliases["MultiInputPolicy"], kwargs
    kwargs["encoder_driver"] = pol.encoder_driver
    return SharedEncoderSACPolicy, kwargs


class SpacesEnv(gym.Env):
    """An env that only has spaces: lets SB3 build a model without simulating anything."""

    def __init__(self, observation_space: spaces.Space, action_space: spaces.Space) -> None:
        self.observation_space, self.action_space = observation_space, action_space

    def reset(self, *, seed=None, options=None):  # noqa: ANN001, ANN201
        super().reset(seed=seed)
        return self.observation_space.sample(), {}

    def step(self, action):  # noqa: ANN001, ANN201
        return self.observation_space.sample(), 0.0, True, False, {}


def export_pixel_policy(
    model: SAC, encoder: DepthEncoder, observation_space: spaces.Dict, profile: Profile
) -> SAC:
    """An SB3 SAC model on {"image", "state"} equal to `model` (trained on encoded features).

    The encoder becomes the frozen `PretrainedEncoderExtractor`; the actor, critic and target
    heads and the entropy coefficient are copied. Deterministic actions of the two agree.
    """
    policy_class, kwargs = pixel_policy(profile)
    dummy = SpacesEnv(observation_space, model.action_space)
    pixel = SAC(
        policy_class, dummy, policy_kwargs=kwargs, buffer_size=1, learning_starts=0, device="cpu"
    )
    src, dst = model.policy, pixel.policy
    for extractor in (
        dst.actor.features_extractor,
        dst.critic.features_extractor,
        dst.critic_target.features_extractor,
    ):
        assert isinstance(extractor, PretrainedEncoderExtractor)
        extractor.encoder.load_state_dict(encoder.state_dict())
    for name in ("latent_pi", "mu", "log_std"):
        getattr(dst.actor, name).load_state_dict(getattr(src.actor, name).state_dict())
    for a, b in ((dst.critic, src.critic), (dst.critic_target, src.critic_target)):
        for q_dst, q_src in zip(a.q_networks, b.q_networks, strict=True):
            q_dst.load_state_dict(q_src.state_dict())
    if model.log_ent_coef is not None and pixel.log_ent_coef is not None:
        pixel.log_ent_coef.data.copy_(model.log_ent_coef.data)
    pixel.num_timesteps = model.num_timesteps
    return pixel


def model_class(profile: Profile) -> type[SAC]:
    """BCRegularizedSAC when the warm start asks for a BC term while fine-tuning, else SAC."""
    ws = profile.warm_start
    return BCRegularizedSAC if ws is not None and ws.bc_weight > 0 else SAC


def new_model(profile: Profile, venv: VecEnv) -> SAC:
    """An untrained model of the profile on `venv`: SAC (or BCRegularizedSAC) on the encoder's
    features for extractor "pretrained", else on pixels."""
    if profile.pretrained:
        policy, kwargs = "MlpPolicy", {"net_arch": list(profile.policy.net_arch)}
    else:
        policy, kwargs = pixel_policy(profile)
    model = model_class(profile)(
        policy,
        venv,
        policy_kwargs=kwargs,
        seed=profile.seed,
        device=profile.device,
        verbose=0,
        **sac_kwargs(profile),
    )
    if "features_extractor_kwargs" in kwargs:  # weights now live in the state dict: save no paths
        model.policy_kwargs = pixel_policy(profile, portable=True)[1]
    return model
