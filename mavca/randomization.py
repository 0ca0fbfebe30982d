"""Domain randomization of the depth encoder's training frames, so that perception transfers.

The shipped encoder was fitted on frames of training corridors only (the TL catalog and
materials, walls and ceiling everywhere, one light): it reads the look of those corridors, and
its proximity grid fails on unseen objects, materials and outdoor scenes. Here each training
frame is drawn differently (`pretrain.randomize` of the profile, `RandomizeArgs`):

- per episode (`draw_episode`): the world, a training corridor or an open field
  (`scenes.open_field`: ground and sky, no walls), with random distractor solids added; which
  materials are drawn with a texture of the bank (recoloured training materials or procedural
  patterns, `TextureBank`); the light (direction, colour, ambient, diffuse, specular); the
  background (what lies beyond the far plane: the sky outdoors);
- per frame: the camera pose, jittered inside the MAV's collision sphere (`jitter_pose`), and
  the image's photometry (`jitter_image`: gains, saturation, contrast, brightness, gamma,
  blur, noise).

The MAV flies the world with its distractors as `mavca.pretrain.perturbed_flight` flies the
corridors (APF-CATF or tracking, AR(1) jerk noise); each frame is then rendered once more by a
renderer of our own, at the jittered pose and with the episode's look, and its proximity target
comes from that render's depth, so every target is exact for its image. Only training catalog
types, `TRAIN_MATERIALS` (and grass or sand as open-field ground) and procedural textures are
ever drawn: the held-out catalog, materials, barrier kinds and filler, and the FP and PG scenes,
are only tested on.

    images, targets = collect_randomized_frames(profile, n_frames=40_000, seed=0)
    python -m mavca.randomization --out data/models/cpu/encoder_dr.pt --policy-out ...
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
import math
import shutil
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path
from typing import NamedTuple

import numpy as np
import yaml
from scipy import ndimage
from tqdm.auto import tqdm

from mavca import paper
from mavca.atomic import atomic_open, write_atomic
from mavca.baseline import APFCATF
from mavca.collide import Collider
from mavca.envs import TeleopEnv
from mavca.profiles import Profile, RandomizeArgs, load_profile, with_changes
from mavca.render import DEFAULT_LIGHTING, Lighting, Renderer
from mavca.worlds import materials, scenes
from mavca.worlds.primitives import Primitive, World, rpy_to_matrix
from mavca.worlds.scenarios import TRAIN_SEED_RANGE, make_world

DEFAULT_SETTINGS = Path(__file__).resolve().parent / "profiles" / "randomize.yaml"
DISTRACTOR_KINDS = ("box", "cylinder", "sphere")
DISTRACTOR_TOP = 8.0  # distractor centres lie at most this far above the floor [m]
LUMA = np.array([0.299, 0.587, 0.114])  # ITU-R 601 weights: grey of an RGB image
JITTER_CLIP = 2.0  # camera jitter is clipped at this many standard deviations


# --- Textures --------------------------------------------------------------------------------


class TextureBank:
    """`size` randomized textures as PNG files in a temporary folder (removed by `close`):
    a `procedural_fraction` of them `materials.random_texture` patterns, the rest training
    materials recoloured (hue, saturation, brightness). Deterministic in rng."""

    def __init__(self, rng: np.random.Generator, args: RandomizeArgs) -> None:
        self.folder = Path(tempfile.mkdtemp(prefix="mavca_textures_"))
        self.paths: list[str] = []
        self.sources: list[str] = []  # per texture: "procedural" or the material recoloured
        n_procedural = int(round(args.procedural_fraction * args.texture_bank))
        for k in range(args.texture_bank):
            if k < n_procedural:
                source, rgb = "procedural", materials.random_texture(rng)
            else:
                source = str(rng.choice(materials.TRAIN_MATERIALS))
                rgb = materials.recolored(
                    materials.texture_rgb(source) / 255.0,
                    rng.uniform(-args.hue_shift, args.hue_shift),
                    rng.uniform(*args.texture_saturation),
                    rng.uniform(*args.texture_value),
                )
            self.paths.append(self._write(rgb, k))
            self.sources.append(source)

    def _write(self, rgb: np.ndarray, k: int) -> str:
        from PIL import Image  # pillow ships with matplotlib

        path = self.folder / f"random_{k:03d}.png"
        with atomic_open(path, "wb") as f:
            image = Image.fromarray((rgb * 255.0 + 0.5).astype(np.uint8), mode="RGB")
            image.save(f, "PNG", compress_level=1)  # a temporary file: speed over size
        return str(path)

    def close(self) -> None:
        shutil.rmtree(self.folder, ignore_errors=True)


@contextlib.contextmanager
def texture_bank(rng: np.random.Generator, args: RandomizeArgs) -> Iterator[TextureBank]:
    """A `TextureBank`, removed from disk when the block ends."""
    bank = TextureBank(rng, args)
    try:
        yield bank
    finally:
        bank.close()


# --- One episode: world and look -------------------------------------------------------------


class Episode(NamedTuple):
    """How one episode's frames are drawn: its world and look (plain: as the env draws it)."""

    world: World
    plain: bool
    textures: dict[str, str]  # material -> PNG drawn instead of its own texture
    lighting: Lighting
    background: tuple[int, int, int] | None  # None: the renderer's sky or indoor grey


def training_world(rng: np.random.Generator, args: RandomizeArgs) -> World:
    """A training corridor or, with probability open_field_fraction, an open field (seeds of
    the training range, never an evaluation seed), with distractors added."""
    if rng.random() < args.open_field_fraction:
        world = scenes.open_field(int(rng.integers(*TRAIN_SEED_RANGE)), name="train_open_field")
    else:
        world = make_world("train", rng=rng)
    return with_distractors(world, rng, args)


def with_distractors(world: World, rng: np.random.Generator, args: RandomizeArgs) -> World:
    """The world with random boxes, cylinders and spheres of training materials added (any
    orientation, anywhere past the start zone up to x_max, from the floor to DISTRACTOR_TOP)."""
    n = int(rng.integers(args.distractors[0], args.distractors[1] + 1))
    (_, y0, z0), (_, y1, z1) = world.bounds
    prims = []
    for _ in range(n):
        kind = str(rng.choice(DISTRACTOR_KINDS))
        size = rng.uniform(*args.distractor_size, size=3)
        size = {"box": size, "cylinder": size[:2], "sphere": size[:1]}[kind]
        centre = (
            rng.uniform(paper.START_CLEAR_X, world.x_max),
            rng.uniform(y0, y1),
            rng.uniform(z0, min(z1, z0 + DISTRACTOR_TOP)),
        )
        rpy = rng.uniform(-math.pi, math.pi, size=3)
        material = str(rng.choice(materials.TRAIN_MATERIALS))
        prims.append(
            Primitive(kind, _floats(centre), _floats(size), _floats(rpy), material, "distractor")
        )
    meta = dict(world.meta, n_distractors=n)
    return dataclasses.replace(world, primitives=world.primitives + tuple(prims), meta=meta)


def draw_lighting(rng: np.random.Generator, args: RandomizeArgs) -> Lighting:
    """A light from a random direction (elevation in range, any azimuth), colour and weights."""
    elevation = math.radians(rng.uniform(*args.light_elevation_deg))
    azimuth = rng.uniform(0.0, 2.0 * math.pi)
    direction = (
        math.cos(elevation) * math.cos(azimuth),
        math.cos(elevation) * math.sin(azimuth),
        math.sin(elevation),
    )
    color = _floats(1.0 - rng.uniform(0.0, args.light_tint, size=3))
    return Lighting(
        _floats(direction),
        color,
        float(rng.uniform(*args.light_ambient)),
        float(rng.uniform(*args.light_diffuse)),
        float(rng.uniform(*args.light_specular)),
    )


def draw_episode(rng: np.random.Generator, args: RandomizeArgs, bank: TextureBank) -> Episode:
    """The world and look of one episode (see the module docstring)."""
    world = training_world(rng, args)
    if rng.random() < args.plain_fraction:
        return Episode(world, True, {}, DEFAULT_LIGHTING, None)
    textures = {}
    for material in sorted({p.material for p in world.primitives}):
        if rng.random() < args.texture_fraction:
            textures[material] = bank.paths[int(rng.integers(len(bank.paths)))]
    background = None
    if rng.random() < args.background_fraction:
        background = tuple(int(v) for v in rng.integers(0, 256, size=3))
    return Episode(world, False, textures, draw_lighting(rng, args), background)


# --- Per frame: camera pose and photometry ---------------------------------------------------


def jitter_pose(
    rng: np.random.Generator, position: np.ndarray, rotation: np.ndarray, args: RandomizeArgs
) -> tuple[np.ndarray, np.ndarray]:
    """The camera pose moved by Gaussian offsets (camera_position_std per axis [m]) and turned
    by Gaussian roll, pitch, yaw in the body frame (camera_angle_std_deg), both clipped at
    JITTER_CLIP std: the camera stays inside the MAV's collision sphere."""
    offset = args.camera_position_std * np.clip(rng.standard_normal(3), -JITTER_CLIP, JITTER_CLIP)
    angles = math.radians(args.camera_angle_std_deg) * np.clip(
        rng.standard_normal(3), -JITTER_CLIP, JITTER_CLIP
    )
    turned = np.asarray(rotation, float) @ rpy_to_matrix(*angles)
    return np.asarray(position, float) + offset, turned


def jitter_image(image: np.ndarray, rng: np.random.Generator, args: RandomizeArgs) -> np.ndarray:
    """Photometric jitter of a uint8 RGB frame: per-channel gain, saturation, contrast about the
    mean, additive brightness, gamma, (sometimes) Gaussian blur, then Gaussian pixel noise."""
    x = image.astype(np.float32) / 255.0
    x = x * (1.0 + rng.uniform(-args.channel_gain, args.channel_gain, size=3)).astype(np.float32)
    grey = (x @ LUMA.astype(np.float32))[..., None]
    x = grey + rng.uniform(*args.saturation) * (x - grey)
    mean = x.mean()
    x = mean + rng.uniform(*args.contrast) * (x - mean) + rng.uniform(-1, 1) * args.brightness
    x = np.clip(x, 0.0, 1.0) ** rng.uniform(*args.gamma)
    if rng.random() < args.blur_fraction:
        sigma = rng.uniform(*args.blur_sigma_px)
        x = ndimage.gaussian_filter(x, sigma=(sigma, sigma, 0.0), mode="nearest")
    x = x * 255.0 + rng.uniform(*args.pixel_noise_std) * rng.standard_normal(x.shape)
    return np.clip(np.rint(x), 0, 255).astype(np.uint8)


class RandomizedTeleopEnv(TeleopEnv):
    """mavca/Teleop-v0 (with depth) whose every frame is drawn with the episode's look at a
    jittered camera pose: image and depth come from that one render, so the depth target and
    the APF-CATF flying the episode see the same camera. `next_episode` sets the world and look
    of the next `reset`; rng draws the per-frame jitter."""

    def __init__(self, args: RandomizeArgs, rng: np.random.Generator, **kwargs) -> None:  # noqa: ANN003 (TeleopEnv's)
        super().__init__(**{**kwargs, "with_depth": True})
        self.args, self.rng = args, rng
        self.episode: Episode | None = None
        self.camera_pose: tuple[np.ndarray, np.ndarray] | None = None  # of the last frame

    def next_episode(self, episode: Episode) -> None:
        """Fly `episode.world` with its look from the next reset on."""
        self.episode = episode
        self.world, self._fixed_world = episode.world, True

    def _load(self, world: World) -> None:  # TeleopEnv's, with the episode's textures
        if self._renderer is None:
            self._renderer = Renderer(self.image_size, body_fixed=self.body_fixed_camera)
        self._renderer.load_world(world, self.episode.textures if self.episode else None)
        if self._loaded is not world:
            self._collider = Collider(world, paper.MAV_RADIUS)
            self._loaded = world

    def _observation(self) -> dict[str, np.ndarray]:
        if self.episode is None or self.episode.plain:
            self.camera_pose = (self.state.p.copy(), self.state.R.copy())
            return super()._observation()
        pose = self.camera_pose = jitter_pose(self.rng, self.state.p, self.state.R, self.args)
        rgb, depth = self._renderer.render(*pose, True, self.episode.lighting,
                                           self.episode.background)  # fmt: skip
        if self.rng.random() < self.args.photometric_fraction:
            rgb = jitter_image(rgb, self.rng, self.args)
        self._frame = rgb
        return {"image": rgb, "state": self._state_vector(), "depth": depth}


# --- Collection ------------------------------------------------------------------------------


def collect_randomized_frames(
    profile: Profile, n_frames: int, seed: int, progress: bool = False
) -> tuple[np.ndarray, np.ndarray]:
    """(images uint8 (N, H, W, 3), proximity targets (N, rows, cols)) of domain-randomized
    frames (`pretrain.randomize`), flown as `mavca.pretrain.perturbed_flight`; deterministic in
    seed."""
    from mavca.pretrain import depth_targets, perturbed_flight

    pre = profile.pretrain
    args = pre.randomize
    if args is None:
        raise ValueError(f"profile {profile.name!r}: pretrain.randomize is null (off)")
    rng = np.random.default_rng(seed)
    h, w = profile.env.image_size
    images = np.empty((n_frames, h, w, 3), np.uint8)
    targets = np.empty((n_frames, *pre.grid), np.float32)
    env = RandomizedTeleopEnv(args, rng, **profile.env.gym_kwargs())
    apf, i = APFCATF(), 0
    bar = tqdm(total=n_frames, desc="randomized frames", unit="frame") if progress else None
    with texture_bank(rng, args) as bank:
        while i < n_frames:
            env.next_episode(draw_episode(rng, args, bank))
            for obs, _ in perturbed_flight(env, rng, pre, apf):
                images[i] = obs["image"]
                targets[i] = depth_targets(obs["depth"][None], pre.grid, pre.depth_max)[0]
                i += 1
                if i == n_frames:
                    break
            if bar is not None:
                bar.update(i - bar.n)
    env.close()
    if bar is not None:
        bar.close()
    return images, targets


def load_settings(path: str | Path = DEFAULT_SETTINGS) -> RandomizeArgs:
    """The `pretrain.randomize` section stored on its own in a YAML file (checked)."""
    spec = yaml.safe_load(Path(path).read_text())
    return with_changes("cpu", pretrain={"randomize": spec}).pretrain.randomize


def _floats(values) -> tuple[float, ...]:  # noqa: ANN001 (any sequence of numbers)
    return tuple(float(v) for v in values)


# --- Command line ----------------------------------------------------------------------------


def train_randomized_encoder(
    profile: Profile,
    out_path: str | Path,
    init_encoder: str | Path | None = None,
    epochs: int | None = None,
    progress: bool = True,
) -> dict:
    """Collect `pretrain.n_frames` randomized frames, fit the encoder (continuing from
    `init_encoder`, a policy zip or encoder file, if given), save it and its report (.json)."""
    from mavca.atomic import atomic_path
    from mavca.policy import load_depth_encoder, save_depth_encoder
    from mavca.pretrain import fit_depth_encoder

    pre = profile.pretrain
    t0 = time.time()
    images, targets = collect_randomized_frames(profile, pre.n_frames, pre.seed, progress)
    t_data = time.time() - t0
    encoder = None
    if init_encoder is not None:
        if str(init_encoder).endswith(".zip"):
            from mavca.policy import policy_encoder

            encoder = policy_encoder(init_encoder)
        else:
            encoder = load_depth_encoder(init_encoder)
    encoder, report = fit_depth_encoder(images, targets, profile, progress, encoder=encoder,
                                        epochs=epochs)  # fmt: skip
    report.update(
        data_seconds=round(t_data, 1),
        seconds=round(time.time() - t0, 1),
        init_encoder=None if init_encoder is None else str(init_encoder),
        randomize=dataclasses.asdict(pre.randomize),
    )
    out_path = Path(out_path)
    with atomic_path(out_path) as tmp:
        save_depth_encoder(encoder, tmp, grid=list(pre.grid), depth_max=pre.depth_max,
                           randomized=True)  # fmt: skip
    write_atomic(out_path.with_suffix(".json"), json.dumps(report, indent=1))
    return report


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(
        prog="python -m mavca.randomization",
        description="Train the depth encoder on domain-randomized frames (and build a policy "
        "with it).",
    )
    parser.add_argument("--profile", default="cpu", help="profile of the image size, the "
                        "encoder and its fit (default: cpu)")  # fmt: skip
    parser.add_argument("--randomize", default=str(DEFAULT_SETTINGS),
                        help="YAML file of the pretrain.randomize section")  # fmt: skip
    parser.add_argument("--frames", type=int, help="frames to collect (default: the profile's)")
    parser.add_argument("--epochs", type=int, help="epochs of the fit (default: the profile's)")
    parser.add_argument("--seed", type=int, help="seed of collection and fit (default: profile)")
    parser.add_argument("--init", help="continue the fit from this encoder (.pt) or policy's")
    parser.add_argument("--out", required=True, help="encoder file to write (.pt)")
    parser.add_argument("--policy", help="a SAC policy zip whose encoder is then replaced...")
    parser.add_argument("--policy-out", help="... in this copy of it")
    parser.add_argument("--torch-threads", type=int, default=1)
    a = parser.parse_args(argv)
    import torch as th

    th.set_num_threads(a.torch_threads)
    settings = yaml.safe_load(Path(a.randomize).read_text())
    changes = {"randomize": settings}
    if a.frames is not None:
        changes["n_frames"] = a.frames
    if a.seed is not None:
        changes["seed"] = a.seed
    profile = with_changes(load_profile(a.profile), pretrain=changes)
    report = train_randomized_encoder(profile, a.out, a.init, a.epochs)
    print(json.dumps({k: v for k, v in report.items() if k not in ("history", "randomize")}))
    if a.policy is not None:
        from mavca.policy import replace_encoder

        replace_encoder(a.policy, a.out, a.policy_out or Path(a.out).with_suffix(".zip"))


if __name__ == "__main__":
    main()
