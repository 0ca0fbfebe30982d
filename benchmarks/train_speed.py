"""Training speed: where the wall time of a short SAC run goes, and per-profile estimates.

    python benchmarks/train_speed.py [--profile cpu] [--steps 4000] [--learning-starts 1000]
    python benchmarks/train_speed.py --estimate [--profiles smoke cpu] [--env-steps 500]
    python benchmarks/train_speed.py --estimate --profiles paper --env-steps 20 --grad-steps 2

Default (a run): the profile's envs and SAC model, built as `mavca.train` builds them (for
"pretrained" with an untrained encoder of the same architecture: speed does not depend on the
weights), learn for --steps env steps, with learning_starts lowered to --learning-starts so that
a short run reaches the learning phase (nothing else changes; no held-out evaluation and no
checkpoints). It reports env steps/s over the run and over its learning phase, a digest of the
learned weights (equal digests: the same thing was learned), and the share of the main
process's wall time in
  - resets and env steps: the time the main process waits for the env workers, split in the
    ratio of the workers' own reset and step time (IPC and worker imbalance are split with it);
  - encoder inference (the frozen encoder, in the main process), policy inference (SB3's
    `predict` while learning; before learning_starts actions are random), gradient steps;
  - other: SB3's loop, replay-buffer writes, Monitor.

--estimate (the older mode): collection alone with learning disabled, ms per transition, and
one gradient step at the profile's batch size; the throughput predicted from the profile's
update-to-data ratio gradient_steps / (train_freq * n_envs).
"""

from __future__ import annotations

import argparse
import functools
import hashlib
import time
from collections import defaultdict

import gymnasium as gym
import torch as th
from stable_baselines3 import SAC
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecEnv
from timing import wrap_timer  # benchmarks/timing.py, beside this script

from mavca.pretrain import build_encoder
from mavca.profiles import PROFILE_NAMES, Profile, load_profile, with_changes
from mavca.sac import new_model
from mavca.vecenv import EncodeObservations, make_vec_env

SHARES = ("resets", "env steps", "encoder", "policy", "gradient", "other")


class TimedEnv(gym.Wrapper):
    """Measures its own reset and step time; reports both in the next step's info."""

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        self._pending_reset = 0.0

    def reset(self, **kwargs):  # noqa: ANN003, ANN201
        t0 = time.perf_counter()
        out = self.env.reset(**kwargs)
        self._pending_reset += time.perf_counter() - t0
        return out

    def step(self, action):  # noqa: ANN001, ANN201
        t0 = time.perf_counter()
        obs, reward, terminated, truncated, info = self.env.step(action)
        info["bench_step_s"] = time.perf_counter() - t0
        info["bench_reset_s"], self._pending_reset = self._pending_reset, 0.0
        return obs, reward, terminated, truncated, info


def timed_env(env_id: str, kwargs: dict) -> gym.Env:
    """`mavca.vecenv.make_env` with the timing wrapper inside the Monitor."""
    return Monitor(TimedEnv(gym.make(env_id, **kwargs)))


def timed_vec_env(profile: Profile, env_fn=timed_env) -> VecEnv:  # noqa: ANN001
    """`mavca.vecenv.make_vec_env`, with timed envs."""
    n = profile.env.n_envs
    fns = [functools.partial(env_fn, profile.env.id, profile.env.gym_kwargs()) for _ in range(n)]
    if n > 1 and profile.env.vec_env == "subproc":
        return SubprocVecEnv(fns)
    return DummyVecEnv(fns)


def run(name: str, steps: int, learning_starts: int, env_fn=timed_env) -> dict:  # noqa: ANN001
    """A short SAC run of a profile; env steps/s and the share of wall time per activity."""
    profile = load_profile(name)
    th.set_num_threads(profile.torch_threads)
    profile = with_changes(profile, sac={"learning_starts": learning_starts})
    inner = timed_vec_env(profile, env_fn)
    venv: VecEnv = inner
    totals: dict[str, float] = defaultdict(float)
    worker = {"reset": 0.0, "step": 0.0, "episodes": 0}
    original_wait = inner.step_wait

    def step_wait():  # noqa: ANN202
        t0 = time.perf_counter()
        obs, rewards, dones, infos = original_wait()
        totals["env wait"] += time.perf_counter() - t0
        for info in infos:
            worker["reset"] += info.get("bench_reset_s", 0.0)
            worker["step"] += info.get("bench_step_s", 0.0)
            worker["episodes"] += "episode" in info
        return obs, rewards, dones, infos

    inner.step_wait = step_wait
    if profile.pretrained:
        th.manual_seed(profile.seed)  # the same untrained encoder in every run
        venv = EncodeObservations(inner, build_encoder(profile))
        wrap_timer(venv, "encode", totals, "encoder")
    model = new_model(profile, venv)
    wrap_timer(model, "predict", totals, "policy")
    wrap_timer(model, "train", totals, "gradient")
    learning_at: list[float] = []

    class _Marker(BaseCallback):
        def _on_step(self) -> bool:
            if not learning_at and self.num_timesteps >= learning_starts:
                learning_at.append(time.perf_counter())
            return True

    t0 = time.perf_counter()
    model.learn(steps, callback=_Marker())
    wall = time.perf_counter() - t0
    venv.close()
    busy = worker["reset"] + worker["step"]
    wait = totals["env wait"]
    shares = {
        "resets": wait * worker["reset"] / busy,
        "env steps": wait * worker["step"] / busy,
        "encoder": totals["encoder"],
        "policy": totals["policy"],
        "gradient": totals["gradient"],
    }
    shares["other"] = wall - sum(shares.values())
    learn_steps = model.num_timesteps - learning_starts
    return {
        "profile": name,
        "n_envs": profile.env.n_envs,
        "steps": model.num_timesteps,
        "episodes": worker["episodes"],
        "wall_s": wall,
        "steps/s": model.num_timesteps / wall,
        "learning steps/s": learn_steps / (t0 + wall - learning_at[0]) if learning_at else 0.0,
        **{f"{k} share": v / wall for k, v in shares.items()},
        "reset ms (worker)": 1e3 * worker["reset"] / max(worker["episodes"], 1),
        "env step ms (worker)": 1e3 * worker["step"] / model.num_timesteps,
        "weights": _fingerprint(model),
    }


def _fingerprint(model: SAC) -> str:
    """A digest of the learned weights: two runs that learned the same thing give the same one."""
    digest = hashlib.sha256()
    for tensor in model.policy.state_dict().values():
        digest.update(tensor.detach().cpu().numpy().tobytes())
    return digest.hexdigest()[:12]


def estimate(name: str, env_steps: int, grad_steps: int) -> dict:
    """Time collection and gradient steps for one profile separately; predict the throughput."""
    profile = load_profile(name)
    th.set_num_threads(profile.torch_threads)
    n_envs = profile.env.n_envs
    buffer_size = max(env_steps + n_envs, profile.sac.batch_size) + n_envs
    profile = with_changes(  # learning_starts: collection only
        profile, sac={"buffer_size": buffer_size, "learning_starts": 10**9}
    )
    s = profile.sac

    venv = make_vec_env(profile)
    if profile.pretrained:
        venv = EncodeObservations(venv, build_encoder(profile))
    model = new_model(profile, venv)

    model.learn(n_envs * 2)  # warm-up: first resets, worker start-up
    t0 = time.perf_counter()
    model.learn(env_steps, reset_num_timesteps=False)
    collect_s = (time.perf_counter() - t0) / env_steps
    model.train(1, batch_size=s.batch_size)  # warm-up
    t0 = time.perf_counter()
    model.train(grad_steps, batch_size=s.batch_size)
    grad_s = (time.perf_counter() - t0) / grad_steps
    venv.close()

    updates_per_transition = s.gradient_steps / (s.train_freq * n_envs)
    per_step = collect_s + updates_per_transition * grad_s
    return {
        "profile": name,
        "n_envs": n_envs,
        "batch": s.batch_size,
        "updates/step": updates_per_transition,
        "collect ms/step": 1e3 * collect_s,
        "grad ms/update": 1e3 * grad_s,
        "steps/s": 1.0 / per_step,
        "grad share": updates_per_transition * grad_s / per_step,
        "hours for total_steps": profile.total_steps * per_step / 3600,
    }


def print_table(rows: list[dict]) -> None:
    keys = list(rows[0])
    print("| " + " | ".join(keys) + " |")
    print("|" + "---|" * len(keys))
    for row in rows:
        cells = [f"{v:.3g}" if isinstance(v, float) else str(v) for v in row.values()]
        print("| " + " | ".join(cells) + " |")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--profile", default="cpu", choices=PROFILE_NAMES, help="run mode")
    parser.add_argument("--steps", type=int, default=4000, help="run mode: env steps")
    parser.add_argument("--learning-starts", type=int, default=1000, help="run mode")
    parser.add_argument("--estimate", action="store_true", help="the per-profile estimate")
    parser.add_argument("--profiles", nargs="+", default=["smoke", "cpu"], choices=PROFILE_NAMES)
    parser.add_argument("--env-steps", type=int, default=500, help="estimate: transitions")
    parser.add_argument("--grad-steps", type=int, default=50, help="estimate: gradient steps")
    args = parser.parse_args()
    if args.estimate:
        print_table([estimate(p, args.env_steps, args.grad_steps) for p in args.profiles])
    else:
        print_table([run(args.profile, args.steps, args.learning_starts)])


if __name__ == "__main__":
    main()
