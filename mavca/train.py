"""Train the SAC controller (Sec. III-C, III-D, IV-A.3) from one profile file.

    python -m mavca.train --profile cpu --out runs/cpu [--resume] [--seed 0] [--total-steps N]

A profile (`mavca.profiles`: mavca/profiles/{smoke,cpu,paper}.yaml) holds every hyperparameter.
Two ways to train, chosen by `policy.extractor`:

- "resnet34" / "compact": SAC on pixels, the image encoder shared by actor and critic (Fig. 2)
  and trained by the critic's loss (`mavca.policy.SharedEncoderSACPolicy`).
- "pretrained": an encoder is first trained by supervision to predict a coarse depth grid from
  the RGB frame (`mavca.pretrain`), then frozen. Since it never changes, SAC trains on its
  features (computed once per env step, `mavca.vecenv.EncodeObservations`) and the gradient
  steps only touch
  small MLPs. At the end the encoder and the heads are assembled into an ordinary SB3 model that
  takes the RGB frame and the 12-d state (`mavca.sac.export_pixel_policy`).

Outputs in `out_dir`: policy.zip (the deployable final policy), best_policy.zip (best held-out
evaluation), eval.csv, encoder.pt (+ encoder.json), checkpoints/ (model + replay buffer, written
atomically; `resume=True` continues from the latest), logs/ (CSV + TensorBoard), profile.yaml.
Before the replay buffer is allocated, `mavca.memory` checks that it fits.

The pieces live in the modules of their jobs: `mavca.sac` (the models), `mavca.bc_sac` (the
BC-regularised fine-tuning), `mavca.heldout` (the held-out evaluation), `mavca.checkpoints`
(checkpoints, and whether a run may resume with a profile), `mavca.imitation` (the warm start).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch as th
import yaml
from gymnasium import spaces
from stable_baselines3 import SAC
from stable_baselines3.common.callbacks import BaseCallback, CallbackList
from stable_baselines3.common.logger import configure
from tqdm.auto import tqdm

from mavca import cli
from mavca.atomic import write_atomic
from mavca.bc_sac import BCRegularizedSAC, critic_step, fit_critic
from mavca.checkpoints import (
    ADDED_KEYS,
    RESUMABLE_KEYS,
    AtomicCheckpoint,
    check_same_profile,
    latest_checkpoint,
    load_checkpoint,
    profile_differences,
    save_atomic,
    save_checkpoint,
)
from mavca.heldout import (
    EVAL_COLUMNS,
    Controller,
    HeldOutEval,
    eval_rank,
    read_eval_csv,
    run_episode,
)
from mavca.imitation import fill_replay_buffer, load_labels, warm_start
from mavca.memory import check_replay_buffer_fits, replay_buffer_bytes
from mavca.policy import load_depth_encoder
from mavca.pretrain import pretrain_encoder
from mavca.profiles import PROFILE_NAMES, Profile, ProfileSource, load_profile, with_changes
from mavca.sac import (
    SpacesEnv,
    export_pixel_policy,
    new_model,
    pixel_policy,
    sac_kwargs,
)
from mavca.vecenv import EncodeObservations, make_vec_env

# The names below moved to the modules of their jobs; kept importable from mavca.train.
__all__ = [
    "ADDED_KEYS",
    "EVAL_COLUMNS",
    "RESUMABLE_KEYS",
    "AtomicCheckpoint",
    "BCRegularizedSAC",
    "Controller",
    "HeldOutEval",
    "SpacesEnv",
    "check_same_profile",
    "critic_step",
    "eval_rank",
    "export_pixel_policy",
    "fit_critic",
    "latest_checkpoint",
    "main",
    "pixel_policy",
    "profile_differences",
    "read_eval_csv",
    "run_episode",
    "sac_kwargs",
    "save_checkpoint",
    "train",
]


def check_seed(seed: Any) -> int:
    """A seed is an integer >= 0 (numpy and torch refuse negative ones later, less clearly)."""
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise ValueError(f"seed must be an integer >= 0, got {seed!r}")
    return int(seed)


class TqdmProgress(BaseCallback):
    """A tqdm bar over the profile's total steps (SB3's own bar needs `rich`)."""

    def __init__(self, total: int) -> None:
        super().__init__()
        self.total, self.bar = total, None

    def _on_training_start(self) -> None:
        self.bar = tqdm(
            total=self.total, initial=self.num_timesteps, unit="step", desc="SAC", smoothing=0.05
        )

    def _on_step(self) -> bool:
        self.bar.update(self.num_timesteps - self.bar.n)
        return True

    def _on_training_end(self) -> None:
        self.bar.close()


# --- Training ----------------------------------------------------------------------------


def train(
    profile: ProfileSource,
    out_dir: str | Path,
    resume: bool = False,
    seed: int | None = None,
    total_steps: int | None = None,
    progress_bar: bool = True,
) -> Path:
    """Train SAC as the profile says; return the path of the deployable policy (policy.zip).

    resume=True continues from out_dir/checkpoints (model, replay buffer and step count) up to
    the profile's total_steps, and an unfinished warm start after its last finished stage
    (`mavca.imitation.WarmState`); without a checkpoint it starts afresh. `seed` and
    `total_steps` override the profile's values.
    """
    profile = load_profile(profile)
    if seed is not None:
        profile = with_changes(profile, seed=check_seed(seed))
    check_seed(profile.seed)
    if total_steps is not None:
        profile = with_changes(profile, total_steps=int(total_steps))
    out_dir = Path(out_dir)
    ckpt_dir = out_dir / "checkpoints"
    latest = latest_checkpoint(ckpt_dir) if resume else None
    if not resume and latest_checkpoint(ckpt_dir) is not None:
        raise ValueError(
            f"{out_dir} already holds a training run; pass resume=True or use another out_dir"
        )
    if latest is not None and (out_dir / "profile.yaml").is_file():
        check_same_profile(out_dir / "profile.yaml", profile)
    t_start = time.time()
    out_dir.mkdir(parents=True, exist_ok=True)
    write_atomic(out_dir / "profile.yaml", yaml.safe_dump(profile.to_dict(), sort_keys=False))
    th.set_num_threads(profile.torch_threads)

    venv = make_vec_env(profile)
    image_space = venv.observation_space
    pretrained = profile.pretrained
    if latest is None:  # before anything big is allocated or computed
        space = image_space
        if pretrained:
            dim = profile.pretrain.embed_dim + image_space["state"].shape[0]
            space = spaces.Box(-np.inf, np.inf, (dim,), np.float32)
        s = profile.sac
        needed = replay_buffer_bytes(space, venv.action_space, s.buffer_size)
        check_replay_buffer_fits(needed, profile.memory_fraction)

    encoder = None
    warm = profile.warm_start is not None
    if pretrained:
        encoder_path = out_dir / "encoder.pt"
        if warm and not (out_dir / "warm_start.json").is_file():
            warm_start(profile, out_dir, resume=resume)  # writes encoder.pt too
        elif not encoder_path.is_file():
            pretrain_encoder(profile, encoder_path, progress=progress_bar)
        encoder = load_depth_encoder(encoder_path)
        venv = EncodeObservations(venv, encoder)
    if latest is not None:
        model = load_checkpoint(ckpt_dir, latest, venv, profile)
    else:
        model = new_model(profile, venv)
    first_step = model.num_timesteps
    model.set_logger(
        configure(str(out_dir / "logs" / f"from_{model.num_timesteps}"), ["csv", "tensorboard"])
    )
    if warm and latest is None:
        _apply_warm_start(model, out_dir, profile)
    if isinstance(model, BCRegularizedSAC):  # model_class: only for a warm start's bc_weight > 0
        model.set_demonstrations(
            *load_labels(out_dir / "transitions.npz"), profile.warm_start.bc_weight
        )

    callbacks = [
        AtomicCheckpoint(ckpt_dir, profile.checkpoint_freq),
        HeldOutEval(profile, out_dir, encoder, at_start=warm and latest is None),
    ]
    if progress_bar:
        callbacks.append(TqdmProgress(profile.total_steps))
    remaining = profile.total_steps - model.num_timesteps
    if remaining > 0:
        model.learn(
            remaining, callback=CallbackList(callbacks), reset_num_timesteps=False, log_interval=1
        )
        save_checkpoint(model, ckpt_dir)
    venv.close()

    best = ckpt_dir / "best_model.zip"
    finals = [(model, out_dir / "policy.zip")]
    if best.is_file():
        finals.append((SAC.load(best, device="cpu"), out_dir / "best_policy.zip"))
    for trained, path in finals:
        deployable = trained
        if encoder is not None:
            deployable = export_pixel_policy(trained, encoder, image_space, profile)
        save_atomic(deployable, path)
    _write_train_info(out_dir, profile, first_step, model.num_timesteps, time.time() - t_start)
    return out_dir / "policy.zip"


def _apply_warm_start(model: SAC, out_dir: Path, profile: Profile) -> None:
    """Start SAC from the warm start (mavca.imitation): its actor, its transitions in the
    replay buffer, and a critic fitted to them (actor frozen) so that the first actor updates
    follow a critic that has seen data."""
    warm = SAC.load(out_dir / "warm_model.zip", device="cpu")
    for name in ("latent_pi", "mu", "log_std"):
        getattr(model.policy.actor, name).load_state_dict(
            getattr(warm.policy.actor, name).state_dict()
        )
    n = fill_replay_buffer(model.replay_buffer, out_dir / "transitions.npz")
    print(f"[train] warm start: actor loaded, {n} transitions in the replay buffer", flush=True)
    fit_critic(model, profile.warm_start.critic_warmup_steps)


def _write_train_info(
    out_dir: Path, profile: Profile, first: int, last: int, seconds: float
) -> None:
    """train_info.json: seed, steps, wall time summed over resumed segments, best evaluation,
    the encoder's pre-training report."""
    path = out_dir / "train_info.json"
    segments = json.loads(path.read_text())["segments"] if path.is_file() else []
    segments.append({"from_step": first, "to_step": last, "seconds": round(seconds, 1)})
    rows = read_eval_csv(out_dir / "eval.csv")
    best = max(reversed(rows), key=eval_rank, default=None)  # the kept one
    encoder_report = out_dir / "encoder.json"
    info = {
        "seed": profile.seed,
        "total_steps": profile.total_steps,
        "num_timesteps": last,
        "wall_seconds": round(sum(s["seconds"] for s in segments), 1),
        "segments": segments,
        "torch_threads": profile.torch_threads,
        "n_envs": profile.env.n_envs,
        "best_eval": best,
    }
    if encoder_report.is_file():
        report = json.loads(encoder_report.read_text())
        info["encoder"] = {k: v for k, v in report.items() if k != "history"}
    warm_report = out_dir / "warm_start.json"
    if warm_report.is_file():  # its seconds are part of the run's first segment
        info["warm_start"] = json.loads(warm_report.read_text())
    write_atomic(path, json.dumps(info, indent=1))


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(
        prog="mavca.train", description="Train the SAC controller from a profile."
    )
    parser.add_argument(
        "--profile", default="cpu", help=f"one of {', '.join(PROFILE_NAMES)} or a .yaml path"
    )
    parser.add_argument(
        "--out", required=True, help="output folder (checkpoints, logs, policy.zip)"
    )
    parser.add_argument(
        "--resume", action="store_true", help="continue from the latest checkpoint in --out"
    )
    parser.add_argument(
        "--seed", type=_at_least(0), default=None, help="override the profile's seed (>= 0)"
    )
    parser.add_argument(
        "--total-steps",
        type=_at_least(1),
        default=None,
        help="override the profile's total_steps (>= 1)",
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    cli.add_debug_flag(parser)
    args = parser.parse_args(argv)
    try:
        load_profile(args.profile)
    except ValueError as err:
        parser.error(str(err))
    path = train(
        args.profile, args.out, args.resume, args.seed, args.total_steps, not args.no_progress
    )
    print(f"policy saved to {path}")


def _at_least(low: int):
    """An argparse type: an integer >= low."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            value = None
        if value is None or value < low:
            raise argparse.ArgumentTypeError(f"must be an integer >= {low}, got {text!r}")
        return value

    return parse


if __name__ == "__main__":
    sys.exit(cli.run(main, sys.argv[1:], "mavca.train"))
