"""Refit a finished warm start's actor on its own transitions, to ask whether the actor is
fitted too little or too much (the encoder and its features stay as they are).

The warm start (`mavca.imitation`) fits one actor through every DAgger round, `bc_epochs` each,
on all rounds' features and expert labels. This either continues that actor's fit for
`--epochs` more at `--lr` (a fresh Adam), or, with `--fresh`, fits a new actor of the same
shape from scratch for `--epochs`. It prints the BC loss before and after each epoch and
writes RUN_DIR/NAME.zip, a pixel policy like the run's `warm_policy.zip`, for
`held_out_check.py`.

    python benchmarks/actor_refit.py RUN_DIR NAME --epochs 15 [--lr 1e-3] [--fresh] [--profile P]

The profile (batch size, log std, camera) is RUN_DIR/profile.yaml, which `mavca.train` writes;
give `--profile` for a folder that `python -m mavca.imitation` alone filled.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import torch as th
from stable_baselines3 import SAC

from mavca.envs import TeleopEnv
from mavca.imitation import Actor, feature_model, fit_actor, load_labels, narrow_policy
from mavca.policy import load_depth_encoder
from mavca.profiles import load_profile
from mavca.train import export_pixel_policy

FIT_SEED, FRESH_SEED = 99, 7  # apart from the warm start's seeds (profile seed + round)


def refit(
    run: Path, name: str, epochs: int, lr: float, fresh: bool, profile: str | None = None
) -> Path:
    """Refit the run's actor (module docstring); returns the pixel policy's path."""
    th.set_num_threads(1)
    prof = load_profile(profile or str(run / "profile.yaml"))
    features, labels = load_labels(run / "transitions.npz")
    if fresh:
        model = feature_model(prof, features.shape[1], FRESH_SEED)
    else:
        model = SAC.load(run / "warm_model.zip", device="cpu")
    actor = Actor(model.policy.actor)
    with th.no_grad():
        before = th.nn.functional.mse_loss(actor(th.as_tensor(features)), th.as_tensor(labels))
    losses = fit_actor(
        actor, features, labels, epochs, prof.warm_start.bc_batch_size, lr, seed=FIT_SEED
    )
    print(f"{run}: BC loss {before.item():.5f} before, by epoch {[round(x, 5) for x in losses]}")
    narrow_policy(model, prof.warm_start.log_std)
    space = TeleopEnv(image_size=tuple(prof.env.image_size)).observation_space
    encoder = load_depth_encoder(run / "encoder.pt")
    out = run / f"{name}.zip"
    export_pixel_policy(model, encoder, space, prof).save(out)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run", type=Path, help="a warm start's output folder")
    parser.add_argument("name", help="the policy is written to RUN/NAME.zip")
    parser.add_argument("--epochs", type=int, required=True)
    parser.add_argument("--lr", type=float, default=1e-3)
    parser.add_argument("--fresh", action="store_true", help="a new actor, not the run's")
    parser.add_argument("--profile", default=None, help="default: RUN/profile.yaml")
    args = parser.parse_args()
    if args.epochs < 1:
        raise ValueError(f"--epochs must be at least 1, got {args.epochs}")
    print(refit(args.run, args.name, args.epochs, args.lr, args.fresh, args.profile))


if __name__ == "__main__":
    main()
