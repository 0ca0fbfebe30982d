"""The actor-critic networks of Fig. 2 (Sec. III-D) as Stable-Baselines3 building blocks.

Every extractor maps the observation tuple o = {I, s} to concat(image features, s):

- `ResNet34Extractor`: the paper's backbone. A torchvision-free ResNet-34 whose state-dict keys
  match torchvision's `resnet34` exactly, so a local ImageNet weights file loads strictly
  (nothing is ever downloaded). Global average pool -> 512 features.
- `CompactCNNExtractor`: a small conv stack for CPU training, trained end to end.
- `PretrainedEncoderExtractor`: a compact CNN first trained by supervision to predict a coarse
  depth grid from the RGB frame (see `mavca.pretrain`), then frozen.

The extractors take raw 0..255 images (build the policy with ``normalize_images=False``) in
either layout (H, W, 3) or (3, H, W); scaling and normalisation happen inside.

`SharedEncoderSACPolicy` shares one image encoder between actor and critic (Fig. 2). Stable-
Baselines3's own ``share_features_extractor=True`` trains the shared encoder through the actor
loss only; here ``encoder_driver="critic"`` (the default) trains it through the TD loss of the
critic instead, and the actor sees detached features, as in SAC-AE / DrQ. The measurement behind
that choice is in docs/experiments.md.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.policies import ContinuousCritic
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from stable_baselines3.sac.policies import Actor, SACPolicy
from torch import nn

from mavca.atomic import atomic_path

IMAGENET_MEAN = (0.485, 0.456, 0.406)  # torchvision's normalisation of ImageNet models
IMAGENET_STD = (0.229, 0.224, 0.225)
RESNET34_LAYERS = (3, 4, 6, 3)  # BasicBlocks per stage (He et al. 2016, Table 1)
WIDTHS = (64, 128, 256, 512)  # channels per stage
ENCODER_DRIVERS = ("critic", "actor")  # named in mavca.profiles too (it must not need torch)


# --- Image plumbing ------------------------------------------------------------------------


def image_layout(space: spaces.Box) -> tuple[bool, tuple[int, int]]:
    """(channels_first, (H, W)) of an RGB image space; ValueError for anything else."""
    shape = tuple(space.shape)
    if len(shape) == 3 and shape[0] == 3:
        return True, (shape[1], shape[2])
    if len(shape) == 3 and shape[-1] == 3:
        return False, (shape[0], shape[1])
    raise ValueError(f"expected an RGB image space (H, W, 3) or (3, H, W), got shape {shape}")


def _split_observation_space(observation_space: spaces.Space) -> tuple[spaces.Box, spaces.Box]:
    if not isinstance(observation_space, spaces.Dict) or set(observation_space.spaces) != {
        "image",
        "state",
    }:
        raise ValueError(
            f"expected a Dict space with keys 'image' and 'state', got {observation_space}"
        )
    return observation_space["image"], observation_space["state"]


def to_nchw(image: th.Tensor, channels_first: bool) -> th.Tensor:
    """Float NCHW tensor in [0, 1] from a batch of raw 0..255 images."""
    image = image.float()
    if not channels_first:
        image = image.permute(0, 3, 1, 2)
    return image / 255.0


class _ImageStateExtractor(BaseFeaturesExtractor):
    """Common part of the extractors: split the Dict, encode the image, append the state."""

    def __init__(self, observation_space: spaces.Dict, image_features: int) -> None:
        image_space, state_space = _split_observation_space(observation_space)
        self.channels_first, self.image_hw = image_layout(image_space)
        self.state_dim = int(np.prod(state_space.shape))
        super().__init__(observation_space, features_dim=image_features + self.state_dim)

    def encode(self, image: th.Tensor) -> th.Tensor:
        raise NotImplementedError

    def forward(self, observations: dict[str, th.Tensor]) -> th.Tensor:
        image = to_nchw(observations["image"], self.channels_first)
        state = observations["state"].float().reshape(-1, self.state_dim)
        return th.cat([self.encode(image), state], dim=1)


# --- ResNet-34 (torchvision layout, no torchvision) ----------------------------------------


class BasicBlock(nn.Module):
    """Two 3x3 convolutions with an identity (or 1x1-projected) shortcut."""

    def __init__(self, inplanes: int, planes: int, stride: int = 1) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(inplanes, planes, 3, stride=stride, padding=1, bias=False)
        self.bn1 = nn.BatchNorm2d(planes)
        self.relu = nn.ReLU(inplace=True)
        self.conv2 = nn.Conv2d(planes, planes, 3, stride=1, padding=1, bias=False)
        self.bn2 = nn.BatchNorm2d(planes)
        self.downsample = None
        if stride != 1 or inplanes != planes:
            self.downsample = nn.Sequential(
                nn.Conv2d(inplanes, planes, 1, stride=stride, bias=False), nn.BatchNorm2d(planes)
            )

    def forward(self, x: th.Tensor) -> th.Tensor:
        identity = x if self.downsample is None else self.downsample(x)
        out = self.relu(self.bn1(self.conv1(x)))
        out = self.bn2(self.conv2(out))
        return self.relu(out + identity)


class ResNet34(nn.Module):
    """ResNet-34 up to the global average pool: NCHW normalised image -> (N, 512).

    Module names follow torchvision's `resnet34` (conv1, bn1, layer1.0.conv1, ...) so that its
    state dict, without `fc.*`, loads here with strict key matching.
    """

    def __init__(self) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(3, 64, 7, stride=2, padding=3, bias=False)
        self.bn1 = nn.BatchNorm2d(64)
        self.relu = nn.ReLU(inplace=True)
        self.maxpool = nn.MaxPool2d(3, stride=2, padding=1)
        inplanes = 64
        for i, (planes, blocks) in enumerate(zip(WIDTHS, RESNET34_LAYERS, strict=True), 1):
            stride = 1 if i == 1 else 2
            layers = [BasicBlock(inplanes, planes, stride)]
            layers += [BasicBlock(planes, planes) for _ in range(blocks - 1)]
            self.add_module(f"layer{i}", nn.Sequential(*layers))
            inplanes = planes
        self.avgpool = nn.AdaptiveAvgPool2d(1)
        for m in self.modules():  # torchvision's initialisation
            if isinstance(m, nn.Conv2d):
                nn.init.kaiming_normal_(m.weight, mode="fan_out", nonlinearity="relu")
            elif isinstance(m, nn.BatchNorm2d):
                nn.init.ones_(m.weight)
                nn.init.zeros_(m.bias)

    def forward(self, x: th.Tensor) -> th.Tensor:
        x = self.maxpool(self.relu(self.bn1(self.conv1(x))))
        x = self.layer4(self.layer3(self.layer2(self.layer1(x))))
        return th.flatten(self.avgpool(x), 1)


def load_resnet34_weights(model: ResNet34, path: str | Path) -> None:
    """Load a torchvision-format `resnet34` state dict (e.g. ImageNet weights) into `model`.

    The classifier (`fc.*`) is dropped; every other key must match exactly, else ValueError
    listing the missing and unexpected keys. A checkpoint wrapping the dict under
    "state_dict" is accepted.
    """
    state = th.load(Path(path), map_location="cpu", weights_only=True)
    if isinstance(state, dict) and isinstance(state.get("state_dict"), dict):
        state = state["state_dict"]
    if not isinstance(state, dict):
        raise ValueError(f"{path}: expected a state dict, got {type(state).__name__}")
    state = {k.removeprefix("module."): v for k, v in state.items() if not k.startswith("fc.")}
    expected = set(model.state_dict())
    missing, unexpected = sorted(expected - set(state)), sorted(set(state) - expected)
    if missing or unexpected:
        raise ValueError(
            f"{path} is not a torchvision resnet34 state dict: "
            f"missing keys {missing[:5]}{'...' if len(missing) > 5 else ''}, "
            f"unexpected keys {unexpected[:5]}{'...' if len(unexpected) > 5 else ''}"
        )
    try:
        model.load_state_dict(state, strict=True)
    except RuntimeError as err:  # right keys, wrong shapes
        raise ValueError(f"{path}: tensor shapes do not match resnet34: {err}") from err


class ResNet34Extractor(_ImageStateExtractor):
    """Fig. 2's shared CNN: ResNet-34 -> global average pool (512) -> concat with s (12).

    weights_path: a torchvision-format ImageNet `resnet34` state dict on disk (never downloaded);
                  None keeps torchvision's random initialisation.
    freeze_bn:    keep the BatchNorm statistics fixed (eval mode) during training. None means
                  "when pretrained weights are loaded": ImageNet statistics are kept, while a
                  randomly initialised network needs its statistics to be learnt.
    """

    def __init__(
        self,
        observation_space: spaces.Dict,
        weights_path: str | None = None,
        freeze_bn: bool | None = None,
    ) -> None:
        super().__init__(observation_space, image_features=512)
        self.backbone = ResNet34()
        if weights_path is not None:
            load_resnet34_weights(self.backbone, weights_path)
        self.freeze_bn = weights_path is not None if freeze_bn is None else freeze_bn
        self.register_buffer("mean", th.tensor(IMAGENET_MEAN).view(1, 3, 1, 1))
        self.register_buffer("std", th.tensor(IMAGENET_STD).view(1, 3, 1, 1))

    def train(self, mode: bool = True) -> ResNet34Extractor:
        super().train(mode)
        if self.freeze_bn:
            for m in self.modules():
                if isinstance(m, nn.BatchNorm2d):
                    m.eval()
        return self

    def encode(self, image: th.Tensor) -> th.Tensor:
        return self.backbone((image - self.mean) / self.std)


# --- Compact CNN -------------------------------------------------------------------------


class ConvTrunk(nn.Module):
    """Small conv stack (ReLU after each conv) -> flatten -> linear -> ReLU.

    Flattening (not pooling) keeps where things are in the frame, which is what avoidance needs.
    """

    def __init__(
        self,
        image_hw: tuple[int, int],
        channels: tuple[int, ...] = (32, 64, 64),
        kernels: tuple[int, ...] = (5, 3, 3),
        strides: tuple[int, ...] = (2, 2, 2),
        out_dim: int = 128,
    ) -> None:
        super().__init__()
        if not len(channels) == len(kernels) == len(strides):
            raise ValueError("channels, kernels and strides need the same length")
        layers: list[nn.Module] = []
        c_in = 3
        for c, k, s in zip(channels, kernels, strides, strict=True):
            layers += [nn.Conv2d(c_in, c, k, stride=s), nn.ReLU()]
            c_in = c
        self.convs = nn.Sequential(*layers, nn.Flatten())
        with th.no_grad():
            n_flat = self.convs(th.zeros(1, 3, *image_hw)).shape[1]
        self.linear = nn.Sequential(nn.Linear(n_flat, out_dim), nn.ReLU())
        self.out_dim = out_dim

    def forward(self, x: th.Tensor) -> th.Tensor:
        return self.linear(self.convs(x - 0.5))


class CompactCNNExtractor(_ImageStateExtractor):
    """A CPU-sized CNN, trained end to end by SAC: conv stack -> `features` -> concat with s."""

    def __init__(
        self,
        observation_space: spaces.Dict,
        channels: tuple[int, ...] = (32, 64, 64),
        kernels: tuple[int, ...] = (5, 3, 3),
        strides: tuple[int, ...] = (2, 2, 2),
        features: int = 128,
    ) -> None:
        super().__init__(observation_space, image_features=features)
        self.trunk = ConvTrunk(
            self.image_hw, tuple(channels), tuple(kernels), tuple(strides), features
        )

    def encode(self, image: th.Tensor) -> th.Tensor:
        return self.trunk(image)


# --- Supervised depth encoder ------------------------------------------------------------


DEPTH_HEADS = ("linear", "grid")  # named in mavca.profiles too


class DepthEncoder(nn.Module):
    """RGB frame -> embedding -> coarse depth grid (rows x cols), trained by supervision.

    head "linear": unpadded convs -> flatten -> embedding (embed_dim, ReLU) -> linear -> grid;
        the embedding is what the policy gets, the linear head exists only for pre-training.
    head "grid": padded convs keep a feature map near the grid's resolution; each cell is read
        locally (1x1 conv, pooled to the grid) plus a global term (flatten -> embed_dim -> grid)
        for context a local window lacks (how far away the floor line is). The policy gets the
        predicted proximity grid itself, so embed_dim must be rows * cols.
    Input: NCHW float in [0, 1].
    """

    def __init__(
        self,
        image_hw: tuple[int, int],
        grid: tuple[int, int] = (4, 8),
        channels: tuple[int, ...] = (32, 64, 64),
        kernels: tuple[int, ...] = (5, 3, 3),
        strides: tuple[int, ...] = (2, 2, 2),
        embed_dim: int = 64,
        head: str = "linear",
    ) -> None:
        super().__init__()
        if head not in DEPTH_HEADS:
            raise ValueError(f"head must be one of {DEPTH_HEADS}, got {head!r}")
        n_cells = grid[0] * grid[1]
        if head == "grid" and embed_dim != n_cells:
            raise ValueError(f"head 'grid' gives the policy the grid: embed_dim must be {n_cells}")
        self.image_hw, self.grid, self.embed_dim = tuple(image_hw), tuple(grid), embed_dim
        self.head_kind = head
        if head == "linear":
            self.trunk = ConvTrunk(
                self.image_hw, tuple(channels), tuple(kernels), tuple(strides), embed_dim
            )
            self.head = nn.Linear(embed_dim, n_cells)
            return
        layers: list[nn.Module] = []
        c_in = 3
        for c, k, s in zip(channels, kernels, strides, strict=True):
            layers += [nn.Conv2d(c_in, c, k, stride=s, padding=k // 2), nn.ReLU()]
            c_in = c
        self.convs = nn.Sequential(*layers)
        with th.no_grad():
            n_flat = self.convs(th.zeros(1, 3, *image_hw)).numel()
        self.local = nn.Conv2d(c_in, 1, 1)
        self.context = nn.Sequential(
            nn.Flatten(), nn.Linear(n_flat, embed_dim), nn.ReLU(), nn.Linear(embed_dim, n_cells)
        )

    def embed(self, x: th.Tensor) -> th.Tensor:
        if self.head_kind == "linear":
            return self.trunk(x)
        return self.forward(x).flatten(1)

    def forward(self, x: th.Tensor) -> th.Tensor:
        if self.head_kind == "linear":
            return self.head(self.embed(x)).view(-1, *self.grid)
        h = self.convs(x - 0.5)
        local = nn.functional.adaptive_avg_pool2d(self.local(h), self.grid)[:, 0]
        return local + self.context(h).view(-1, *self.grid)

    def conv_layers(self) -> list[nn.Conv2d]:
        convs = self.trunk.convs if self.head_kind == "linear" else self.convs
        return [m for m in convs if isinstance(m, nn.Conv2d)]


def encoder_config(encoder: DepthEncoder) -> dict[str, Any]:
    """The constructor arguments that rebuild `encoder` (`DepthEncoder(**config)`), as lists."""
    return {
        "image_hw": list(encoder.image_hw),
        "grid": list(encoder.grid),
        "channels": [m.out_channels for m in encoder.conv_layers()],
        "kernels": [m.kernel_size[0] for m in encoder.conv_layers()],
        "strides": [m.stride[0] for m in encoder.conv_layers()],
        "embed_dim": encoder.embed_dim,
        "head": encoder.head_kind,
    }


def save_depth_encoder(encoder: DepthEncoder, path: str | Path, **meta: Any) -> None:
    """Save the encoder's weights and constructor arguments in one torch file."""
    config = encoder_config(encoder)
    with atomic_path(path) as tmp:  # a killed run leaves no half encoder to resume from
        th.save({"config": config, "state_dict": encoder.state_dict(), "meta": meta}, tmp)


def load_depth_encoder(path: str | Path) -> DepthEncoder:
    """Inverse of `save_depth_encoder`."""
    data = th.load(Path(path), map_location="cpu", weights_only=True)
    encoder = DepthEncoder(
        **{k: tuple(v) if isinstance(v, list) else v for k, v in data["config"].items()}
    )
    encoder.load_state_dict(data["state_dict"])
    return encoder


class PretrainedEncoderExtractor(_ImageStateExtractor):
    """A supervised `DepthEncoder`, frozen: image -> embedding (embed_dim) -> concat with s.

    encoder_path: a file written by `save_depth_encoder`; its architecture must match
                  `encoder_kwargs`. None builds the architecture only (the weights then come
                  from the saved SB3 model that holds this extractor).
    """

    def __init__(
        self,
        observation_space: spaces.Dict,
        encoder_kwargs: dict[str, Any] | None = None,
        encoder_path: str | None = None,
    ) -> None:
        image_space, _ = _split_observation_space(observation_space)
        _, image_hw = image_layout(image_space)
        kwargs = {
            k: tuple(v) if isinstance(v, list) else v for k, v in (encoder_kwargs or {}).items()
        }
        encoder = DepthEncoder(image_hw, **kwargs)
        super().__init__(observation_space, image_features=encoder.embed_dim)
        if encoder_path is not None:
            loaded = load_depth_encoder(encoder_path)
            mine = (encoder.image_hw, encoder.embed_dim, encoder.head_kind)
            theirs = (loaded.image_hw, loaded.embed_dim, loaded.head_kind)
            if mine != theirs:
                raise ValueError(
                    f"{encoder_path}: encoder for images {theirs[0]}, embed {theirs[1]}, "
                    f"head {theirs[2]!r}; this policy needs {mine[0]}, embed {mine[1]}, "
                    f"head {mine[2]!r}"
                )
            encoder.load_state_dict(loaded.state_dict())
        self.encoder = encoder.requires_grad_(False).eval()

    def train(self, mode: bool = True) -> PretrainedEncoderExtractor:
        super().train(mode)
        self.encoder.eval()  # frozen
        return self

    def encode(self, image: th.Tensor) -> th.Tensor:
        with th.no_grad():
            return self.encoder.embed(image)


def frozen_encoders(model: Any) -> list[DepthEncoder]:
    """Every distinct frozen `DepthEncoder` of an SB3 model's policy: the shared one of actor
    and critic and the target critic's copy (SB3 keeps one there too)."""
    found: dict[int, DepthEncoder] = {}
    for module in model.policy.modules():
        if isinstance(module, PretrainedEncoderExtractor):
            found.setdefault(id(module.encoder), module.encoder)
    return list(found.values())


def policy_encoder(policy: str | Path | Any) -> DepthEncoder:
    """The frozen depth encoder of an SB3 policy (its actor's), the policy given as a model or a
    saved .zip; ValueError for a policy without one (an end-to-end image policy has no
    proximity grid to read)."""
    if isinstance(policy, str | Path):
        from stable_baselines3 import SAC

        policy = SAC.load(str(policy), device="cpu")
    extractor = getattr(policy.policy.actor, "features_extractor", None)
    encoder = getattr(extractor, "encoder", None)
    if not isinstance(encoder, DepthEncoder):
        raise ValueError(
            f"the policy's features extractor {type(extractor).__name__} holds no DepthEncoder: "
            "this needs a policy with a frozen depth encoder (extractor 'pretrained')"
        )
    return encoder.eval()


def load_encoder(path: str | Path) -> DepthEncoder:
    """A depth encoder, in eval mode, from either file that holds one: a saved policy (.zip,
    its frozen encoder: `policy_encoder`) or an encoder file of `save_depth_encoder`."""
    if str(path).endswith(".zip"):
        return policy_encoder(path)
    return load_depth_encoder(path).eval()


def encoder_architecture(encoder: DepthEncoder) -> tuple:
    """What must agree for one encoder's weights to serve in place of another's."""
    shapes = {k: tuple(v.shape) for k, v in encoder.state_dict().items()}
    return encoder.image_hw, encoder.grid, encoder.head_kind, shapes


EXTRACTORS = {
    "resnet34": ResNet34Extractor,
    "compact": CompactCNNExtractor,
    "pretrained": PretrainedEncoderExtractor,
}


# --- SAC policy with a critic-driven shared encoder ---------------------------------------


class _DetachedFeaturesActor(Actor):
    """An actor that reads the shared encoder's features without training it."""

    def extract_features(self, obs, features_extractor):  # noqa: ANN001, ANN201 (SB3 signature)
        with th.no_grad():
            return super().extract_features(obs, features_extractor)


class _TDEncoderCritic(ContinuousCritic):
    """A critic whose encoder is trained by its own TD loss.

    SB3's SAC calls the critic twice per gradient step: with replay-buffer actions for the TD
    loss, and with the actor's (differentiable) actions for the actor loss. Only the first
    reaches the encoder; the second treats the features as constants, which saves the
    encoder's backward pass and keeps the actor loss out of the encoder.
    """

    def forward(self, obs: th.Tensor, actions: th.Tensor) -> tuple[th.Tensor, ...]:
        with th.set_grad_enabled(th.is_grad_enabled() and not actions.requires_grad):
            features = self.extract_features(obs, self.features_extractor)
        qvalue_input = th.cat([features, actions], dim=1)
        return tuple(q_net(qvalue_input) for q_net in self.q_networks)


class SharedEncoderSACPolicy(SACPolicy):
    """SAC policy with one encoder shared by actor and critic (Fig. 2).

    encoder_driver: "critic" - the encoder belongs to the critic and is trained by the TD loss;
                    the actor reads detached features (SAC-AE, DrQ).
                    "actor"  - SB3's ``share_features_extractor=True``: the encoder is trained
                    by the actor loss only.
    """

    def __init__(self, *args: Any, encoder_driver: str = "critic", **kwargs: Any) -> None:
        if encoder_driver not in ENCODER_DRIVERS:
            raise ValueError(f"unknown encoder_driver {encoder_driver!r}; valid: {ENCODER_DRIVERS}")
        self.encoder_driver = encoder_driver
        kwargs["share_features_extractor"] = True
        super().__init__(*args, **kwargs)

    def _build(self, lr_schedule) -> None:  # noqa: ANN001 (SB3 signature)
        if self.encoder_driver == "actor":
            super()._build(lr_schedule)
            return
        self.critic = self.make_critic()
        self.actor = self.make_actor(features_extractor=self.critic.features_extractor)
        actor_params = [
            p for n, p in self.actor.named_parameters() if not n.startswith("features_extractor.")
        ]
        self.actor.optimizer = self.optimizer_class(
            actor_params, lr=lr_schedule(1), **self.optimizer_kwargs
        )
        self.critic.optimizer = self.optimizer_class(
            self.critic.parameters(), lr=lr_schedule(1), **self.optimizer_kwargs
        )
        self.critic_target = self.make_critic()
        self.critic_target.load_state_dict(self.critic.state_dict())
        self.critic_target.set_training_mode(False)

    def make_actor(self, features_extractor: BaseFeaturesExtractor | None = None) -> Actor:
        if self.encoder_driver == "actor":
            return super().make_actor(features_extractor)
        kwargs = self._update_features_extractor(self.actor_kwargs, features_extractor)
        return _DetachedFeaturesActor(**kwargs).to(self.device)

    def make_critic(
        self, features_extractor: BaseFeaturesExtractor | None = None
    ) -> ContinuousCritic:
        if self.encoder_driver == "actor":
            return super().make_critic(features_extractor)
        kwargs = self._update_features_extractor(self.critic_kwargs, features_extractor)
        kwargs["share_features_extractor"] = False
        return _TDEncoderCritic(**kwargs).to(self.device)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data["encoder_driver"] = self.encoder_driver
        return data
