"""Supervised pre-training of the frozen image encoder (policy extractor "pretrained").

Pixel SAC on a CPU is bound by the CNN's gradient steps. The cpu profile therefore trains its
encoder once, by supervision, as the paper leans on ImageNet for its ResNet-34: it flies random
training corridors (`collect_depth_frames`), renders each frame with its ground-truth depth,
and fits a small CNN (`mavca.policy.DepthEncoder`) to predict a coarse grid of the per-cell
minimum depth from the RGB frame (`fit_depth_encoder`). `mavca.train` then freezes it and SAC
trains only the MLP heads on its embedding. The profile's `pretrain` section holds every value;
its `randomize` subsection (null: off) draws domain-randomized frames (`mavca.randomization`).

    python -m mavca.pretrain --profile cpu --out encoder.pt [--randomize settings.yaml]
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import itertools
import json
import time
from collections.abc import Iterator
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch as th
from tqdm.auto import tqdm

from mavca import randomization
from mavca.atomic import atomic_path, savez_atomic, write_atomic
from mavca.baseline import APFCATF, tracking_action
from mavca.policy import (
    DepthEncoder,
    load_encoder,
    save_depth_encoder,
    to_nchw,
)
from mavca.profiles import PretrainArgs, Profile, ProfileSource, load_profile, with_changes


def depth_targets(depth: np.ndarray, grid: tuple[int, int], depth_max: float) -> np.ndarray:
    """Coarse proximity grid: per cell, 1 - min(depth, depth_max) / depth_max (1 = touching).

    depth: (N, H, W) metres; H and W are cropped to multiples of the grid.
    """
    n, h, w = depth.shape
    rows, cols = grid
    d = depth[:, : h - h % rows, : w - w % cols]
    cells = d.reshape(n, rows, d.shape[1] // rows, cols, d.shape[2] // cols).min(axis=(2, 4))
    return (1.0 - np.minimum(cells, depth_max) / depth_max).astype(np.float32)


def perturbed_flight(
    env: gym.Env, rng: np.random.Generator, pre: PretrainArgs, apf: APFCATF
) -> Iterator[tuple[dict, dict]]:
    """One episode of the frame collection: (obs, info) at every step, from the reset on.

    The episode is flown by one of two behaviours, both with an AR(1) jerk perturbation of a
    random scale: the APF-CATF baseline (with probability `apf_fraction`; it reads the
    ground-truth depth, so it flies deep into the corridor and past obstacles) or the tracking
    cascade alone (which runs into what is on the line, for close-up views). Frames thus cover
    what SAC meets: on and off the line, tilted, near and far from obstacles. Draws from rng
    only as far as it is iterated.
    """
    obs, info = env.reset(seed=int(rng.integers(2**31)))
    use_apf = rng.random() < pre.apf_fraction
    sigma, noise, rho = rng.uniform(*pre.noise_std), np.zeros(3), pre.noise_rho
    for _ in range(pre.max_episode_steps):
        yield obs, info
        noise = rho * noise + np.sqrt(1 - rho**2) * sigma * rng.standard_normal(3)
        base = apf.act(obs, info) if use_apf else tracking_action(obs["state"])
        action = np.clip(base + noise, -1.0, 1.0).astype(np.float32)
        obs, _, terminated, truncated, info = env.step(action)
        if terminated or truncated:
            return


def frame_stream(
    env: gym.Env,
    rng: np.random.Generator,
    pre: PretrainArgs,
    bank: randomization.TextureBank | None = None,
) -> Iterator[dict]:
    """The observations of `perturbed_flight` episodes, one after another, without end; with a
    texture bank each episode is first drawn by `mavca.randomization` (`pre.randomize`). Draws
    from rng only as far as it is iterated."""
    apf = APFCATF()
    while True:
        if bank is not None:
            env.next_episode(randomization.draw_episode(rng, pre.randomize, bank))
        for obs, _ in perturbed_flight(env, rng, pre, apf):
            yield obs


def collect_depth_frames(
    profile: Profile, n_frames: int, seed: int, progress: bool = False
) -> tuple[np.ndarray, np.ndarray]:
    """(images uint8 (N, H, W, 3), depth targets (N, rows, cols)) from random training corridors,
    flown by `perturbed_flight`. With `pretrain.randomize` set, every episode is drawn by
    `mavca.randomization` instead (world, textures, light, background; camera and photometric
    jitter per frame), the target from the depth of the frame's own render."""
    pre = profile.pretrain
    rng = np.random.default_rng(seed)
    h, w = profile.env.image_size
    images = np.empty((n_frames, h, w, 3), np.uint8)
    targets = np.empty((n_frames, *pre.grid), np.float32)
    bar = tqdm(total=n_frames, desc="depth frames", unit="frame", disable=not progress)
    with contextlib.ExitStack() as stack:
        if pre.randomize is None:
            env, bank = gym.make(profile.env.id, **profile.env.gym_kwargs(with_depth=True)), None
        else:
            env = randomization.RandomizedTeleopEnv(pre.randomize, rng, **profile.env.gym_kwargs())
            bank = stack.enter_context(randomization.texture_bank(rng, pre.randomize))
        for i, obs in enumerate(itertools.islice(frame_stream(env, rng, pre, bank), n_frames)):
            images[i] = obs["image"]
            targets[i] = depth_targets(obs["depth"][None], pre.grid, pre.depth_max)[0]
            bar.update(1)
        env.close()
    bar.close()
    return images, targets


def build_encoder(profile: ProfileSource) -> DepthEncoder:
    """A new, untrained `DepthEncoder` of the profile's `pretrain` shape, for its image size."""
    profile = load_profile(profile)
    pre = profile.pretrain
    return DepthEncoder(
        profile.env.image_size,
        grid=pre.grid,
        channels=pre.channels,
        kernels=pre.kernels,
        strides=pre.strides,
        embed_dim=pre.embed_dim,
        head=pre.head,
    )


def fit_depth_encoder(
    images: np.ndarray,
    targets: np.ndarray,
    profile: Profile,
    progress: bool = False,
    extra: tuple[np.ndarray, np.ndarray] | None = None,
    encoder: DepthEncoder | None = None,
    epochs: int | None = None,
) -> tuple[DepthEncoder, dict]:
    """Train a `DepthEncoder` (MSE on the depth grid); the last `val_fraction` of the frames
    (the last corridors flown, never trained on) validate it. Returns (encoder, report).
    `extra` (images, targets) are further training frames, never validated on; `encoder`
    continues an encoder's fit (default: a new one), for `epochs` (default: the profile's)."""
    pre = profile.pretrain
    th.manual_seed(pre.seed)
    n_val = max(1, int(round(pre.val_fraction * len(images))))
    x, y = th.as_tensor(images), th.as_tensor(targets)
    x_tr, y_tr, x_val, y_val = x[:-n_val], y[:-n_val], x[-n_val:], y[-n_val:]
    if extra is not None:
        x_tr = th.cat([x_tr, th.as_tensor(extra[0])])
        y_tr = th.cat([y_tr, th.as_tensor(extra[1])])
    if encoder is None:
        encoder = build_encoder(profile)
    optimizer = th.optim.Adam(encoder.parameters(), lr=pre.learning_rate)
    generator = th.Generator().manual_seed(pre.seed)
    epochs = range(pre.epochs if epochs is None else epochs)
    if progress:
        epochs = tqdm(epochs, desc="fit encoder", unit="epoch")
    history = []
    for _ in epochs:
        encoder.train()
        order = th.randperm(len(x_tr), generator=generator)
        losses = []
        for k in range(0, len(order), pre.batch_size):
            idx = order[k : k + pre.batch_size]
            xb, yb = to_nchw(x_tr[idx], False), y_tr[idx]
            loss = th.nn.functional.mse_loss(encoder(xb), yb)
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
            losses.append(loss.item())
        history.append(
            {"train_mse": float(np.mean(losses)), "val_mse": _depth_mse(encoder, x_val, y_val)}
        )
    val_var = float(((y_val - y_val.mean(0)) ** 2).mean())
    report = {
        "n_frames": len(images),
        "n_val": n_val,
        "train_mse": history[-1]["train_mse"],
        "val_mse": history[-1]["val_mse"],
        "val_r2": 1.0 - history[-1]["val_mse"] / max(val_var, 1e-12),
        "history": history,
    }
    if extra is not None:
        report["n_extra"] = len(extra[0])
    return encoder.eval(), report


def pretrain_encoder(
    profile: ProfileSource,
    out_path: str | Path,
    progress: bool = True,
    init_encoder: str | Path | None = None,
    epochs: int | None = None,
    frames_path: str | Path | None = None,
    mix_frames: str | Path | None = None,
) -> dict:
    """Collect frames, fit a `DepthEncoder`, save it to `out_path` and its report next to it
    (.json: frame counts, seconds, train/val MSE, val R^2 against the val mean, the
    randomization if any). `init_encoder` (an encoder file, or a policy zip for its frozen
    encoder) continues that encoder's fit, for `epochs` (default: the profile's).
    `frames_path` keeps the collected frames (`cached_frames`), so that fits with other
    settings, or a rerun after an interruption, do not collect them again. `mix_frames` (an
    .npz with `images` and `targets`, e.g. another collection's cache) adds its frames to every
    epoch's training frames, never to the validation: a randomized fit that keeps seeing the
    plain corridors."""
    profile = load_profile(profile)
    pre = profile.pretrain
    if pre is None:
        raise ValueError(f"profile {profile.name!r} has no 'pretrain' section")
    t0 = time.time()
    images, targets = cached_frames(profile, frames_path, progress)
    t_data = time.time() - t0
    encoder = None
    if init_encoder is not None:
        encoder = load_encoder(init_encoder)
        encoder.requires_grad_(True)  # a policy's encoder comes frozen
    extra = None
    if mix_frames is not None:
        extra = _mix_frames(mix_frames, images, targets)
    encoder, report = fit_depth_encoder(
        images, targets, profile, progress, extra=extra, encoder=encoder, epochs=epochs
    )
    report.update(data_seconds=round(t_data, 1), seconds=round(time.time() - t0, 1))
    if init_encoder is not None:
        report["init_encoder"] = str(init_encoder)
    if mix_frames is not None:
        report["mix_frames"] = str(mix_frames)
    if pre.randomize is not None:
        report["randomize"] = dataclasses.asdict(pre.randomize)
    out_path = Path(out_path)
    with atomic_path(out_path) as tmp:
        save_depth_encoder(encoder, tmp, grid=list(pre.grid), depth_max=pre.depth_max)
    write_atomic(out_path.with_suffix(".json"), json.dumps(report, indent=1))
    return report


def _mix_frames(
    path: str | Path, images: np.ndarray, targets: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The (images, targets) of an .npz of frames, in the dtypes of the fit's own; ValueError
    unless they are shaped as those."""
    with np.load(path) as z:
        if "images" not in z or "targets" not in z:
            raise ValueError(f"{path} has no 'images' and 'targets' arrays: {sorted(z.files)}")
        extra = (
            z["images"].astype(images.dtype, copy=False),
            z["targets"].astype(targets.dtype, copy=False),
        )
    if extra[0].shape[1:] != images.shape[1:] or extra[1].shape[1:] != targets.shape[1:]:
        raise ValueError(
            f"{path} holds frames {extra[0].shape[1:]} with targets {extra[1].shape[1:]}; "
            f"the fit's are {images.shape[1:]} with {targets.shape[1:]}"
        )
    return extra


# pretrain settings the frames do not depend on: the fit's and the encoder's architecture
FIT_ONLY = ("epochs", "batch_size", "learning_rate", "val_fraction")
ARCHITECTURE_ONLY = ("channels", "kernels", "strides", "embed_dim", "head")


def _collection_key(profile: Profile) -> str:
    """What the frames depend on: the pretrain section less the fit's own settings and the
    encoder's architecture."""
    fields = dataclasses.asdict(profile.pretrain)
    for key in FIT_ONLY + ARCHITECTURE_ONLY:
        fields.pop(key)
    return json.dumps(
        {"image_size": list(profile.env.image_size), **fields}, sort_keys=True, default=list
    )


def _same_collection(stored_key: str, key: str) -> bool:
    """Whether a cache's key names this collection; caches written before the architecture
    left the key still carry it, and it is ignored."""
    stored = json.loads(stored_key)
    for arch in ARCHITECTURE_ONLY:
        stored.pop(arch, None)
    return stored == json.loads(key)


def cached_frames(
    profile: Profile, path: str | Path | None = None, progress: bool = False
) -> tuple[np.ndarray, np.ndarray]:
    """`collect_depth_frames` of the profile's pretrain section, read from `path` (an .npz) when
    it holds the frames of the same collection settings, else collected and written there
    atomically. ValueError if `path` holds another collection's frames."""
    pre = profile.pretrain
    key = _collection_key(profile)
    if path is not None and Path(path).exists():
        with np.load(path) as z:
            if not _same_collection(str(z["key"]), key):
                raise ValueError(f"{path} holds frames of other collection settings: {z['key']}")
            return z["images"], z["targets"]
    images, targets = collect_depth_frames(profile, pre.n_frames, pre.seed, progress)
    if path is not None:
        savez_atomic(path, images=images, targets=targets, key=np.array(key))
    return images, targets


def _depth_mse(encoder: DepthEncoder, x: th.Tensor, y: th.Tensor, batch: int = 512) -> float:
    encoder.eval()
    total = 0.0
    with th.no_grad():
        for k in range(0, len(x), batch):
            pred = encoder(to_nchw(x[k : k + batch], False))
            total += float(((pred - y[k : k + batch]) ** 2).sum())
    return total / y.numel()


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(
        prog="python -m mavca.pretrain",
        description="Collect frames and fit the depth encoder (pretrain section of a profile); "
        "with --randomize, on domain-randomized frames (mavca.randomization).",
    )
    parser.add_argument("--profile", default="cpu", help="profile (default: cpu)")
    parser.add_argument(
        "--randomize", help="YAML file of a pretrain.randomize section (mavca/profiles/...)"
    )
    parser.add_argument("--frames", type=int, help="frames to collect (default: the profile's)")
    parser.add_argument("--epochs", type=int, help="epochs of the fit (default: the profile's)")
    parser.add_argument("--init", help="continue the fit of this encoder (.pt or a policy .zip)")
    parser.add_argument("--out", required=True, help="encoder file to write (.pt)")
    parser.add_argument(
        "--seed", type=int, help="seed of the collection and fit (default: profile's)"
    )
    parser.add_argument("--frames-cache", help="an .npz that keeps the collected frames for reuse")
    parser.add_argument(
        "--mix-frames",
        help="an .npz of further training frames (images, targets; e.g. a plain collection's "
        "--frames-cache) added to every epoch, never validated on",
    )
    parser.add_argument("--torch-threads", type=int, default=1)
    a = parser.parse_args(argv)
    th.set_num_threads(a.torch_threads)
    changes = {}
    if a.randomize is not None:
        changes["randomize"] = dataclasses.asdict(randomization.load_settings(a.randomize))
    given = dict(n_frames=a.frames, seed=a.seed)
    changes.update({key: value for key, value in given.items() if value is not None})
    profile = with_changes(a.profile, pretrain=changes)
    report = pretrain_encoder(
        profile,
        a.out,
        init_encoder=a.init,
        epochs=a.epochs,
        frames_path=a.frames_cache,
        mix_frames=a.mix_frames,
    )
    print(json.dumps({k: v for k, v in report.items() if k not in ("history", "randomize")}))


if __name__ == "__main__":
    main()
