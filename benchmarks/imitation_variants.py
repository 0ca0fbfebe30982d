"""Variants of the cpu warm start, run from a finished one so that each costs minutes, not the
half hour of a full warm start. Every variant writes a pixel policy (POLICY.zip) to compare
with `held_out_check.py`; none touches TL/TU/FP/PG or the probes.

    more-dagger   further DAgger rounds from the warm start's actor, on its aggregated data
                  (every visited state labelled by the expert, the actor refitted each round)
    expert        a new warm start (demonstrations, behaviour cloning, DAgger) with another
                  expert temperature, candidate family or planning reach, on the run's fitted
                  encoder (its frames are not refitted)
    refit         the actor refitted from a fresh initialisation on the run's labelled states,
                  with another regression loss (mse | l1 | huber) or number of epochs

    python benchmarks/imitation_variants.py more-dagger RUN OUT.zip --rounds 5 --beta 0
    python benchmarks/imitation_variants.py expert RUN OUT.zip --temperature 12
    python benchmarks/imitation_variants.py expert RUN OUT.zip --temperature 6 --rollouts brake
    python benchmarks/imitation_variants.py expert RUN OUT.zip --temperature 6 --reach 20
    python benchmarks/imitation_variants.py expert RUN OUT.zip --temperature 6 --epochs 50
    python benchmarks/imitation_variants.py refit RUN OUT.zip --loss l1
    python benchmarks/imitation_variants.py refit RUN OUT.zip --loss mse --epochs 50

RUN is a training directory of the cpu profile (`python -m mavca.train --profile cpu --seed 2
--out runs/cpu/seed_2`), holding encoder.pt, warm_model.zip and transitions.npz.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch as th
from stable_baselines3 import SAC

from mavca.envs import TeleopEnv
from mavca.expert import EXPERT_ROLLOUTS
from mavca.imitation import (
    Actor,
    collect_demonstrations,
    collect_kwargs,
    collect_parallel,
    feature_model,
    fit_actor,
    narrow_policy,
)
from mavca.policy import load_depth_encoder
from mavca.profiles import load_profile, with_changes
from mavca.train import export_pixel_policy
from mavca.vecenv import encode_batch

LOSSES = {
    "mse": th.nn.functional.mse_loss,
    "l1": th.nn.functional.l1_loss,
    "huber": lambda a, b: th.nn.functional.smooth_l1_loss(a, b, beta=0.1),
}


def export(model: SAC, run: Path, prof, out: Path) -> None:  # noqa: ANN001
    """The fitted feature model as a pixel policy on the run's encoder, its std as the warm
    start leaves it."""
    narrow_policy(model, prof.warm_start.log_std)
    obs_space = TeleopEnv(image_size=tuple(prof.env.image_size)).observation_space
    encoder = load_depth_encoder(run / "encoder.pt")
    export_pixel_policy(model, encoder, obs_space, prof).save(out)


def dagger_rounds(  # noqa: PLR0913
    model: SAC,
    run: Path,
    prof,  # noqa: ANN001
    feats: list,
    acts: list,
    rounds: int,
    beta: float,
    seeds: tuple[int, int],
    workers: int,
    out: Path,
) -> None:
    """`rounds` DAgger rounds (warm_start's dagger_steps each) from the model's actor, labelled
    by the profile's expert; feats and acts grow in place. Round r flies with seed
    seeds[0] + r and fits with seed seeds[1] + r."""
    ws, common = prof.warm_start, collect_kwargs(prof)
    actor, t0 = Actor(model.policy.actor), time.time()
    for r in range(rounds):
        actor_path = out.with_suffix(".actor.pt")
        th.save(actor.eval(), actor_path)
        fresh = collect_parallel(
            ws.dagger_steps,
            workers,
            seeds[0] + r,
            actor_path=str(actor_path),
            encoder_path=str(run / "encoder.pt"),
            beta=beta,
            **common,
        )
        feats.append(fresh["feature"])
        acts.append(fresh["action"])
        losses = fit_actor(
            actor,
            np.concatenate(feats),
            np.concatenate(acts),
            ws.bc_epochs,
            ws.bc_batch_size,
            ws.bc_learning_rate,
            seed=seeds[1] + r,
        )
        row = {
            "round": r,
            "episodes": int(fresh["stats"][0]),
            "successes": int(fresh["stats"][1]),
            "bc_loss": losses[-1],
            "samples": int(sum(map(len, acts))),
            "seconds": round(time.time() - t0),
        }
        print(json.dumps(row), flush=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("variant", choices=["more-dagger", "expert", "refit"])
    parser.add_argument("run", type=Path)
    parser.add_argument("out", type=Path)
    parser.add_argument("--rounds", type=int, default=5, help="more-dagger: DAgger rounds")
    parser.add_argument("--beta", type=float, default=0.0, help="more-dagger: expert share")
    parser.add_argument("--temperature", type=float, default=12.0, help="expert: softmin T")
    parser.add_argument(
        "--rollouts", choices=EXPERT_ROLLOUTS, default="switch", help="expert: candidates"
    )
    parser.add_argument(
        "--reach", type=float, default=None, help="expert: plan only this far ahead [m]"
    )
    parser.add_argument("--loss", choices=sorted(LOSSES), default="l1", help="refit: loss")
    parser.add_argument(
        "--epochs", type=int, default=None, help="refit, expert: BC epochs per fit (profile's)"
    )
    parser.add_argument("--seed", type=int, default=2)
    parser.add_argument("--workers", type=int, default=2, help="processes that fly episodes")
    args = parser.parse_args()
    th.set_num_threads(1)
    prof = load_profile("cpu")
    if args.variant == "expert":
        changes = {
            "expert_temperature": args.temperature,
            "expert_rollouts": args.rollouts,
            "expert_reach": args.reach,
        }
        if args.epochs:
            changes["bc_epochs"] = args.epochs
        prof = with_changes(prof, warm_start=changes)
    ws = prof.warm_start
    with np.load(args.run / "transitions.npz") as z:
        feats, acts = [z["obs"]], [z["label"]]

    if args.variant == "more-dagger":
        model = SAC.load(args.run / "warm_model.zip", device="cpu")
        dagger = (args.rounds, args.beta, (args.seed + 100, args.seed + 50))
    elif args.variant == "expert":
        encoder = load_depth_encoder(args.run / "encoder.pt")
        demos = collect_demonstrations(prof, ws.demo_steps, args.workers, args.seed)
        print(f"demos: {demos['stats'][0]} episodes, {demos['stats'][1]} successes", flush=True)
        feats = [encode_batch(encoder, demos["image"], demos["state"])]
        acts = [demos["action"]]
        del demos
        model = feature_model(prof, feats[0].shape[1], args.seed)
        fit_actor(
            Actor(model.policy.actor),
            feats[0],
            acts[0],
            ws.bc_epochs,
            ws.bc_batch_size,
            ws.bc_learning_rate,
            seed=args.seed,
        )
        dagger = (ws.dagger_rounds, ws.beta, (args.seed + 1, args.seed + 1))
    else:
        model = feature_model(prof, feats[0].shape[1], args.seed)
        actor = Actor(model.policy.actor)
        losses = fit_actor(
            actor,
            feats[0],
            acts[0],
            args.epochs or ws.bc_epochs,
            ws.bc_batch_size,
            ws.bc_learning_rate,
            seed=0,
            loss_fn=LOSSES[args.loss],
        )
        for epoch, loss in enumerate(losses):
            print(f"epoch {epoch}: {args.loss} {loss:.4f}", flush=True)
        with th.no_grad():
            x, y = th.as_tensor(feats[0]), th.as_tensor(acts[0])
            print(f"MSE on the labels {th.nn.functional.mse_loss(actor(x), y).item():.4f}")
        dagger = None
    if dagger is not None:
        rounds, beta, seeds = dagger
        dagger_rounds(
            model,
            args.run,
            prof,
            feats,
            acts,
            rounds,
            beta,
            seeds,
            args.workers,
            args.out,
        )
    export(model, args.run, prof, args.out)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
