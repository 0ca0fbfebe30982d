"""Warm-start the cpu policy from the privileged expert: demonstrations, then DAgger.

On two CPU cores SAC from scratch learns to hold a free lane, not to look (the corridors now
have none, and it then collides). The route measured here instead:

1. *Demonstrations*: the expert (`mavca.expert`, which plans on the ground-truth world) flies
   training corridors, its actions perturbed by AR(1) noise so that recoveries are seen too.
   Every frame is kept with its coarse depth target.
2. *Encoder*: the frozen depth encoder of the cpu profile is fitted on those frames (RGB -> the
   per-cell proximity grid; `mavca.pretrain.fit_depth_encoder`).
3. *Behaviour cloning*: SAC's actor (the 256-128-64 MLP of Fig. 2 on embedding + 12-d state)
   regresses the expert's action (MSE on the squashed mean).
4. *DAgger*: the actor flies (with probability `beta` an episode is flown by the expert), the
   expert labels every visited state, the data is aggregated and the actor refitted.
5. *Encoder refit* (optional, `refit_epochs`): the encoder's fit continues on the
   demonstrations and every DAgger frame (labelled by the true depth), so that it sees the
   actor's own views, then the actor is fitted once more on the new features. With
   `refit_round_epochs` the fit also continues between DAgger rounds, on the frames flown so
   far, so that the next round is flown with an encoder that has seen the actor's views.

The policy deployed sees RGB + state only; the expert is used in training only. The result is
exported as the usual pixel SAC model (encoder inside), so evaluation is unchanged.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import torch as th
import yaml
from gymnasium import spaces

from mavca import stopping
from mavca.atomic import atomic_path, write_atomic
from mavca.envs import TeleopEnv
from mavca.expert import Expert
from mavca.pretrain import fit_depth_encoder
from mavca.profiles import Profile, RandomizeArgs, load_profile
from mavca.randomization import RandomizedTeleopEnv, TextureBank, draw_episode, texture_bank

if TYPE_CHECKING:
    from mavca.policy import DepthEncoder


def collect(
    seed: int,
    n_steps: int,
    image_size: tuple[int, int],
    grid: tuple[int, int],
    depth_max: float,
    speeds: tuple[float, float],
    noise_std: tuple[float, float] = (0.0, 0.0),
    noise_rho: float = 0.0,
    actor_path: str | None = None,
    encoder_path: str | None = None,
    beta: float = 1.0,
    expert: dict | None = None,
    keep_frames: bool = False,
    randomize: RandomizeArgs | None = None,
) -> dict[str, np.ndarray]:
    """Fly training corridors for n_steps, labelling every step with the expert's action.

    Without an actor: the expert flies (noisy), and frames + depth targets are kept. With one:
    each episode is flown by the expert with probability beta, else by the actor on the
    encoder's features (then features are kept, and with `keep_frames` the frames and depth
    targets too, for refitting the encoder). v_d ~ U(speeds) per episode. Every step
    is also kept as a transition (executed action, eq. 8 reward, next observation) for SAC;
    a step's next frame is the next step's frame, so only those after an episode's last step
    (and after the collection's) are kept apart (`frame_end`, `end_image`; see `_features`).
    `expert` holds `Expert`'s keyword arguments (`WarmStartArgs.expert_settings`; None: its
    defaults). With `randomize`, every episode is drawn by `mavca.randomization` (a corridor or
    an open field with distractors, its look; camera and photometric jitter per frame), so that
    an actor flies, and is labelled, on what its encoder makes of such frames.
    """
    from mavca.policy import load_depth_encoder
    from mavca.pretrain import depth_targets
    from mavca.vecenv import encode_batch

    th.set_num_threads(1)
    rng = np.random.default_rng(seed)
    actor = th.load(actor_path, weights_only=False) if actor_path else None
    encoder = load_depth_encoder(encoder_path) if encoder_path else None
    expert = Expert(**(expert or {}))
    keys = ("state", "action", "executed", "reward", "terminated", "truncated", "next_state")
    frames = ("image", "frame_end", "end_image", "target", "end_target")
    out: dict[str, list] = {k: [] for k in keys + frames + ("feature", "next_feature")}
    stats = {"episodes": 0, "successes": 0}
    with_frames = actor is None or keep_frames
    with contextlib.ExitStack() as stack:
        bank = None if randomize is None else stack.enter_context(texture_bank(rng, randomize))
        while len(out["action"]) < n_steps:
            env = _episode_env(rng, speeds, image_size, with_frames, randomize, bank)
            obs, info = env.reset(seed=int(rng.integers(2**31)))
            expert.reset(info["world"])
            by_expert = actor is None or rng.random() < beta
            std, noise = rng.uniform(*noise_std) if actor is None else 0.0, np.zeros(3)
            feat = (
                None
                if actor is None
                else encode_batch(encoder, obs["image"][None], obs["state"][None])
            )
            done = False
            while not done and len(out["action"]) < n_steps:
                a_exp = expert.act(obs, info)
                if actor is None:
                    noise = noise_rho * noise + np.sqrt(1 - noise_rho**2) * rng.normal(0, std, 3)
                    act = np.clip(a_exp + noise, -1, 1).astype(np.float32)
                elif by_expert:
                    act = a_exp
                else:
                    with th.no_grad():
                        act = actor(th.as_tensor(feat)).numpy()[0]
                next_obs, reward, terminated, truncated, info = env.step(act)
                done = terminated or truncated
                last = done or len(out["action"]) + 1 == n_steps
                for key, value in (
                    ("state", obs["state"]),
                    ("action", a_exp),
                    ("executed", act),
                    ("reward", reward),
                    ("terminated", terminated),
                    ("truncated", truncated),
                    ("next_state", next_obs["state"]),
                ):
                    out[key].append(value)
                if with_frames:  # a next frame is the next step's, except where a run of steps ends
                    out["image"].append(obs["image"])
                    out["frame_end"].append(last)
                    if last:
                        out["end_image"].append(next_obs["image"])
                        out["end_target"].append(
                            depth_targets(next_obs["depth"][None], grid, depth_max)[0]
                        )
                    out["target"].append(depth_targets(obs["depth"][None], grid, depth_max)[0])
                if actor is not None:
                    next_feat = encode_batch(
                        encoder, next_obs["image"][None], next_obs["state"][None]
                    )
                    out["feature"].append(feat[0])
                    out["next_feature"].append(next_feat[0])
                    feat = next_feat
                obs = next_obs
            stats["episodes"] += 1
            stats["successes"] += int(done and not terminated)
            env.close()
    arrays = {k: np.asarray(v) for k, v in out.items() if v}
    arrays["stats"] = np.array([stats["episodes"], stats["successes"]])
    return arrays


def _episode_env(
    rng: np.random.Generator,
    speeds: tuple[float, float],
    image_size: tuple[int, int],
    with_depth: bool,
    randomize: RandomizeArgs | None,
    bank: TextureBank | None,
) -> TeleopEnv:
    """The env of one `collect` episode, v_d ~ U(speeds): a training corridor as the env draws
    it, or with `randomize` an episode of `mavca.randomization` (its world and look)."""
    v_d = float(rng.uniform(*speeds))
    if randomize is None:
        return TeleopEnv(v_d=v_d, image_size=image_size, with_depth=with_depth)
    env = RandomizedTeleopEnv(randomize, rng, v_d=v_d, image_size=image_size)
    env.next_episode(draw_episode(rng, randomize, bank))
    return env


def collect_parallel(n_steps: int, workers: int, seed: int, **kwargs) -> dict[str, np.ndarray]:  # noqa: ANN003
    """`collect` split over worker processes; arrays concatenated, stats summed. The workers
    end with this process, however it ends, and at once on an error, Ctrl-C or SIGTERM."""
    per = [n_steps // workers + (i < n_steps % workers) for i in range(workers)]
    pool = ProcessPoolExecutor(
        workers, initializer=stopping.die_with_parent, initargs=(os.getpid(),)
    )
    try:
        jobs = [dict(kwargs, seed=seed * 100 + i, n_steps=n) for i, n in enumerate(per)]
        parts = list(pool.map(_collect_kw, jobs))
    except BaseException:
        stopping.end_pool(pool)
        raise
    pool.shutdown()
    out = {k: np.concatenate([p[k] for p in parts]) for k in parts[0] if k != "stats"}
    out["stats"] = np.sum([p["stats"] for p in parts], axis=0)
    return out


def _collect_kw(kwargs: dict) -> dict[str, np.ndarray]:
    return collect(**kwargs)


class Actor(th.nn.Module):
    """SAC's actor as SB3 builds it (latent_pi -> mu, tanh): the module BC trains."""

    def __init__(self, sb3_actor: th.nn.Module) -> None:
        super().__init__()
        self.latent_pi, self.mu = sb3_actor.latent_pi, sb3_actor.mu

    def forward(self, features: th.Tensor) -> th.Tensor:
        return th.tanh(self.mu(self.latent_pi(features)))


def fit_actor(
    actor: Actor,
    features: np.ndarray,
    actions: np.ndarray,
    epochs: int,
    batch_size: int,
    learning_rate: float,
    seed: int = 0,
) -> list[float]:
    """Regression (MSE) of the squashed mean on the expert's actions; returns the epoch
    losses."""
    th.manual_seed(seed)
    x, y = th.as_tensor(features, dtype=th.float32), th.as_tensor(actions, dtype=th.float32)
    opt = th.optim.Adam(actor.parameters(), lr=learning_rate)
    gen = th.Generator().manual_seed(seed)
    losses = []
    for _ in range(epochs):
        order = th.randperm(len(x), generator=gen)
        total = 0.0
        for k in range(0, len(x), batch_size):
            idx = order[k : k + batch_size]
            loss = th.nn.functional.mse_loss(actor(x[idx]), y[idx])
            opt.zero_grad()
            loss.backward()
            opt.step()
            total += loss.item() * len(idx)
        losses.append(total / len(x))
    return losses


TRANSITION_KEYS = ("obs", "next_obs", "executed", "reward", "terminated", "truncated", "label")
# what SAC's replay buffer takes of them ("label", the expert's action, feeds the BC term)
BUFFER_KEYS = TRANSITION_KEYS[:-1]


def warm_start(
    profile: str | Profile,
    out_dir: str | Path,
    log=print,  # noqa: ANN001
    resume: bool = False,
) -> dict:
    """The whole route (module docstring), as the profile's `warm_start` section says. Writes to
    out_dir: encoder.pt, warm_model.zip (SAC on features, actor fitted), warm_policy.zip (the
    same as a pixel policy), transitions.npz (every step flown, for SAC's replay buffer) and
    warm_start.json (every round's numbers).

    Each stage (demonstrations, the encoder's fit, every DAgger round with its refit, the last
    refit) ends with a checkpoint in out_dir/warm_state (`WarmState`), removed once the route
    is done: `resume=True` continues an interrupted run after its last finished stage, with the
    result an uninterrupted run gives. Without it, a run's leftover state is a ValueError."""
    from mavca.policy import save_depth_encoder
    from mavca.sac import export_pixel_policy

    prof = load_profile(profile)
    ws, pre = prof.warm_start, prof.pretrain
    if ws is None or pre is None:
        raise ValueError(f"profile {prof.name!r} has no warm_start (or no pretrain) section")
    th.set_num_threads(prof.torch_threads)  # as mavca.train, also when run on its own
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    state = WarmState(out / WARM_STATE)
    report = state.open(prof, resume)
    if "resumed_at" in report:
        log(f"[warm] resumed after {last_stage(report)} ({report['seconds']:.0f} s)")
    common = collect_kwargs(prof)
    keep = ws.refit_epochs > 0 or ws.refit_round_epochs > 0  # frames and depth targets
    encoder_path = out / "encoder.pt"
    t0 = time.time() - report.get("seconds", 0.0)

    if "demos" in report:
        demos = state.load_round(0)
    else:
        demos = collect_demonstrations(prof, ws.demo_steps, ws.workers, prof.seed)
        report["demos"] = {
            "steps": len(demos["action"]),
            "episodes": int(demos["stats"][0]),
            "successes": int(demos["stats"][1]),
            "seconds": time.time() - t0,
        }
        demos = _flown(demos, None, keep_frames=True)  # the encoder's fit needs the frames
        state.save_round(0, demos)
        state.commit(report, time.time() - t0)
        log(f"[warm] demos: {report['demos']}")
    done = [row for row in report["rounds"] if row["round"] != "refit"]
    if "encoder" in report:  # resumed: the encoder, features and actor of the last stage
        rounds = [_flown(demos, None, keep_frames=keep)]
        rounds += [state.load_round(k) for k in range(1, min(len(done), ws.dagger_rounds) + 1)]
        encoder, actor_state = state.restore(encoder_path, rounds)
    else:
        encoder, enc_report = fit_depth_encoder(demos["image"], demos["target"], prof)
        save_depth_encoder(encoder, encoder_path, report=json.dumps(enc_report, default=float))
        report["encoder"] = {k: v for k, v in enc_report.items() if k != "history"}
        log(f"[warm] encoder: {report['encoder']} ({time.time() - t0:.0f} s)")
        rounds = [_flown(demos, encoder, keep_frames=keep)]
        actor_state = None
    del demos
    model = feature_model(prof, rounds[0]["feature"].shape[1], prof.seed)
    actor = Actor(model.policy.actor)
    if actor_state is not None:
        actor.load_state_dict(actor_state)
    else:
        state.commit(report, time.time() - t0, (encoder_path, rounds, actor))
    for r in range(len(done), ws.dagger_rounds + 1):
        row = {"round": r, **_fit_round(actor, rounds, ws, seed=prof.seed + r)}
        if r < ws.dagger_rounds:
            actor_path = out / "actor.pt"
            th.save(actor.eval(), actor_path)
            fresh = collect_parallel(
                ws.dagger_steps,
                ws.workers,
                prof.seed + 1 + r,
                actor_path=str(actor_path),
                encoder_path=str(encoder_path),
                beta=ws.beta,
                keep_frames=keep,
                **common,
            )
            rounds.append(_flown(fresh, None, keep_frames=keep))
            row.update(episodes=int(fresh["stats"][0]), successes=int(fresh["stats"][1]))
            del fresh
            state.save_round(r + 1, rounds[-1])
            if ws.refit_round_epochs > 0 and r + 1 < ws.dagger_rounds:
                encoder, enc_report = refit_encoder(
                    rounds, encoder, prof, ws.refit_round_epochs, encoder_path
                )
                row["encoder_val_r2"] = enc_report["val_r2"]
        row["seconds"] = time.time() - t0
        report["rounds"].append(row)
        state.commit(report, time.time() - t0, (encoder_path, rounds, actor))
        log(f"[warm] round {row}")

    if ws.refit_epochs > 0 and "refit" not in report:
        encoder, enc_report = refit_encoder(rounds, encoder, prof, ws.refit_epochs, encoder_path)
        report["refit"] = {k: v for k, v in enc_report.items() if k != "history"}
        seed = prof.seed + ws.dagger_rounds + 1
        row = {"round": "refit", **_fit_round(actor, rounds, ws, seed=seed)}
        row["seconds"] = time.time() - t0
        report["rounds"].append(row)
        state.commit(report, time.time() - t0, (encoder_path, rounds, actor))
        log(f"[warm] refit: {report['refit']}; {row}")

    narrow_policy(model, ws.log_std)
    model.save(out / "warm_model.zip")
    obs_space = TeleopEnv(image_size=common["image_size"]).observation_space
    export_pixel_policy(model, encoder, obs_space, prof).save(out / "warm_policy.zip")
    transitions = [_transitions(d) for d in rounds]
    keys = [k for k in transitions[0] if all(k in t for t in transitions)]
    merged = {k: np.concatenate([t[k] for t in transitions]) for k in keys}
    with atomic_path(out / "transitions.npz") as tmp:
        np.savez(tmp, **merged)
    report["seconds"] = time.time() - t0
    write_atomic(out / "warm_start.json", json.dumps(report, indent=1, default=float))
    state.remove()
    return report


WARM_STATE = "warm_state"  # out_dir's folder of an unfinished warm start's checkpoints


class WarmState:
    """The checkpoints of an unfinished warm start, in one folder: profile.yaml (the run's
    profile; a resume must match it), round_<k>.npz (each collection as flown; the
    demonstrations are round 0, with their frames), encoder.pt and fit.pt (the encoder, the
    actor's weights and every round's current features, which each refit of the encoder
    changes, as of the last finished stage) and progress.json (the report so far, written
    last: the stages it names are done). Every file is written atomically, so a run killed at
    any point resumes from its last finished stage."""

    def __init__(self, folder: Path) -> None:
        self.dir = Path(folder)
        self.progress = self.dir / "progress.json"

    def open(self, prof: Profile, resume: bool) -> dict:
        """The report of the finished stages (empty for a new run), after checking that a
        leftover run may be resumed with `prof`."""
        from mavca.checkpoints import check_same_profile

        if not self.progress.is_file():
            self.dir.mkdir(parents=True, exist_ok=True)
            write_atomic(self.dir / "profile.yaml", yaml.safe_dump(prof.to_dict(), sort_keys=False))
            return {"rounds": []}
        report = json.loads(self.progress.read_text())
        if not resume:
            raise ValueError(
                f"{self.dir.parent} holds an unfinished warm start (done: {last_stage(report)}); "
                "pass resume=True (--resume) to continue it, or use another out_dir"
            )
        check_same_profile(self.dir / "profile.yaml", prof)
        report["resumed_at"] = [*report.get("resumed_at", []), report["seconds"]]
        return report

    def save_round(self, k: int, data: dict) -> None:
        with atomic_path(self.dir / f"round_{k}.npz") as tmp:
            np.savez(tmp, **{key: v for key, v in data.items() if "feature" not in key})

    def load_round(self, k: int) -> dict[str, np.ndarray]:
        with np.load(self.dir / f"round_{k}.npz") as z:
            return {key: z[key] for key in z.files}

    def commit(self, report: dict, seconds: float, fit: tuple | None = None) -> None:
        """Mark the stages in `report` done; `fit` = (encoder path, rounds, actor) is saved
        first."""
        if fit is not None:
            encoder_path, rounds, actor = fit
            with atomic_path(self.dir / "encoder.pt") as tmp:
                shutil.copyfile(encoder_path, tmp)
            state = {
                "actor": actor.state_dict(),
                "features": [(d["feature"], d["next_feature"]) for d in rounds],
            }
            with atomic_path(self.dir / "fit.pt") as tmp:
                th.save(state, tmp)
        report["seconds"] = seconds
        write_atomic(self.progress, json.dumps(report, indent=1, default=float))

    def restore(self, encoder_path: Path, rounds: list[dict]) -> tuple[DepthEncoder, dict]:
        """(encoder, actor state dict) of the checkpoint; the encoder is also put back at
        `encoder_path` (where the DAgger workers read it), its features into `rounds` (as
        loaded)."""
        from mavca.policy import load_depth_encoder

        shutil.copyfile(self.dir / "encoder.pt", encoder_path)
        fit = th.load(self.dir / "fit.pt", weights_only=False)
        for data, (feature, next_feature) in zip(rounds, fit["features"], strict=True):
            data.update(feature=feature, next_feature=next_feature)
        return load_depth_encoder(encoder_path), fit["actor"]

    def remove(self) -> None:
        shutil.rmtree(self.dir, ignore_errors=True)


def last_stage(report: dict) -> str:
    """A warm start's last finished stage, in words."""
    if "refit" in report:
        return "the last refit"
    if report["rounds"]:
        return f"DAgger round {report['rounds'][-1]['round']}"
    return "the encoder's fit" if "encoder" in report else "the demonstrations"


def _flown(data: dict, encoder, keep_frames: bool) -> dict[str, np.ndarray]:  # noqa: ANN001
    """What the warm start keeps of a collection: features (encoded here if `encoder` is
    given) and the transitions' fields, and the frames and depth targets when the encoder is
    to be refitted."""
    keep = {"state", "action", "executed", "reward", "terminated", "truncated", "next_state"}
    keep |= {"feature", "next_feature"}
    if keep_frames:
        keep |= {"image", "frame_end", "end_image", "target", "end_target"}
    flown = {k: v for k, v in data.items() if k in keep}
    if encoder is not None:
        flown.update(_features(data, encoder))
    return flown


def _features(data: dict, encoder) -> dict[str, np.ndarray]:  # noqa: ANN001
    """[embedding, state] of every step and of its next observation. A step's next frame is
    the next step's frame, so each frame is encoded once; only the frames after the last step
    of each run of steps (`frame_end`: an episode's end, or where a collection stopped) are
    kept and encoded apart."""
    from mavca.vecenv import encode_batch

    feature = encode_batch(encoder, data["image"], data["state"])
    n_embed = feature.shape[1] - data["state"].shape[1]
    ends = np.asarray(data["frame_end"], dtype=bool)
    end_embed = encode_batch(encoder, data["end_image"], data["next_state"][ends])[:, :n_embed]
    next_embed = _next_values(feature[:, :n_embed], end_embed, ends)
    next_state = np.asarray(data["next_state"], dtype=np.float32)
    return {"feature": feature, "next_feature": np.concatenate([next_embed, next_state], axis=1)}


def _next_values(values: np.ndarray, end_values: np.ndarray, ends: np.ndarray) -> np.ndarray:
    """Each step's value of its next observation: the next step's value, and `end_values`
    (one per True in `ends`, in order) where a run of steps ends."""
    out = np.empty_like(values)
    inner = np.flatnonzero(~ends)
    out[inner] = values[inner + 1]
    out[ends] = end_values
    return out


def _fit_round(actor: Actor, rounds: list[dict], ws, seed: int) -> dict:  # noqa: ANN001
    """One behaviour-cloning fit of the actor on every round's features and expert labels."""
    losses = fit_actor(
        actor,
        np.concatenate([d["feature"] for d in rounds]),
        np.concatenate([d["action"] for d in rounds]),
        ws.bc_epochs,
        ws.bc_batch_size,
        ws.bc_learning_rate,
        seed=seed,
    )
    return {"samples": int(sum(len(d["action"]) for d in rounds)), "bc_loss": losses[-1]}


def refit_encoder(rounds: list[dict], encoder, prof: Profile, epochs: int, path: Path):  # noqa: ANN001, ANN201
    """Continue the encoder's fit for `epochs` on the demonstrations and every DAgger frame so
    far (the actor's own views, the close and cluttered ones before its collisions among them,
    which the expert's demonstrations seldom show); validated on the demonstrations' held-out
    frames, as the first fit. The encoder is saved to `path` (where the next DAgger round's
    workers load it) and every round re-encoded with it. Returns (encoder, report)."""
    from mavca.policy import save_depth_encoder

    demos, dagger = rounds[0], rounds[1:]
    extra = (
        np.concatenate([d["image"] for d in dagger]),
        np.concatenate([d["target"] for d in dagger]),
    )
    encoder, report = fit_depth_encoder(
        demos["image"], demos["target"], prof, extra=extra, encoder=encoder, epochs=epochs
    )
    save_depth_encoder(encoder, path, report=json.dumps(report, default=float))
    for data in rounds:
        data.update(_features(data, encoder))
    return encoder, report


def collect_demonstrations(
    prof: Profile, n_steps: int, workers: int, seed: int, **changes
) -> dict[str, np.ndarray]:  # noqa: ANN003
    """The warm start's demonstrations: the expert flies, perturbed by the profile's AR(1)
    noise (`collect_parallel`); `changes` override `collect`'s other arguments."""
    ws = prof.warm_start
    kwargs = dict(collect_kwargs(prof), noise_std=tuple(ws.noise_std), noise_rho=ws.noise_rho)
    return collect_parallel(n_steps, workers, seed, **dict(kwargs, **changes))


def feature_model(prof: Profile, n_features: int, seed: int):  # noqa: ANN201
    """An untrained SAC on feature vectors [embedding, state] with the profile's heads: the
    model whose actor behaviour cloning fits."""
    from stable_baselines3 import SAC

    from mavca.sac import SpacesEnv

    feat_space = spaces.Box(-np.inf, np.inf, (n_features,), np.float32)
    act_space = spaces.Box(-1.0, 1.0, (3,), np.float32)
    return SAC(
        "MlpPolicy",
        SpacesEnv(feat_space, act_space),
        seed=seed,
        device="cpu",
        policy_kwargs={"net_arch": list(prof.policy.net_arch)},
        buffer_size=1,
    )


def narrow_policy(model, log_std: float) -> None:  # noqa: ANN001
    """Set the actor's log std to `log_std` everywhere (state-independent), so that SAC's
    stochastic actions stay near the fitted mean."""
    with th.no_grad():
        model.policy.actor.log_std.weight.zero_()
        model.policy.actor.log_std.bias.fill_(log_std)


def collect_kwargs(prof: Profile) -> dict:
    """The arguments of `collect` that a profile fixes for every warm-start flight (camera,
    depth grid, speeds, the expert's settings); the demonstrations add their perturbation."""
    ws, pre = prof.warm_start, prof.pretrain
    return dict(
        image_size=tuple(prof.env.image_size),
        grid=tuple(pre.grid),
        depth_max=pre.depth_max,
        speeds=tuple(ws.speeds),
        expert=ws.expert_settings(),
    )


def _transitions(data: dict) -> dict[str, np.ndarray]:
    """What transitions.npz keeps of a round: SAC's transitions and the expert's labels."""
    return {
        "obs": data["feature"].astype(np.float32),
        "next_obs": data["next_feature"].astype(np.float32),
        "executed": data["executed"].astype(np.float32),
        "reward": data["reward"].astype(np.float32),
        "terminated": data["terminated"].astype(bool),
        "truncated": data["truncated"].astype(bool),
        "label": data["action"].astype(np.float32),
    }


def load_labels(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """(features, expert actions) of every warm-start transition, for the BC term of
    `mavca.bc_sac.BCRegularizedSAC`."""
    with np.load(path) as z:
        if "label" not in z.files:
            raise ValueError(f"{path} holds no expert labels (made before they were saved)")
        return z["obs"], z["label"]


def fill_replay_buffer(buffer, path: str | Path) -> int:  # noqa: ANN001
    """Add the warm start's transitions to an SB3 replay buffer; returns how many."""
    with np.load(path) as z:
        t = {k: z[k] for k in BUFFER_KEYS}
    n_envs = buffer.n_envs
    n = len(t["reward"]) // n_envs * n_envs
    for k in range(0, n, n_envs):
        s = slice(k, k + n_envs)
        infos = [{"TimeLimit.truncated": bool(tr)} for tr in t["truncated"][s]]
        buffer.add(
            t["obs"][s],
            t["next_obs"][s],
            t["executed"][s],
            t["reward"][s],
            t["terminated"][s] | t["truncated"][s],
            infos,
        )
    return n


if __name__ == "__main__":
    import argparse

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--profile", default="cpu")
    parser.add_argument("--out", required=True)
    parser.add_argument(
        "--resume", action="store_true", help="continue an unfinished warm start in --out"
    )
    args = parser.parse_args()
    warm_start(args.profile, args.out, resume=args.resume)
