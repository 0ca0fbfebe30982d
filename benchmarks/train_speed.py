"""Training speed per profile: env (collection) time vs gradient-step time.

    python benchmarks/train_speed.py [--profiles smoke cpu] [--env-steps 500] [--grad-steps 50]
    python benchmarks/train_speed.py --profiles paper --env-steps 20 --grad-steps 2   # slow on CPU

For each profile it builds the training envs and the SAC model exactly as `mavca.train` does
(for "pretrained" with an untrained encoder of the same architecture: speed does not depend on
the weights), then times
  - collection: SB3's own loop (policy inference + env steps + resets + buffer writes), with
    learning disabled, in ms per transition;
  - one gradient step at the profile's batch size, in ms;
and predicts the training throughput from the profile's update-to-data ratio
gradient_steps / (train_freq * n_envs). The replay buffer is shrunk to what the run needs.
"""

from __future__ import annotations

import argparse
import time

import torch as th

from mavca import train as T
from mavca.policy import DepthEncoder
from mavca.profiles import PROFILE_NAMES, load_profile, with_changes
from mavca.vecenv import EncodeObservations, make_vec_env


def measure(name: str, env_steps: int, grad_steps: int) -> dict:
    """Time collection and gradient steps for one profile; return the numbers."""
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
        pre = profile.pretrain
        encoder = DepthEncoder(
            profile.env.image_size, pre.grid, pre.channels, pre.kernels, pre.strides, pre.embed_dim
        )
        venv = EncodeObservations(venv, encoder)
    model = T._new_model(profile, venv)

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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--profiles", nargs="+", default=["smoke", "cpu"], choices=PROFILE_NAMES)
    parser.add_argument("--env-steps", type=int, default=500, help="timed transitions")
    parser.add_argument("--grad-steps", type=int, default=50, help="timed gradient steps")
    args = parser.parse_args()
    rows = [measure(p, args.env_steps, args.grad_steps) for p in args.profiles]
    keys = list(rows[0])
    print("| " + " | ".join(keys) + " |")
    print("|" + "---|" * len(keys))
    for row in rows:
        cells = [f"{v:.3g}" if isinstance(v, float) else str(v) for v in row.values()]
        print("| " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
