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
  takes the RGB frame and the 12-d state (`export_pixel_policy`).

Outputs in `out_dir`: policy.zip (the deployable final policy), best_policy.zip (best held-out
evaluation), eval.csv, encoder.pt (+ encoder.json), checkpoints/ (model + replay buffer, written
atomically; `resume=True` continues from the latest), logs/ (CSV + TensorBoard), profile.yaml.
Before the replay buffer is allocated, `mavca.memory` checks that it fits.
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import sys
import time
import zipfile
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th
import yaml
from gymnasium import spaces
from stable_baselines3 import SAC
from stable_baselines3.common.callbacks import BaseCallback, CallbackList
from stable_baselines3.common.logger import configure
from stable_baselines3.common.vec_env import VecEnv
from tqdm.auto import tqdm

from mavca import cli, metrics
from mavca.atomic import atomic_path, write_atomic
from mavca.memory import check_replay_buffer_fits, replay_buffer_bytes
from mavca.policy import (
    EXTRACTORS,
    DepthEncoder,
    PretrainedEncoderExtractor,
    PrivilegedCriticPolicy,
    SharedEncoderSACPolicy,
    load_depth_encoder,
)
from mavca.pretrain import pretrain_encoder
from mavca.profiles import PROFILE_NAMES, Profile, ProfileSource, load_profile, with_changes
from mavca.replay import MixedReplayBuffer
from mavca.vecenv import EncodeObservations, encode_batch, held_out_worlds, make_vec_env

MAVCA_ENV = "mavca/Teleop-v0"
STATE_DIM = 12  # the observation's state vector: e_p, e_v, v, a (mavca.envs)


# --- Models ------------------------------------------------------------------------------


def sac_kwargs(profile: Profile) -> dict:
    """SAC constructor arguments from the profile's `sac` section."""
    s, ws = profile.sac, profile.warm_start
    buffer_kwargs = {"handle_timeout_termination": False} if s.optimize_memory_usage else {}
    mixed = {}
    if ws is not None and ws.offline_fraction is not None:
        buffer_kwargs["offline_fraction"] = ws.offline_fraction
        mixed = {"replay_buffer_class": MixedReplayBuffer}
    return {
        "learning_rate": s.learning_rate,
        "buffer_size": s.buffer_size,
        "batch_size": s.batch_size,
        "learning_starts": s.learning_starts,
        "train_freq": s.train_freq,
        "gradient_steps": s.gradient_steps,
        "gamma": s.gamma,
        "tau": s.tau,
        "ent_coef": s.ent_coef,
        "target_entropy": s.target_entropy,
        "optimize_memory_usage": s.optimize_memory_usage,
        **({"replay_buffer_kwargs": buffer_kwargs} if buffer_kwargs else {}),
        **mixed,
    }


def pixel_policy(profile: Profile, portable: bool = False) -> tuple[type, dict]:
    """(policy class, policy_kwargs) of the pixel policy. portable=True drops file paths (the
    weights they name live in the saved model's state dict)."""
    pol = profile.policy
    name = pol.extractor
    kwargs: dict[str, Any] = {
        "net_arch": list(pol.net_arch),
        "normalize_images": False,  # the extractors scale and normalise themselves
        "features_extractor_class": EXTRACTORS[name],
    }
    if name == "pretrained":
        pre = profile.pretrain
        arch = {k: list(getattr(pre, k)) for k in ("grid", "channels", "kernels", "strides")}
        kwargs["features_extractor_kwargs"] = {
            "encoder_kwargs": {**arch, "embed_dim": pre.embed_dim, "head": pre.head}
        }
        kwargs["share_features_extractor"] = True
        return SAC.policy_aliases["MultiInputPolicy"], kwargs
    fx = dict(pol.extractor_kwargs)
    if portable and "weights_path" in fx:
        fx["weights_path"] = None
    elif fx.get("weights_path") and not Path(fx["weights_path"]).is_file():
        print(
            f"[train] no weights file at {fx['weights_path']}: random initialisation",
            file=sys.stderr,
        )
        fx["weights_path"] = None
    kwargs["features_extractor_kwargs"] = fx
    if pol.encoder_driver == "separate":
        kwargs["share_features_extractor"] = False
        return SAC.policy_aliases["MultiInputPolicy"], kwargs
    kwargs["encoder_driver"] = pol.encoder_driver
    return SharedEncoderSACPolicy, kwargs


class _SpacesEnv(gym.Env):
    """An env that only has spaces: lets SB3 build a model without simulating anything."""

    def __init__(self, observation_space: spaces.Space, action_space: spaces.Space) -> None:
        self.observation_space, self.action_space = observation_space, action_space

    def reset(self, *, seed=None, options=None):  # noqa: ANN001, ANN201
        super().reset(seed=seed)
        return self.observation_space.sample(), {}

    def step(self, action):  # noqa: ANN001, ANN201
        return self.observation_space.sample(), 0.0, True, False, {}


def export_pixel_policy(
    model: SAC, encoder: DepthEncoder, observation_space: spaces.Dict, profile: Profile
) -> SAC:
    """An SB3 SAC model on {"image", "state"} equal to `model` (trained on encoded features).

    The encoder becomes the frozen `PretrainedEncoderExtractor`; the actor, critic and target
    heads and the entropy coefficient are copied. Deterministic actions of the two agree.
    """
    policy_class, kwargs = pixel_policy(profile)
    dummy = _SpacesEnv(observation_space, model.action_space)
    pixel = SAC(
        policy_class, dummy, policy_kwargs=kwargs, buffer_size=1, learning_starts=0, device="cpu"
    )
    src, dst = model.policy, pixel.policy
    for extractor in (
        dst.actor.features_extractor,
        dst.critic.features_extractor,
        dst.critic_target.features_extractor,
    ):
        assert isinstance(extractor, PretrainedEncoderExtractor)
        extractor.encoder.load_state_dict(encoder.state_dict())
    for name in ("latent_pi", "mu", "log_std"):
        getattr(dst.actor, name).load_state_dict(getattr(src.actor, name).state_dict())
    for a, b in ((dst.critic, src.critic), (dst.critic_target, src.critic_target)):
        for q_dst, q_src in zip(a.q_networks, b.q_networks, strict=True):
            q_dst.load_state_dict(q_src.state_dict())
    if model.log_ent_coef is not None and pixel.log_ent_coef is not None:
        pixel.log_ent_coef.data.copy_(model.log_ent_coef.data)
    pixel.num_timesteps = model.num_timesteps
    return pixel


class BCRegularizedSAC(SAC):
    """SAC whose actor loss also keeps the actor near the expert, as TD3+BC does (Fujimoto &
    Gu 2021), so that fine-tuning from a warm start cannot drift far from it on a critic that
    is still poor:

        L_pi = (alpha log pi(a|s) - min_i Q_i(s, a)) / mean|Q| + w * ||mu(s_e) - a_e||^2

    (s, a ~ the replay buffer; (s_e, a_e) ~ the warm start's expert-labelled states, a batch of
    the same size). Dividing by the batch's mean |Q| makes w independent of the reward scale;
    w = 0.4 is TD3+BC's alpha = 2.5. The critic and the entropy coefficient learn as in SAC.
    Without demonstrations (or with w = 0) it is SAC.
    """

    bc_weight: float = 0.0
    demo_obs: th.Tensor | None = None
    demo_labels: th.Tensor | None = None

    def set_demonstrations(self, obs: np.ndarray, labels: np.ndarray, weight: float) -> None:
        self.demo_obs = th.as_tensor(obs, dtype=th.float32, device=self.device)
        self.demo_labels = th.as_tensor(labels, dtype=th.float32, device=self.device)
        self.bc_weight = float(weight)

    def _excluded_save_params(self) -> list[str]:  # the demonstrations live in transitions.npz
        return [*super()._excluded_save_params(), "demo_obs", "demo_labels"]

    def train(self, gradient_steps: int, batch_size: int = 64) -> None:
        if self.demo_obs is None or self.bc_weight <= 0.0:
            return super().train(gradient_steps, batch_size)
        self.policy.set_training_mode(True)
        optimizers = [self.actor.optimizer, self.critic.optimizer]
        if self.ent_coef_optimizer is not None:
            optimizers.append(self.ent_coef_optimizer)
        self._update_learning_rate(optimizers)
        names = ("actor_loss", "critic_loss", "bc_loss", "ent_coef")  # logged as train/<name>
        logged: dict[str, list[float]] = {k: [] for k in names}
        for _ in range(gradient_steps):
            data = self.replay_buffer.sample(batch_size, env=self._vec_normalize_env)
            actions_pi, log_prob = self.actor.action_log_prob(data.observations)
            log_prob = log_prob.reshape(-1, 1)
            if self.ent_coef_optimizer is not None:
                ent_coef = th.exp(self.log_ent_coef.detach())
                ent_loss = -(self.log_ent_coef * (log_prob + self.target_entropy).detach()).mean()
                self.ent_coef_optimizer.zero_grad()
                ent_loss.backward()
                self.ent_coef_optimizer.step()
            else:
                ent_coef = self.ent_coef_tensor
            logged["ent_coef"].append(float(ent_coef))

            critic_loss = critic_step(self, data, ent_coef)

            q_pi = th.min(th.cat(self.critic(data.observations, actions_pi), dim=1), dim=1)[0]
            scale = q_pi.abs().mean().detach().clamp(min=1e-6)
            idx = th.randint(len(self.demo_obs), (batch_size,), device=self.device)
            mean_action = self.actor(self.demo_obs[idx], deterministic=True)
            bc_loss = th.nn.functional.mse_loss(mean_action, self.demo_labels[idx])
            actor_loss = (ent_coef * log_prob.squeeze(1) - q_pi).mean() / scale
            actor_loss = actor_loss + self.bc_weight * bc_loss
            self.actor.optimizer.zero_grad()
            actor_loss.backward()
            self.actor.optimizer.step()
            logged["critic_loss"].append(critic_loss)
            logged["actor_loss"].append(float(actor_loss.item()))
            logged["bc_loss"].append(float(bc_loss.item()))
        self._n_updates += gradient_steps
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        for key, values in logged.items():
            self.logger.record(f"train/{key}", float(np.mean(values)))


# --- Callbacks ---------------------------------------------------------------------------


class Controller:
    """obs dict -> deterministic action, for either kind of trained model."""

    def __init__(self, model: SAC, encoder: DepthEncoder | None = None) -> None:
        self.model, self.encoder = model, encoder

    def __call__(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        if self.encoder is not None:
            obs = encode_batch(self.encoder, obs["image"][None], obs["state"][None])[0]
            # a privileged critic's columns follow the features; the actor does not read them
            obs = np.pad(obs, (0, self.model.observation_space.shape[0] - len(obs)))
        return self.model.predict(obs, deterministic=True)[0]


def run_episode(env: gym.Env, controller: Controller, seed: int) -> dict:
    """One deterministic episode: success (no collision, no deviation), steps, return."""
    obs, info = env.reset(seed=seed)
    ret, steps, done = 0.0, 0, False
    while not done:
        obs, reward, terminated, truncated, info = env.step(controller(obs))
        ret, steps, done = ret + float(reward), steps + 1, terminated or truncated
    return {
        "success": bool(metrics.success(info)),
        "steps": steps,
        "return": ret,
        "collision": bool(info.get("collision", False)),
    }


def eval_rank(row: dict) -> tuple[float, float]:
    """How held-out evaluations are compared: success rate, then mean return (eq. 8), so that
    among checkpoints that all fail the one that flies farther and closer to the line wins."""
    return (float(row["success_rate"]), float(row["mean_return"]))


class HeldOutEval(BaseCallback):
    """Every `freq` steps: one episode per held-out corridor; log, append to eval.csv, keep best."""

    def __init__(
        self, profile: Profile, out_dir: Path, encoder: DepthEncoder | None, at_start: bool = False
    ) -> None:
        super().__init__()
        self.freq, self.out_dir, self.encoder = profile.eval.freq, out_dir, encoder
        self.at_start = at_start  # also evaluate before the first step (a warm-started actor)
        self.profile = profile
        self.envs: list[gym.Env] | None = None
        self.next_eval = 0

    def _on_training_start(self) -> None:
        ev = self.profile.eval
        if self.envs is None:
            if self.profile.env.id == MAVCA_ENV:
                worlds = held_out_worlds(ev.n_worlds, ev.first_seed)
            else:  # another env (tests): its own default instance, reset with the eval seeds
                worlds = [None] * ev.n_worlds
            self.envs = [
                gym.make(
                    self.profile.env.id,
                    **self.profile.env.gym_kwargs(eval_noise=ev.eval_noise, world=w),
                )
                for w in worlds
            ]
        self.next_eval = (self.num_timesteps // self.freq + 1) * self.freq
        if self.at_start:
            self.evaluate()
            self.at_start = False

    def _on_step(self) -> bool:
        if self.num_timesteps >= self.next_eval:
            self.evaluate()
            self.next_eval += self.freq
        return True

    def evaluate(self) -> dict:
        controller = Controller(self.model, self.encoder)
        first = self.profile.eval.first_seed
        runs = [run_episode(env, controller, seed=first + k) for k, env in enumerate(self.envs)]
        row = {
            "step": self.num_timesteps,
            "time": round(time.time(), 1),
            "success_rate": float(np.mean([r["success"] for r in runs])),
            "collision_rate": float(np.mean([r["collision"] for r in runs])),
            "mean_steps": float(np.mean([r["steps"] for r in runs])),
            "mean_return": float(np.mean([r["return"] for r in runs])),
        }
        for key in ("success_rate", "collision_rate", "mean_steps", "mean_return"):
            self.logger.record(f"eval/{key}", row[key])
        rows = read_eval_csv(self.out_dir / "eval.csv")
        if not rows or eval_rank(row) >= max(eval_rank(r) for r in rows):
            _save_atomic(self.model, self.out_dir / "checkpoints" / "best_model.zip")
        _write_eval_csv(self.out_dir / "eval.csv", [*rows, row])
        return row

    def _on_training_end(self) -> None:
        for env in self.envs or []:
            env.close()
        self.envs = None


class AtomicCheckpoint(BaseCallback):
    """Every `freq` steps (and at the end): model + replay buffer, then `latest.json` points at
    them. Each file is written to a temporary name and renamed, so a crash never leaves a
    half-written checkpoint behind `latest.json`."""

    def __init__(self, ckpt_dir: Path, freq: int) -> None:
        super().__init__()
        self.ckpt_dir, self.freq = ckpt_dir, freq
        self.next_save = 0

    def _on_training_start(self) -> None:
        self.next_save = (self.num_timesteps // self.freq + 1) * self.freq

    def _on_step(self) -> bool:
        if self.num_timesteps >= self.next_save:
            save_checkpoint(self.model, self.ckpt_dir)
            self.next_save += self.freq
        return True


def save_checkpoint(model: SAC, ckpt_dir: Path) -> Path:
    """Write model_<step>.zip and buffer_<step>.pkl, point latest.json at them, drop older ones."""
    ckpt_dir.mkdir(parents=True, exist_ok=True)
    step = model.num_timesteps
    model_path, buffer_path = ckpt_dir / f"model_{step}.zip", ckpt_dir / f"buffer_{step}.pkl"
    _save_atomic(model, model_path)
    with atomic_path(buffer_path) as tmp:  # tmp ends in .pkl: SB3 appends nothing
        model.save_replay_buffer(tmp)
    write_atomic(
        ckpt_dir / "latest.json",
        json.dumps({"step": step, "model": model_path.name, "buffer": buffer_path.name}),
    )
    for old in list(ckpt_dir.glob("model_*.zip")) + list(ckpt_dir.glob("buffer_*.pkl")):
        if old not in (model_path, buffer_path):
            old.unlink()
    return model_path


def latest_checkpoint(ckpt_dir: Path) -> dict | None:
    """The content of latest.json (step, model, buffer) or None; ValueError naming the file
    when it, or a file it points to, is missing or damaged."""
    latest = ckpt_dir / "latest.json"
    if not latest.is_file():
        return None
    try:
        record = json.loads(latest.read_text())
        files = {k: ckpt_dir / str(record[k]) for k in ("model", "buffer")}
    except (UnicodeDecodeError, ValueError, KeyError, TypeError) as err:
        raise ValueError(f"{latest}: not a readable checkpoint record ({err})") from None
    for kind, path in files.items():
        if not path.is_file():
            raise ValueError(f"{latest} names {kind} {path}, which does not exist")
    if not zipfile.is_zipfile(files["model"]):
        raise ValueError(f"checkpoint {files['model']} is damaged (not a zip file)")
    with files["buffer"].open("rb") as f:
        if f.read(1) != b"\x80":  # every pickle from protocol 2 on starts so
            raise ValueError(f"checkpoint {files['buffer']} is damaged (not a pickle)")
    return record


def _load_checkpoint(ckpt_dir: Path, latest: dict, venv: VecEnv, profile: Profile) -> SAC:
    """The model and replay buffer latest.json names; ValueError naming the file that fails."""
    path = ckpt_dir / latest["model"]
    try:
        model = model_class(profile).load(path, env=venv, device=profile.device)
        path = ckpt_dir / latest["buffer"]
        model.load_replay_buffer(path)
    except Exception as err:  # SB3 raises whatever the damaged bytes trigger
        reason = f"{type(err).__name__}: {err}"
        raise ValueError(f"checkpoint {path} cannot be loaded ({reason})") from err
    return model


# Keys a resumed run may change: how far to train, and the notebook parameters.
RESUMABLE_KEYS = ("total_steps", "pipeline")
# Keys added to the profiles after runs were saved, with the value that gives the behaviour
# those runs had: a saved profile without one is read with that value.
ADDED_KEYS = {
    "pretrain.near_weight": 0.0,
    "warm_start.refit_epochs": 0,
    "warm_start.refit_round_epochs": 0,
    "warm_start.privileged_critic": False,
    "warm_start.offline_fraction": None,
    "warm_start.bc_near_weight": 0.0,
}


def profile_differences(saved: Path, profile: Profile) -> list[str]:
    """The hyperparameters (dotted keys) where `profile` differs from the one saved with a run,
    leaving out RESUMABLE_KEYS."""
    try:
        old = yaml.safe_load(saved.read_text())
    except (OSError, yaml.YAMLError) as err:
        raise ValueError(f"{saved}: cannot read the run's profile ({err})") from None
    for dotted, value in ADDED_KEYS.items():
        section, key = dotted.split(".")
        if isinstance(old, dict) and isinstance(old.get(section), dict):
            old[section].setdefault(key, value)
    new = profile.to_dict()
    return [k for k in _diff_keys(old, new) if k.split(".")[0] not in RESUMABLE_KEYS]


def check_same_profile(saved: Path, profile: Profile) -> None:
    """ValueError naming every hyperparameter where `profile` differs from the run's own."""
    differ = profile_differences(saved, profile)
    if differ:
        raise ValueError(
            f"--resume: the profile differs from the run's ({saved}) in {', '.join(differ)}; "
            "resume with the run's profile, or train into another --out"
        )


def _diff_keys(old: Any, new: Any, prefix: str = "") -> list[str]:
    if isinstance(old, dict) and isinstance(new, dict):
        keys = sorted(set(old) | set(new), key=str)
        return [d for k in keys for d in _diff_keys(old.get(k), new.get(k), f"{prefix}{k}.")]
    if isinstance(old, list | tuple) and isinstance(new, list | tuple):
        old, new = list(old), list(new)
    return [] if old == new else [prefix.rstrip(".")]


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
    the profile's total_steps; without a checkpoint it starts afresh. `seed` and `total_steps`
    override the profile's values.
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

    privileged = privileged_critic(profile)
    venv = make_vec_env(profile, **({"with_depth": True} if privileged else {}))
    image_space = (
        spaces.Dict({k: v for k, v in venv.observation_space.spaces.items() if k != "depth"})
        if isinstance(venv.observation_space, spaces.Dict)
        else venv.observation_space
    )
    pretrained = profile.pretrained
    if latest is None:  # before anything big is allocated or computed
        space = image_space
        if pretrained:
            dim = profile.pretrain.embed_dim + image_space["state"].shape[0]
            dim += int(np.prod(profile.pretrain.grid)) if privileged else 0
            space = spaces.Box(-np.inf, np.inf, (dim,), np.float32)
        s = profile.sac
        needed = replay_buffer_bytes(
            space, venv.action_space, s.buffer_size, s.optimize_memory_usage
        )
        check_replay_buffer_fits(needed, profile.memory_fraction)

    encoder = None
    warm = profile.warm_start is not None
    if pretrained:
        encoder_path = out_dir / "encoder.pt"
        if warm and not (out_dir / "warm_start.json").is_file():
            from mavca.imitation import warm_start

            warm_start(profile, out_dir)  # writes encoder.pt too
        elif not encoder_path.is_file():
            pretrain_encoder(profile, encoder_path, progress=progress_bar)
        encoder = load_depth_encoder(encoder_path)
        true_grid = (tuple(profile.pretrain.grid), profile.pretrain.depth_max)
        venv = EncodeObservations(venv, encoder, true_grid if privileged else None)
    if latest is not None:
        model = _load_checkpoint(ckpt_dir, latest, venv, profile)
    else:
        model = _new_model(profile, venv)
    first_step = model.num_timesteps
    model.set_logger(
        configure(str(out_dir / "logs" / f"from_{model.num_timesteps}"), ["csv", "tensorboard"])
    )
    if warm and latest is None:
        _apply_warm_start(model, out_dir, profile)
    if isinstance(model, BCRegularizedSAC):  # model_class: only for a warm start's bc_weight > 0
        from mavca.imitation import load_labels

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
        _save_atomic(deployable, path)
    _write_train_info(out_dir, profile, first_step, model.num_timesteps, time.time() - t_start)
    return out_dir / "policy.zip"


def _apply_warm_start(model: SAC, out_dir: Path, profile: Profile) -> None:
    """Start SAC from the warm start (mavca.imitation): its actor, its transitions in the
    replay buffer (or in the offline part of a `MixedReplayBuffer`, `warm_start.offline_fraction`),
    and a critic fitted to them (actor frozen) so that the first actor updates follow a critic
    that has seen data."""
    warm = SAC.load(out_dir / "warm_model.zip", device="cpu")
    for name in ("latent_pi", "mu", "log_std"):
        getattr(model.policy.actor, name).load_state_dict(
            getattr(warm.policy.actor, name).state_dict()
        )
    from mavca.imitation import fill_replay_buffer, transitions_buffer

    path, true_grid = out_dir / "transitions.npz", privileged_critic(profile)
    buffer = model.replay_buffer
    if isinstance(buffer, MixedReplayBuffer):  # warm_start.offline_fraction: kept apart
        space, actions = buffer.observation_space, buffer.action_space
        offline = transitions_buffer(path, space, actions, buffer.device, buffer.n_envs, true_grid)
        buffer.attach_offline(offline)
        n = offline.size() * offline.n_envs
    else:
        n = fill_replay_buffer(buffer, path, true_grid)
    print(f"[train] warm start: actor loaded, {n} transitions in the replay buffer", flush=True)
    fit_critic(model, profile.warm_start.critic_warmup_steps)


def critic_step(model: SAC, data, ent_coef: th.Tensor) -> float:  # noqa: ANN001
    """One SAC critic update on a replay batch (twin Q, entropy-regularised soft target), then
    the Polyak average of the target network; returns the loss."""
    from stable_baselines3.common.utils import polyak_update

    policy = model.policy
    with th.no_grad():
        next_actions, next_log_prob = policy.actor.action_log_prob(data.next_observations)
        next_q = th.cat(policy.critic_target(data.next_observations, next_actions), dim=1)
        next_q = th.min(next_q, dim=1, keepdim=True)[0] - ent_coef * next_log_prob.reshape(-1, 1)
        target = data.rewards + (1 - data.dones) * model.gamma * next_q
    qs = policy.critic(data.observations, data.actions)
    loss = 0.5 * sum(th.nn.functional.mse_loss(q, target) for q in qs)
    policy.critic.optimizer.zero_grad()
    loss.backward()
    policy.critic.optimizer.step()
    polyak_update(policy.critic.parameters(), policy.critic_target.parameters(), model.tau)
    return float(loss.item())


def fit_critic(model: SAC, steps: int) -> list[float]:
    """SAC's critic update (twin Q, entropy-regularised soft target, Polyak-averaged target
    network) without touching the actor or the entropy coefficient; returns the losses."""
    losses = []
    ent_coef = (
        th.exp(model.log_ent_coef.detach())
        if model.log_ent_coef is not None
        else th.tensor(float(model.ent_coef_tensor))
    )
    for _ in range(steps):
        data = model.replay_buffer.sample(model.batch_size, env=model._vec_normalize_env)
        losses.append(critic_step(model, data, ent_coef))
    return losses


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


def model_class(profile: Profile) -> type[SAC]:
    """BCRegularizedSAC when the warm start asks for a BC term while fine-tuning, else SAC."""
    ws = profile.warm_start
    return BCRegularizedSAC if ws is not None and ws.bc_weight > 0 else SAC


def privileged_critic(profile: Profile) -> bool:
    """Whether fine-tuning uses a critic on the true depth grid (`warm_start.privileged_critic`;
    a warm start implies the frozen encoder whose target that grid is)."""
    return profile.warm_start is not None and profile.warm_start.privileged_critic


def feature_columns(profile: Profile) -> tuple[list[int], list[int]]:
    """(actor, critic) columns of a privileged observation [embedding, state, true grid]: the
    actor reads [embedding, state], the critic [true grid, state]."""
    embed, n_grid = profile.pretrain.embed_dim, int(np.prod(profile.pretrain.grid))
    state = list(range(embed, embed + STATE_DIM))
    grid = list(range(embed + STATE_DIM, embed + STATE_DIM + n_grid))
    return list(range(embed)) + state, grid + state


def _new_model(profile: Profile, venv: VecEnv) -> SAC:
    if profile.pretrained and privileged_critic(profile):
        actor_columns, critic_columns = feature_columns(profile)
        policy, kwargs = (
            PrivilegedCriticPolicy,
            {
                "net_arch": list(profile.policy.net_arch),
                "actor_columns": actor_columns,
                "critic_columns": critic_columns,
            },
        )
    elif profile.pretrained:
        policy, kwargs = "MlpPolicy", {"net_arch": list(profile.policy.net_arch)}
    else:
        policy, kwargs = pixel_policy(profile)
    model = model_class(profile)(
        policy,
        venv,
        policy_kwargs=kwargs,
        seed=profile.seed,
        device=profile.device,
        verbose=0,
        **sac_kwargs(profile),
    )
    if "features_extractor_kwargs" in kwargs:  # weights now live in the state dict: save no paths
        model.policy_kwargs = pixel_policy(profile, portable=True)[1]
    return model


# --- Small file helpers -------------------------------------------------------------------


def _save_atomic(model: SAC, path: Path) -> None:
    with atomic_path(path) as tmp:  # tmp ends in .zip: SB3 appends nothing
        model.save(tmp)


EVAL_COLUMNS = ("step", "time", "success_rate", "collision_rate", "mean_steps", "mean_return")


def read_eval_csv(path: Path) -> list[dict]:
    """Rows of eval.csv as dicts of floats (empty when absent)."""
    if not path.is_file():
        return []
    with path.open() as f:
        rows = [{k: float(v) for k, v in row.items()} for row in csv.DictReader(f)]
    for row in rows:
        row["step"] = int(row["step"])
    return rows


def _write_eval_csv(path: Path, rows: list[dict]) -> None:
    text = io.StringIO()
    writer = csv.DictWriter(text, fieldnames=EVAL_COLUMNS)
    writer.writeheader()
    writer.writerows(rows)
    write_atomic(path, text.getvalue())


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
