"""Action contrast from the expert: its candidates' scores learned on the student's features.

The expert (`mavca.expert`) scores 225 jerk rollouts every step and averages their first moves
into its label (softmin). Behaviour cloning regresses that average. Where the student's frame
does not show what the expert knows, states that need opposite moves look alike, and the
regression averages their labels into a move that may suit none of them. Here the scores
themselves are learned, on the features the student has in the states it visits:

- a ranking head maps features to the advantage of each of the expert's 25 first moves
  (`mavca.expert.FIRST_MOVES`, a 5 x 5 lattice of lateral and vertical jerk),
  A_i = max(-(s_i - min_j s_j) / temperature, -clip), with s_i the best score of the candidates
  that start with move i; Q(f, a) is its bilinear interpolation in a's lateral and vertical
  jerk, so dQ/da is defined everywhere;
- `gradient_cosine` checks that dQ/da at the actor's action points where the expert's label
  lies (the critic SAC trains does not: cosine 0.02-0.05, docs/experiments.md);
- `fit_actor_ranked` refits the actor on L = BC + alpha * mean(-Q(f, pi(f))) over the scored
  states (BC alone elsewhere), starting from the policy's actor; alpha = 0 is the control, BC
  on the same data.

    python -m mavca.ranking collect POLICY --out S.npz --steps N [--randomize YAML] [--seed K]
    python -m mavca.ranking fit POLICY --out DIR --scored S.npz ... [--val V.npz] [--with R.npz
        ...] [--alpha A]
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch as th

from mavca.atomic import atomic_path, savez_atomic, write_atomic
from mavca.expert import EXPERT_LEVELS, FIRST_MOVES
from mavca.imitation import Actor, collect_kwargs, collect_parallel
from mavca.profiles import Profile, RandomizeArgs, load_profile

ADVANTAGE_CLIP = 10.0  # advantages below -this (a rollout into an obstacle) are all "very bad"
HEAD_HIDDEN = (256, 256)  # the ranking head's MLP
HEAD_EPOCHS = 20
LEVEL_STEP = EXPERT_LEVELS[1] - EXPERT_LEVELS[0]  # the lattice's spacing (action units)


def advantages(scores: np.ndarray, temperature: float, clip: float = ADVANTAGE_CLIP) -> np.ndarray:
    """(N, 25) first-move scores -> advantages in [-clip, 0], 0 for each state's best move, in
    units of the softmin temperature that made the expert's labels."""
    if not temperature > 0.0:
        raise ValueError(f"temperature must be > 0, got {temperature}")
    adv = -(scores - scores.min(axis=1, keepdims=True)) / temperature
    return np.maximum(adv, -clip).astype(np.float32)


class RankingHead(th.nn.Module):
    """Features (embedding + state) -> the advantages of the expert's 25 first moves."""

    def __init__(self, n_features: int, hidden: Sequence[int] = HEAD_HIDDEN) -> None:
        super().__init__()
        layers, width = [], n_features
        for h in hidden:
            layers += [th.nn.Linear(width, h), th.nn.ReLU()]
            width = h
        self.net = th.nn.Sequential(*layers, th.nn.Linear(width, len(FIRST_MOVES)))

    def forward(self, features: th.Tensor) -> th.Tensor:
        return self.net(features)


def q_value(lattice: th.Tensor, action_yz: th.Tensor) -> th.Tensor:
    """Bilinear interpolation of (N, 25) lattice values (FIRST_MOVES' order: lateral major)
    at (N, 2) lateral/vertical actions in [-1, 1]: Q(f, a), differentiable in a."""
    n = int(round(np.sqrt(lattice.shape[1])))
    t = (action_yz.clamp(-1.0, 1.0) - EXPERT_LEVELS[0]) / LEVEL_STEP
    i0 = t.detach().floor().clamp(0, n - 2).long()
    frac = t - i0
    grid = lattice.view(-1, n, n)
    rows = th.arange(len(grid))

    def at(di: int, dj: int) -> th.Tensor:
        return grid[rows, i0[:, 0] + di, i0[:, 1] + dj]

    fy, fz = frac[:, 0], frac[:, 1]
    return (
        (1 - fy) * (1 - fz) * at(0, 0)
        + (1 - fy) * fz * at(0, 1)
        + fy * (1 - fz) * at(1, 0)
        + fy * fz * at(1, 1)
    )


def fit_head(
    head: RankingHead,
    features: np.ndarray,
    adv: np.ndarray,
    epochs: int = HEAD_EPOCHS,
    batch_size: int = 256,
    learning_rate: float = 1e-3,
    seed: int = 0,
) -> list[float]:
    """MSE regression of the head on every state's 25 advantages; returns the epoch losses."""
    th.manual_seed(seed)
    x, y = th.as_tensor(features, dtype=th.float32), th.as_tensor(adv, dtype=th.float32)
    opt = th.optim.Adam(head.parameters(), lr=learning_rate)
    gen = th.Generator().manual_seed(seed)
    losses = []
    for _ in range(epochs):
        order, total = th.randperm(len(x), generator=gen), 0.0
        for k in range(0, len(x), batch_size):
            idx = order[k : k + batch_size]
            loss = th.nn.functional.mse_loss(head(x[idx]), y[idx])
            opt.zero_grad()
            loss.backward()
            opt.step()
            total += loss.item() * len(idx)
        losses.append(total / len(x))
    return losses


def gradient_cosine(
    head: RankingHead,
    actor: th.nn.Module,
    features: np.ndarray,
    labels: np.ndarray,
    min_gap: float = 0.05,
) -> dict[str, float]:
    """Cosine between dQ/da at the actor's action and the expert's improvement direction
    (label - action), lateral and vertical parts, over the states where the two differ by more
    than `min_gap`: mean cosine, the share of states where it is positive, and that count."""
    x = th.as_tensor(features, dtype=th.float32)
    with th.no_grad():
        action = actor(x)[:, 1:].detach()
        lattice = head(x).detach()
    a = action.clone().requires_grad_(True)
    (grad,) = th.autograd.grad(q_value(lattice, a).sum(), a)
    toward = th.as_tensor(labels, dtype=th.float32)[:, 1:] - action
    keep = (toward.norm(dim=1) > min_gap) & (grad.norm(dim=1) > 0)
    cos = th.nn.functional.cosine_similarity(grad[keep], toward[keep], dim=1)
    if not len(cos):
        return {"cosine": float("nan"), "positive": float("nan"), "states": 0}
    return {
        "cosine": float(cos.mean()),
        "positive": float((cos > 0).float().mean()),
        "states": int(keep.sum()),
    }


def fit_actor_ranked(
    actor: Actor,
    head: RankingHead,
    features: np.ndarray,
    labels: np.ndarray,
    scored: np.ndarray,
    alpha: float,
    epochs: int,
    batch_size: int,
    learning_rate: float,
    seed: int = 0,
) -> list[float]:
    """Refit the actor on BC (MSE to the labels) + alpha * mean(-Q(f, pi(f))) over the rows
    where `scored` is True (the head is frozen); returns the epoch losses."""
    if not alpha >= 0.0:
        raise ValueError(f"alpha must be >= 0 (0: behaviour cloning alone), got {alpha}")
    th.manual_seed(seed)
    x, y = th.as_tensor(features, dtype=th.float32), th.as_tensor(labels, dtype=th.float32)
    mask = th.as_tensor(scored, dtype=th.bool)
    head.requires_grad_(False)
    opt = th.optim.Adam(actor.parameters(), lr=learning_rate)
    gen = th.Generator().manual_seed(seed)
    losses = []
    for _ in range(epochs):
        order, total = th.randperm(len(x), generator=gen), 0.0
        for k in range(0, len(x), batch_size):
            idx = order[k : k + batch_size]
            pred = actor(x[idx])
            loss = th.nn.functional.mse_loss(pred, y[idx])
            rows = idx[mask[idx]]
            if alpha > 0.0 and len(rows):
                q = q_value(head(x[rows]), actor(x[rows])[:, 1:])
                loss = loss - alpha * q.mean() * len(rows) / len(idx)
            opt.zero_grad()
            loss.backward()
            opt.step()
            total += loss.item() * len(idx)
        losses.append(total / len(x))
    return losses


def collect_scored(
    policy_path: str | Path,
    out_path: str | Path,
    steps: int,
    profile: str | Profile = "cpu",
    randomize: RandomizeArgs | None = None,
    seed: int = 0,
) -> dict:
    """Fly `steps` DAgger steps with the policy's actor on its own encoder (an episode by the
    expert with the warm start's beta), keeping features, the expert's labels and its
    first-move scores; written atomically to out_path (an .npz, with the encoder's
    fingerprint). Returns [episodes, successes] and the seconds taken."""
    from mavca.evaluation import load_policy, weights_fingerprint
    from mavca.policy import policy_encoder, save_depth_encoder

    prof = load_profile(profile)
    ws = prof.warm_start
    if ws is None:
        raise ValueError(f"profile {prof.name!r} has no warm_start section (the expert's settings)")
    if steps < 1:
        raise ValueError(f"steps must be >= 1, got {steps}")
    th.set_num_threads(prof.torch_threads)
    model = load_policy(str(policy_path))
    encoder = policy_encoder(model)
    t0 = time.time()
    with tempfile.TemporaryDirectory() as tmp:
        actor_path, encoder_path = Path(tmp) / "actor.pt", Path(tmp) / "encoder.pt"
        th.save(Actor(model.policy.actor).eval(), actor_path)
        save_depth_encoder(encoder, encoder_path)
        flown = collect_parallel(
            steps,
            ws.workers,
            seed,
            actor_path=str(actor_path),
            encoder_path=str(encoder_path),
            beta=ws.beta,
            scores=True,
            randomize=randomize,
            **collect_kwargs(prof),
        )
    savez_atomic(
        out_path,
        feature=flown["feature"],
        action=flown["action"],
        scores=flown["scores"],
        stats=flown["stats"],
        encoder=np.array(weights_fingerprint(encoder)),
    )
    return {"stats": flown["stats"].tolist(), "seconds": time.time() - t0}


def read_scored(
    path: str | Path, fingerprint: str
) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """(features, labels, first-move scores or None) of a scored file or an adapt round file,
    if its features are this encoder's."""
    with np.load(path) as z:
        made_by = str(z["encoder"]) if "encoder" in z.files else None
        if made_by != fingerprint:
            raise ValueError(f"{path} was encoded by encoder {made_by}, not this one {fingerprint}")
        return z["feature"], z["action"], (z["scores"] if "scores" in z.files else None)


def fit(
    policy_path: str | Path,
    out_dir: str | Path,
    scored: Sequence[str | Path],
    val: str | Path | None = None,
    extra: Sequence[str | Path] = (),
    alpha: float = 0.1,
    profile: str | Profile = "cpu",
    seed: int = 0,
    log=print,  # noqa: ANN001
) -> dict:
    """Fit the ranking head on the scored files, then the policy's actor on them and the
    `extra` round files (BC only there); writes out_dir/{head.pt, policy.zip, ranking.json}.
    `val`: a scored file of other episodes, for the head's held-out loss and the cosine of its
    action gradient (before and after the actor's refit)."""
    from mavca.evaluation import load_policy, weights_fingerprint
    from mavca.models import save_compressed
    from mavca.policy import policy_encoder

    prof = load_profile(profile)
    ws = prof.warm_start
    if ws is None:
        raise ValueError(f"profile {prof.name!r} has no warm_start section (the expert's settings)")
    th.set_num_threads(prof.torch_threads)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    model = load_policy(str(policy_path))
    fingerprint = weights_fingerprint(policy_encoder(model))
    actor = Actor(model.policy.actor)
    parts = [read_scored(p, fingerprint) for p in scored]
    if any(s is None for *_, s in parts):
        raise ValueError("every --scored file must hold first-move scores (ranking collect)")
    feat = np.concatenate([f for f, _, _ in parts])
    adv = advantages(np.concatenate([s for *_, s in parts]), ws.expert_temperature)
    report: dict = {"policy": str(policy_path), "alpha": alpha, "scored": len(feat)}
    t0 = time.time()
    head = RankingHead(feat.shape[1])
    head_path = out / "head.pt"
    if head_path.exists():
        head.load_state_dict(th.load(head_path, weights_only=True))
    else:
        report["head_loss"] = fit_head(head, feat, adv, seed=seed)[-1]
        with atomic_path(head_path) as tmp:
            th.save(head.state_dict(), tmp)
    head.eval()
    if val is not None:
        v_feat, v_label, v_scores = read_scored(val, fingerprint)
        v_adv = th.as_tensor(advantages(v_scores, ws.expert_temperature))
        with th.no_grad():
            report["val_head_loss"] = float(
                th.nn.functional.mse_loss(head(th.as_tensor(v_feat)), v_adv)
            )
        report["cosine_before"] = gradient_cosine(head, actor, v_feat, v_label)
    rows = [(feat, np.concatenate([a for _, a, _ in parts]))]
    rows += [read_scored(p, fingerprint)[:2] for p in extra]
    features = np.concatenate([f for f, _ in rows])
    labels = np.concatenate([a for _, a in rows])
    mask = np.zeros(len(features), dtype=bool)
    mask[: len(feat)] = True
    losses = fit_actor_ranked(
        actor,
        head,
        features,
        labels,
        mask,
        alpha,
        ws.bc_epochs,
        ws.bc_batch_size,
        ws.bc_learning_rate,
        seed=seed,
    )
    report.update(actor_loss=losses[-1], samples=len(features), seconds=time.time() - t0)
    if val is not None:
        report["cosine_after"] = gradient_cosine(head, actor, v_feat, v_label)
        with th.no_grad():
            gap = actor(th.as_tensor(v_feat)) - th.as_tensor(v_label)
        report["val_bc_mse"] = float((gap**2).mean())
    save_compressed(model, out / "policy.zip")
    write_atomic(out / "ranking.json", json.dumps(report, indent=1, default=float))
    log(f"[ranking] {report}")
    return report


def main(argv: list[str] | None = None) -> dict:
    from mavca.randomization import load_settings

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    c = sub.add_parser("collect", help="DAgger steps with the expert's first-move scores")
    c.add_argument("policy")
    c.add_argument("--out", required=True, help="the .npz to write")
    c.add_argument("--steps", type=int, required=True)
    c.add_argument("--randomize", default=None, help="a RandomizeArgs YAML (default: off)")
    f = sub.add_parser("fit", help="the ranking head, then the actor")
    f.add_argument("policy")
    f.add_argument("--out", required=True, help="folder of head.pt, policy.zip, ranking.json")
    f.add_argument("--scored", nargs="+", required=True, help="files of `collect`")
    f.add_argument("--val", default=None, help="a `collect` file of other episodes")
    f.add_argument("--with", dest="extra", nargs="+", default=[], help="adapt round files (BC)")
    f.add_argument("--alpha", type=float, default=0.1, help="weight of -Q (0: BC alone)")
    for p in (c, f):
        p.add_argument("--profile", default="cpu")
        p.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    if args.command == "collect":
        randomize = load_settings(args.randomize) if args.randomize else None
        report = collect_scored(
            args.policy, args.out, args.steps, args.profile, randomize, args.seed
        )
        print(f"[ranking] collected {report}")
        return report
    return fit(
        args.policy,
        args.out,
        args.scored,
        args.val,
        args.extra,
        args.alpha,
        args.profile,
        args.seed,
    )


if __name__ == "__main__":
    main()
