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

`RandomizedTeleopEnv` flies the world with its distractors (it collides with them), as
`mavca.pretrain.collect_depth_frames` flies any episode (APF-CATF or tracking, AR(1) jerk
noise), and draws each frame once, at the jittered pose with the episode's look: image and depth
come from that one render, so every proximity target is exact for its image. Only training
catalog types, `TRAIN_MATERIALS` (and grass or sand as open-field ground) and procedural
textures are ever drawn: the held-out catalog, materials, barrier kinds and filler, and the FP
and PG scenes, are only tested on.

    python -m mavca.pretrain --randomize mavca/profiles/randomize.yaml --out encoder_dr.pt
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import os
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import NamedTuple

import numpy as np
import yaml
from scipy import ndimage

from mavca import paper
from mavca.atomic import atomic_open
from mavca.collide import Collider
from mavca.envs import TeleopEnv
from mavca.profiles import RandomizeArgs, with_changes
from mavca.render import DEFAULT_LIGHTING, Lighting, Renderer
from mavca.worlds import materials, scenes
from mavca.worlds.primitives import Primitive, World, rpy_to_matrix
from mavca.worlds.scenarios import TRAIN_SEED_RANGE, make_world

DEFAULT_SETTINGS = Path(__file__).resolve().parent / "profiles" / "randomize.yaml"
DISTRACTOR_KINDS = ("box", "cylinder", "sphere")
DISTRACTOR_TOP = 8.0  # distractor centres lie at most this far above the floor [m]
LUMA = np.array([0.299, 0.587, 0.114])  # ITU-R 601 weights: grey of an RGB image
JITTER_CLIP = 2.0  # camera jitter is clipped at this many standard deviations
BANK_PREFIX = "mavca_textures_"  # a texture bank's folder: <tmp>/mavca_textures_<pid>_<random>


# --- Textures --------------------------------------------------------------------------------


class TextureBank:
    """`size` randomized textures as PNG files in a temporary folder (removed by `close`):
    a `procedural_fraction` of them `materials.random_texture` patterns, the rest training
    materials recoloured (hue, saturation, brightness). Deterministic in rng."""

    def __init__(self, rng: np.random.Generator, args: RandomizeArgs) -> None:
        remove_orphan_banks()
        self.folder = Path(tempfile.mkdtemp(prefix=f"{BANK_PREFIX}{os.getpid()}_"))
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


def remove_orphan_banks(folder: str | Path | None = None) -> list[Path]:
    """Remove the texture banks whose process has ended (a pool worker killed by SIGKILL when
    its run stopped runs no clean-up); returns what was removed."""
    removed = []
    for path in Path(folder or tempfile.gettempdir()).glob(f"{BANK_PREFIX}*_*"):
        pid = path.name[len(BANK_PREFIX) :].split("_", 1)[0]
        if pid.isdigit() and not Path(f"/proc/{pid}").exists():
            shutil.rmtree(path, ignore_errors=True)
            removed.append(path)
    return removed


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


def load_settings(path: str | Path = DEFAULT_SETTINGS) -> RandomizeArgs:
    """The `pretrain.randomize` section stored on its own in a YAML file (checked)."""
    spec = yaml.safe_load(Path(path).read_text())
    return with_changes("cpu", pretrain={"randomize": spec}).pretrain.randomize


def _floats(values) -> tuple[float, ...]:  # noqa: ANN001 (any sequence of numbers)
    return tuple(float(v) for v in values)
