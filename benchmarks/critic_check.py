"""Is a fine-tuning critic worth following? How its action gradient relates to the expert.

SAC moves the actor's mean along the critic's action gradient, dQ/da at the actor's action.
Where the actor and the expert disagree, a critic worth following points from the actor's action
towards the expert's label, at least more often than not. On `--n` states of the run's warm-start
transitions (seeded draw; states where the two actions differ by more than `--min-gap`) this
prints: the share of states where min(Q1, Q2) ranks the expert's label above the actor's action,
and the cosine between dQ/da at the actor's action and (label - action): mean and share > 0.

    python benchmarks/critic_check.py RUN_DIR [--model checkpoints/best_model.zip] [--n 20000]
        [--fit STEPS --every K]

With `--fit`, the critic's fit on the warm start's transitions goes on for STEPS more
critic-only steps (`mavca.train.fit_critic`, the actor frozen, as the warm-up before SAC), and
the numbers are printed every K steps: does a longer warm-up make the critic worth following?

MODEL is a feature-space SAC model of the run (`mavca.train` saves checkpoints/best_model.zip,
which is the warm start with its warmed-up critic where step 0 was the best held-out
evaluation, and checkpoints/model_<step>.zip). A model with a privileged critic
(`warm_start.privileged_critic`) is given each state's true depth grid from transitions.npz.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch as th
from stable_baselines3 import SAC


def critic_agreement(model: SAC, obs: np.ndarray, labels: np.ndarray, min_gap: float) -> dict:
    """The numbers of the module docstring for these states and the expert's labels."""
    x = th.as_tensor(obs, dtype=th.float32)
    y = th.as_tensor(labels, dtype=th.float32)
    with th.no_grad():
        action = model.policy.actor(x, deterministic=True)
    keep = (y - action).norm(dim=1) > min_gap
    x, y, action = x[keep], y[keep], action[keep].clone().requires_grad_(True)
    gap = (y - action.detach()).norm(dim=1)
    q = th.min(th.cat(model.policy.critic(x, action), dim=1), dim=1)[0]
    (grad,) = th.autograd.grad(q.sum(), action)
    with th.no_grad():
        q_label = th.min(th.cat(model.policy.critic(x, y), dim=1), dim=1)[0]
        cos = th.nn.functional.cosine_similarity(grad, y - action, dim=1)
    return {
        "states": int(keep.sum()),
        "of": len(obs),
        "label_ranked_higher": float((q_label > q).float().mean()),
        "cos_mean": float(cos.mean()),
        "cos_positive": float((cos > 0).float().mean()),
        "mean_gap": float(gap.mean()),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run", type=Path)
    parser.add_argument("--model", default="checkpoints/best_model.zip")
    parser.add_argument("--n", type=int, default=20000)
    parser.add_argument("--min-gap", type=float, default=0.1)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--fit", type=int, default=0)
    parser.add_argument("--every", type=int, default=10000)
    args = parser.parse_args()
    th.set_num_threads(1)
    model = SAC.load(args.run / args.model, device="cpu")
    with np.load(args.run / "transitions.npz") as z:
        idx = np.random.default_rng(args.seed).choice(len(z["obs"]), args.n, replace=False)
        obs, labels = z["obs"][idx], z["label"][idx]
        privileged = model.observation_space.shape[0] > obs.shape[1]
        if privileged:
            obs = np.concatenate([obs, z["grid"][idx]], axis=1)
    row = critic_agreement(model, obs, labels, args.min_gap)
    print(f"{args.run / args.model} (step {model.num_timesteps}): {row}", flush=True)
    if args.fit > 0:
        fit_more(model, args.run / "transitions.npz", privileged, obs, labels, args)


def fit_more(
    model: SAC,
    transitions: Path,
    privileged: bool,
    obs: np.ndarray,
    labels: np.ndarray,
    args: argparse.Namespace,
) -> None:
    """Continue the critic-only fit on every warm-start transition, checking as it goes."""
    from mavca.imitation import transitions_buffer
    from mavca.train import fit_critic

    space, actions = model.observation_space, model.action_space
    model.replay_buffer = transitions_buffer(transitions, space, actions, true_grid=privileged)
    done = 0
    while done < args.fit:
        losses = fit_critic(model, min(args.every, args.fit - done))
        done += len(losses)
        row = critic_agreement(model, obs, labels, args.min_gap)
        print(f"  +{done} critic steps (TD loss {np.mean(losses[-1000:]):.2f}): {row}", flush=True)


if __name__ == "__main__":
    main()
