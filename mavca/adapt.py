"""Fit a trained student's actor to its own encoder's output: DAgger with the encoder frozen.

The cpu warm start (`mavca.imitation`) fits the actor to the grid of the encoder it trains.
When that encoder is replaced (the domain-randomized one, `mavca.models.replace_encoder`), the
actor flies on a grid whose errors it never saw: the heads were fitted to another encoder's
mistakes. Here the control is trained on the encoder's own output instead, errors included:

1. the expert (`mavca.expert`, privileged, training only) flies perturbed episodes; every frame
   is encoded by the policy's frozen encoder and labelled with the expert's action;
2. the actor (starting from the policy's) regresses those labels;
3. `rounds` DAgger rounds: the actor flies through the encoder (an episode by the expert with
   probability `warm_start.beta`), the expert labels every state, the data is aggregated and
   the actor refitted.

With `randomize` (a `RandomizeArgs`, e.g. `mavca/profiles/randomize.yaml`) every episode is
drawn as the randomized encoder's training frames were: corridors and open fields with
distractors, random textures, light, background, camera and photometric jitter. The held-out
catalog, materials and the FP, PG, TU and HB scenes are never drawn. The critic is kept as it
was (it is not used to fly). Each round's data and fitted actor are written atomically, so an
interrupted run resumes at the round it stopped in. `--with` adds the rounds of other runs on
the same encoder to every fit (with `--demo-steps 0 --rounds 0`: a fit on them alone).

    python -m mavca.adapt POLICY.zip --out runs/adapt [--randomize mavca/profiles/randomize.yaml]
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch as th

from mavca.atomic import atomic_path, savez_atomic, write_atomic
from mavca.imitation import (
    Actor,
    collect_demonstrations,
    collect_kwargs,
    collect_parallel,
    fit_actor,
)
from mavca.models import save_compressed
from mavca.profiles import Profile, RandomizeArgs, load_profile


def adapt(
    policy_path: str | Path,
    out_dir: str | Path,
    profile: str | Profile = "cpu",
    rounds: int | None = None,
    demo_steps: int | None = None,
    dagger_steps: int | None = None,
    randomize: RandomizeArgs | None = None,
    seed: int = 0,
    extra: Sequence[str | Path] = (),
    log=print,  # noqa: ANN001
) -> dict:
    """The route of the module docstring; writes out_dir/policy.zip (the policy with its actor
    refitted) and adapt.json (every round's numbers). Returns that report. The sizes left None
    are the profile's warm start's (`dagger_rounds`, `demo_steps`, `dagger_steps`). `extra`:
    round files of other runs on the same encoder (checked), aggregated into every fit; with
    them `demo_steps` may be 0 (no demonstrations of this run's own)."""
    from mavca.evaluation import load_policy, weights_fingerprint
    from mavca.policy import policy_encoder, save_depth_encoder
    from mavca.vecenv import encode_batch

    prof = load_profile(profile)
    ws = prof.warm_start
    if ws is None:
        raise ValueError(f"profile {prof.name!r} has no warm_start section (the expert's settings)")
    rounds = ws.dagger_rounds if rounds is None else rounds
    demo_steps = ws.demo_steps if demo_steps is None else demo_steps
    dagger_steps = ws.dagger_steps if dagger_steps is None else dagger_steps
    if rounds < 0 or demo_steps < (0 if extra else 1) or dagger_steps < 1:
        raise ValueError(
            f"rounds must be >= 0 and the step counts >= 1 (demo_steps >= 0 with extra rounds), "
            f"got {rounds}, {demo_steps}, {dagger_steps}"
        )
    th.set_num_threads(prof.torch_threads)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    model = load_policy(str(policy_path))
    encoder = policy_encoder(model)
    encoder_path = out / "encoder.pt"
    save_depth_encoder(encoder, encoder_path)
    fingerprint = weights_fingerprint(encoder)  # rounds of another encoder do not mix
    actor = Actor(model.policy.actor)
    common = dict(collect_kwargs(prof), randomize=randomize)
    report: dict = {
        "policy": str(policy_path),
        "randomize": randomize is not None,
        "demo_steps": demo_steps,
        "dagger_steps": dagger_steps,
        "rounds": [],
    }
    t0 = time.time()
    features, labels = [], []
    for path in extra:
        feature, action, _ = _read_round(path, fingerprint)
        features.append(feature)
        labels.append(action)
    report["extra"] = {str(p): len(a) for p, a in zip(extra, labels, strict=True)}
    for r in range(rounds + 1):
        data_path = out / f"round_{r}.npz"
        row: dict = {"round": r}
        if not data_path.exists():
            if r == 0 and demo_steps == 0:
                flown = {"action": np.zeros((0, 3), np.float32), "stats": np.zeros(2, int)}
                feat = np.zeros((0, features[0].shape[1]), np.float32)
            elif r == 0:
                flown = collect_demonstrations(prof, demo_steps, ws.workers, seed, **common)
                feat = encode_batch(encoder, flown["image"], flown["state"])
            else:
                flown = collect_parallel(
                    dagger_steps,
                    ws.workers,
                    seed + r,
                    actor_path=str(out / f"actor_{r - 1}.pt"),
                    encoder_path=str(encoder_path),
                    beta=ws.beta,
                    **common,
                )
                feat = flown["feature"]
            savez_atomic(
                data_path,
                feature=feat,
                action=flown["action"],
                stats=flown["stats"],
                encoder=np.array(fingerprint),
            )
            del flown
        feature, action, stats = _read_round(data_path, fingerprint)
        features.append(feature)
        labels.append(action)
        row.update(episodes=int(stats[0]), successes=int(stats[1]))
        actor_path = out / f"actor_{r}.pt"
        if actor_path.exists():
            actor.load_state_dict(th.load(actor_path, weights_only=False).state_dict())
        else:
            losses = fit_actor(
                actor,
                np.concatenate(features),
                np.concatenate(labels),
                ws.bc_epochs,
                ws.bc_batch_size,
                ws.bc_learning_rate,
                seed=seed + r,
            )
            row["bc_loss"] = losses[-1]
            with atomic_path(actor_path) as tmp:
                th.save(actor.eval(), tmp)
        row.update(samples=int(sum(len(a) for a in labels)), seconds=time.time() - t0)
        report["rounds"].append(row)
        log(f"[adapt] {row}")
    save_compressed(model, out / "policy.zip")
    report["seconds"] = time.time() - t0
    write_atomic(out / "adapt.json", json.dumps(report, indent=1, default=float))
    return report


def round_policy(policy_path: str | Path, actor_path: str | Path, out_zip: str | Path) -> None:
    """Write the policy of `policy_path` with the actor a run fitted in one round (its
    `actor_K.pt`) in place of its own: what that round would have shipped, to fly it (the
    training curves of `benchmarks/adapt_curves.py`). Written atomically and compressed."""
    from mavca.evaluation import load_policy

    model = load_policy(str(policy_path))
    fitted = th.load(actor_path, weights_only=False)
    Actor(model.policy.actor).load_state_dict(fitted.state_dict())
    save_compressed(model, out_zip)


def _read_round(path: str | Path, fingerprint: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(features, expert labels, [episodes, successes]) of a round file, if its features are
    this encoder's."""
    with np.load(path) as z:
        made_by = str(z["encoder"]) if "encoder" in z.files else None
        if made_by != fingerprint:
            raise ValueError(
                f"{path} was encoded by encoder {made_by}, not this policy's {fingerprint}"
            )
        return z["feature"], z["action"], z["stats"]


def main(argv: list[str] | None = None) -> dict:
    from mavca.randomization import load_settings

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("policy", help="a saved SAC policy (.zip) with a frozen depth encoder")
    parser.add_argument("--out", required=True, help="folder of the rounds and the new policy")
    parser.add_argument("--profile", default="cpu", help="its warm_start: expert, BC, speeds")
    parser.add_argument("--rounds", type=int, default=None, help="default: the profile's")
    parser.add_argument("--demo-steps", type=int, default=None, help="default: the profile's")
    parser.add_argument("--dagger-steps", type=int, default=None, help="default: the profile's")
    parser.add_argument("--randomize", default=None, help="a RandomizeArgs YAML (default: off)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--with", dest="extra", nargs="+", default=[], help="round files of other runs to add"
    )
    args = parser.parse_args(argv)
    randomize = load_settings(args.randomize) if args.randomize else None
    return adapt(
        args.policy,
        args.out,
        args.profile,
        args.rounds,
        args.demo_steps,
        args.dagger_steps,
        randomize,
        args.seed,
        args.extra,
    )


if __name__ == "__main__":
    main()
