"""Image-size variants of the depth encoder, and frames of one flight at several image sizes.

Issue #34 asks whether the depth encoder transfers better from 72 x 128 or the paper's
144 x 256 frames than from the cpu profile's 36 x 64, and at what cost
(`benchmarks/resolution_study.py`, docs/perception.md). `variant_profile` derives each variant
from a profile: the same `pretrain` encoder with one more stride-2 layer per doubling of the
image, so that every variant ends on the same feature map and head (the cpu profile's 9 x 16)
and has the same weights' shapes.

The env renders each image size directly: TinyRenderer samples one ray per pixel centre, and
curved solids get coarser facets below 256 px of width (`mavca.render.facet_width`), so a
36 x 64 frame of the env is not a 144 x 256 frame averaged down. `MultiViewEnv` therefore
flies one episode at the profile's image size and draws every frame also at other sizes, from
the same camera pose, with the same look (textures, light, background of
`mavca.randomization`) and the same photometric jitter draws: each variant sees the frames
the env would give it, all of one flight. The depth of the largest view, the finest, is every
variant's truth. `area_downsample` is the other way to make the small frames (the large ones
averaged down), for the comparison of the two.
"""

from __future__ import annotations

import contextlib
import itertools
from collections.abc import Sequence

import numpy as np
from tqdm.auto import tqdm

from mavca import perception, randomization
from mavca.pretrain import depth_targets, frame_stream
from mavca.profiles import Profile, ProfileSource, RandomizeArgs, load_profile, with_changes
from mavca.render import DEFAULT_LIGHTING, Renderer

Size = tuple[int, int]


def size_name(size: Sequence[int]) -> str:
    """'36x64' for (36, 64): (height, width), as the profiles write image sizes."""
    return f"{size[0]}x{size[1]}"


def variant_sizes(profile: ProfileSource) -> tuple[Size, ...]:
    """The image sizes a profile's encoder has variants for: its own, then doubled as many
    times as its `pretrain.strides` have stride-1 layers to turn into stride 2."""
    profile = load_profile(profile)
    h, w = profile.env.image_size
    n = sum(s == 1 for s in profile.pretrain.strides)
    return tuple((h * 2**k, w * 2**k) for k in range(n + 1))


def variant_strides(strides: Sequence[int], doublings: int) -> tuple[int, ...]:
    """The strides with the first `doublings` stride-1 layers made stride 2: each doubling of
    the image halves the feature map once more, so it ends as the original's."""
    ones = [i for i, s in enumerate(strides) if s == 1]
    if not 0 <= doublings <= len(ones):
        raise ValueError(
            f"strides {list(strides)} allow 0 to {len(ones)} doublings, got {doublings}"
        )
    out = list(strides)
    for i in ones[:doublings]:
        out[i] = 2
    return tuple(out)


def variant_profile(profile: ProfileSource, size: Sequence[int]) -> Profile:
    """The profile with env.image_size = size and the `pretrain` encoder's strides for it
    (`variant_strides`). size must be one of `variant_sizes`, else ValueError naming them."""
    profile = load_profile(profile)
    sizes = variant_sizes(profile)
    size = tuple(int(v) for v in size)
    if size not in sizes:
        valid = ", ".join(size_name(s) for s in sizes)
        raise ValueError(f"image size {size_name(size)} has no variant; valid: {valid}")
    strides = variant_strides(profile.pretrain.strides, sizes.index(size))
    return with_changes(profile, env={"image_size": list(size)}, pretrain={"strides": strides})


def area_downsample(images: np.ndarray, size: Sequence[int]) -> np.ndarray:
    """uint8 images (N, H, W, C) averaged over f x f pixel blocks to (N, h, w, C), f = H / h
    = W / w an integer (rounded to the nearest grey level, halves up)."""
    n, h, w, c = images.shape
    rows, cols = size
    f = h // rows
    if rows * f != h or cols * f != w:
        raise ValueError(f"cannot area-downsample {h}x{w} to {rows}x{cols}: not one integer factor")
    blocks = images.reshape(n, rows, f, cols, f, c).sum(axis=(2, 4), dtype=np.uint32)
    return ((blocks + f * f // 2) // (f * f)).astype(np.uint8)


class MultiViewEnv(randomization.RandomizedTeleopEnv):
    """A with-depth TeleopEnv (randomized as `RandomizedTeleopEnv` when `args` is given and an
    episode is set) whose every observation also holds "views", {size: RGB} drawn at the same
    camera pose with the same look and photometric jitter, and "view_depth", the depth of
    the largest view. Its own frame ("image", "depth", what APF-CATF flies by) and its draws
    from rng are those of the env without views."""

    def __init__(
        self,
        views: Sequence[Sequence[int]],
        args: RandomizeArgs | None = None,
        rng: np.random.Generator | None = None,
        **kwargs,  # noqa: ANN003 (TeleopEnv's)
    ) -> None:
        super().__init__(args, rng, **kwargs)
        sizes = [tuple(int(v) for v in size) for size in views]
        if not sizes:
            raise ValueError("views must name at least one image size")
        self.depth_size = max(sizes, key=lambda s: s[0] * s[1])
        self._views = {s: Renderer(s, body_fixed=self.body_fixed_camera) for s in sizes}

    def _load(self, world) -> None:  # noqa: ANN001 (World)
        super()._load(world)
        textures = self.episode.textures if self.episode else None
        for renderer in self._views.values():
            renderer.load_world(world, textures)

    def _observation(self) -> dict[str, np.ndarray]:
        plain = self.episode is None or self.episode.plain
        before = None if plain else self.rng.bit_generator.state
        obs = super()._observation()  # sets camera_pose; draws the jitter from rng
        look = (
            (DEFAULT_LIGHTING, None) if plain else (self.episode.lighting, self.episode.background)
        )
        obs["views"] = {}
        for size, renderer in self._views.items():
            rgb, depth = renderer.render(*self.camera_pose, size == self.depth_size, *look)
            obs["views"][size] = rgb if plain else self._replayed_jitter(rgb, before)
            if depth is not None:
                obs["view_depth"] = depth
        return obs

    def _replayed_jitter(self, rgb: np.ndarray, state: dict) -> np.ndarray:
        """rgb with the photometric jitter the frame got, from a copy of rng as it was before
        the frame: the same pose draws, then the same jitter parameters (only the pixel noise
        differs, as it is drawn per pixel)."""
        rng = np.random.Generator(type(self.rng.bit_generator)())
        rng.bit_generator.state = state
        randomization.jitter_pose(rng, self.state.p, self.state.R, self.args)
        if rng.random() < self.args.photometric_fraction:
            return randomization.jitter_image(rgb, rng, self.args)
        return rgb

    def close(self) -> None:
        for renderer in self._views.values():
            renderer.close()
        super().close()


def collect_view_frames(
    profile: ProfileSource,
    sizes: Sequence[Sequence[int]],
    n_frames: int,
    seed: int,
    progress: bool = False,
) -> tuple[dict[Size, np.ndarray], np.ndarray]:
    """({size: images uint8 (N, h, w, 3)}, depth targets (N, rows, cols) from the largest
    size's depth) of the frames `mavca.pretrain.collect_depth_frames` flies for the profile
    (at its image size, randomized by `pretrain.randomize` if set), drawn at every size."""
    profile = load_profile(profile)
    pre = profile.pretrain
    rng = np.random.default_rng(seed)
    sizes = [tuple(int(v) for v in size) for size in sizes]
    images = {s: np.empty((n_frames, *s, 3), np.uint8) for s in sizes}
    targets = np.empty((n_frames, *pre.grid), np.float32)
    bar = tqdm(total=n_frames, desc="frames", unit="frame", disable=not progress)
    with contextlib.ExitStack() as stack:
        env = MultiViewEnv(sizes, pre.randomize, rng, **profile.env.gym_kwargs())
        stack.callback(env.close)
        bank = None
        if pre.randomize is not None:
            bank = stack.enter_context(randomization.texture_bank(rng, pre.randomize))
        for i, obs in enumerate(itertools.islice(frame_stream(env, rng, pre, bank), n_frames)):
            for size in sizes:
                images[size][i] = obs["views"][size]
            targets[i] = depth_targets(obs["view_depth"][None], pre.grid, pre.depth_max)[0]
            bar.update(1)
    bar.close()
    return images, targets


def collect_group_views(
    group: str,
    n_frames: int,
    n_scenes: int,
    image_size: Sequence[int],
    sizes: Sequence[Sequence[int]],
    grid: tuple[int, int],
    seed: int = 0,
    steps_per_scene: int = perception.STEPS_PER_SCENE,
) -> dict:
    """`mavca.perception.collect_group`'s frames of a group (the "perturbed" flier, flown at
    image_size: the same scenes, flights and frame draws), drawn at every size. Returns
    "views" {size: images}, "true" (the grid of the largest size's depth), "true_own" (of the
    depth at image_size, the benchmark's own truth) and "scene" (indices)."""
    sizes = [tuple(int(v) for v in size) for size in sizes]
    views, true, true_own, scene = {s: [] for s in sizes}, [], [], []
    per_scene = perception.frames_per_scene(n_frames, n_scenes)
    for k, n in enumerate(per_scene):
        rng = perception.scene_rng(seed, "perturbed", group, k)
        world = perception.group_world(group, k)
        env = MultiViewEnv(sizes, world=world, image_size=tuple(image_size))
        frames = list(perception.scene_flight(env, "perturbed", rng, steps_per_scene))
        env.close()
        keep = np.sort(rng.choice(len(frames), size=min(n, len(frames)), replace=False))
        for size in sizes:
            views[size].append(np.stack([frames[i]["views"][size] for i in keep]))
        fine = np.stack([frames[i]["view_depth"] for i in keep])
        own = np.stack([frames[i]["depth"] for i in keep])
        true.append(depth_targets(fine, grid, perception.DEPTH_MAX))
        true_own.append(depth_targets(own, grid, perception.DEPTH_MAX))
        scene.append(np.full(len(keep), k))
    return {
        "views": {s: np.concatenate(v) for s, v in views.items()},
        "true": np.concatenate(true),
        "true_own": np.concatenate(true_own),
        "scene": np.concatenate(scene),
    }
