"""The held-out evaluation during training: every `eval.freq` steps one deterministic
episode per held-out training-like corridor (never TL1-TL4), logged, appended to eval.csv, and
the best model so far kept as checkpoints/best_model.zip. `fly_true_grid` flies a student's
actor on the exact depth grid instead of its encoder's."""

from __future__ import annotations

import csv
import io
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch as th
from stable_baselines3 import SAC
from stable_baselines3.common.callbacks import BaseCallback

from mavca import metrics
from mavca.atomic import write_atomic
from mavca.checkpoints import save_atomic
from mavca.policy import DepthEncoder
from mavca.profiles import Profile
from mavca.vecenv import encode_batch, held_out_worlds
from mavca.worlds import World

MAVCA_ENV = "mavca/Teleop-v0"
EVAL_COLUMNS = ("step", "time", "success_rate", "collision_rate", "mean_steps", "mean_return")


class Controller:
    """obs dict -> deterministic action, for either kind of trained model."""

    def __init__(self, model: SAC, encoder: DepthEncoder | None = None) -> None:
        self.model, self.encoder = model, encoder

    def __call__(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        if self.encoder is not None:
            obs = encode_batch(self.encoder, obs["image"][None], obs["state"][None])[0]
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


def fly_true_grid(
    model: SAC,
    worlds: list[World],
    v_d: float,
    first_trial_seed: int = 0,
    errors: bool = False,
) -> dict:
    """A student's actor on `mavca/TeleopGrid-v0` instead of through its encoder: the exact
    proximity grid takes the place of the encoder's prediction (both are concat(grid, state)
    to the actor), so the gap to the rendered flight is what perception costs. One noisy trial
    per world (trial seed first_trial_seed + k), deterministic actions tanh(mu), all worlds
    flown in lockstep: success rate and mean x reached; with `errors`, also "e_p": per world,
    the (steps, 3) position errors p - p_r after each step, as `evaluation.fly_trial`'s."""
    from mavca.gridenv import TeleopGridEnv

    actor = model.policy.actor
    envs = [TeleopGridEnv(world=w, v_d=v_d) for w in worlds]
    obs = [e.reset(seed=first_trial_seed + k)[0] for k, e in enumerate(envs)]
    live, ok = list(range(len(envs))), np.zeros(len(envs), bool)
    trace: list[list[np.ndarray]] = [[] for _ in envs]
    while live:
        grids = np.stack([obs[i]["grid"].reshape(-1) for i in live])
        states = np.stack([obs[i]["state"] for i in live])
        with th.no_grad():
            x = th.as_tensor(np.concatenate([grids, states], axis=1))
            actions = th.tanh(actor.mu(actor.latent_pi(x))).numpy()
        still = []
        for i, a in zip(live, actions, strict=True):
            obs[i], _, terminated, truncated, info = envs[i].step(a)
            if errors:
                trace[i].append(envs[i].state.p - envs[i].reference)
            if terminated or truncated:
                ok[i] = bool(metrics.success(info))
            else:
                still.append(i)
        live = still
    out = {
        "success_rate": float(ok.mean()),
        "mean_x": float(np.mean([e.state.p[0] for e in envs])),
    }
    if errors:
        out["e_p"] = [np.array(t) for t in trace]
    return out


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
            save_atomic(self.model, self.out_dir / "checkpoints" / "best_model.zip")
        _write_eval_csv(self.out_dir / "eval.csv", [*rows, row])
        return row

    def _on_training_end(self) -> None:
        for env in self.envs or []:
            env.close()
        self.envs = None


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
