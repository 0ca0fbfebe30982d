"""How well a policy's frozen encoder sees on the frames the policy itself flies into.

The encoder is fitted on the expert's demonstrations. Here both the expert (the cpu profile's
warm-start settings) and the policy fly `--worlds` held-out corridors of `held_out_check.py` at
2 m/s, one noisy trial each; on every frame the encoder's predicted proximity grid is compared with
the true one (`pretrain.depth_targets` of the ground-truth depth): R^2 over all frames (1 - MSE
/ the per-cell variance, as `pretrain.fit_depth_encoder` reports it), and the MSE and the
largest proximity of the grid (true, predicted) over the last 2 s before each collision, with
the error split between the cells nearer than 10 m and the others.
A much lower R^2 on the policy's frames than on the expert's would mean the encoder needs to
be fitted on the policy's own states.

    python benchmarks/encoder_shift.py [POLICY.zip] [--worlds 20]
"""

from __future__ import annotations

import argparse
from concurrent.futures import ProcessPoolExecutor

import numpy as np
import torch as th
from held_out_check import FIRST_SEED  # benchmarks/held_out_check.py, beside this script

from mavca.envs import TeleopEnv
from mavca.evaluation import load_policy, policy_image_size
from mavca.policy import to_nchw
from mavca.pretrain import depth_targets
from mavca.profiles import load_profile
from mavca.worlds import make_world

LAST_STEPS = 10  # 2 s at 5 Hz
NEAR = 0.5  # proximity above this: nearer than 10 m (depth_max 20 m)


def encoder_of(model):  # noqa: ANN001, ANN201
    """The frozen depth encoder inside a cpu-profile policy."""
    return model.policy.actor.features_extractor.encoder


def fly(args: tuple[str, int, str]) -> tuple[np.ndarray, np.ndarray, bool]:
    """(predicted grids, true grids, collided) of one noisy trial flown by `who`."""
    path, k, who = args
    th.set_num_threads(1)
    th.manual_seed(k)
    model, prof = load_policy(path), load_profile("cpu")
    pre, expert = prof.pretrain, prof.warm_start.expert()
    world = make_world("train", rng=np.random.default_rng(FIRST_SEED + k))
    env = TeleopEnv(world=world, v_d=2.0, image_size=policy_image_size(model), with_depth=True)
    obs, info = env.reset(seed=k)
    images, truths, done, terminated = [], [], False, False
    while not done:
        images.append(obs["image"])
        truths.append(obs["depth"])
        if who == "policy":
            obs_in = {"image": obs["image"], "state": obs["state"]}
            action, _ = model.predict(obs_in, deterministic=True)
        else:
            action = expert.act(obs, info)
        obs, _, terminated, truncated, info = env.step(action)
        done = terminated or truncated
    env.close()
    with th.no_grad():
        pred = encoder_of(model)(to_nchw(th.as_tensor(np.array(images)), False)).numpy()
    true = depth_targets(np.array(truths), tuple(pre.grid), pre.depth_max)
    for name, grids in (("predicted", pred), ("true", true)):
        bad = np.flatnonzero(~np.isfinite(grids.reshape(len(grids), -1)).all(1))
        if bad.size:
            raise RuntimeError(f"{who}, corridor {k}: non-finite {name} grid at steps {bad}")
    return pred.reshape(len(pred), -1), true.reshape(len(true), -1), bool(terminated)


def split_errors(pred: np.ndarray, true: np.ndarray, near: float = NEAR) -> str:
    """Squared and signed error (predicted - true proximity) of the cells nearer than `near`
    (true proximity above it) and of the others: a negative signed error on near cells is an
    obstacle seen farther away than it is."""
    parts = []
    for name, mask in (("near", true > near), ("far", true <= near)):
        if mask.any():
            err = pred[mask] - true[mask]
            parts.append(
                f"{name} cells ({mask.mean():.0%}): MSE {(err**2).mean():.4f}, "
                f"signed {err.mean():+.3f}"
            )
    return ", ".join(parts)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("policy", nargs="?", default="data/models/cpu/policy.zip")
    parser.add_argument("--worlds", type=int, default=20)
    args = parser.parse_args()
    for who in ("expert", "policy"):
        with ProcessPoolExecutor(2) as pool:
            runs = list(pool.map(fly, [(args.policy, k, who) for k in range(args.worlds)]))
        pred = np.concatenate([p for p, _, _ in runs])
        true = np.concatenate([t for _, t, _ in runs])
        mse = float(((pred - true) ** 2).mean())
        r2 = 1.0 - mse / float(((true - true.mean(0)) ** 2).mean())
        line = f"{who}: {len(true)} frames, R^2 {r2:.3f}, MSE {mse:.4f}"
        ends = [(p[-LAST_STEPS:], t[-LAST_STEPS:]) for p, t, hit in runs if hit]
        if ends:
            p_end = np.concatenate([p for p, _ in ends])
            t_end = np.concatenate([t for _, t in ends])
            line += (
                f"; last 2 s before its {len(ends)} collisions: MSE "
                f"{((p_end - t_end) ** 2).mean():.4f}, largest proximity true "
                f"{t_end.max(1).mean():.2f}, predicted {p_end.max(1).mean():.2f}; "
                + split_errors(p_end, t_end)
            )
        print(line, flush=True)


if __name__ == "__main__":
    main()
