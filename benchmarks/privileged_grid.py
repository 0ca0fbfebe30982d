"""Imitation with a perfect depth grid: separates perception from imitation.

The cpu warm start (`mavca.imitation`) with one change: the actor reads the TRUE proximity
grid of the frame (`pretrain.depth_targets` of the ground-truth depth, 9 x 16, 1 - d / 20 m)
instead of the encoder's output. Same MLP (256-128-64 ReLU, tanh), demonstrations (30 k
perturbed expert steps, v_d ~ U(2, 3.5)) and DAgger (5 rounds of 15 k steps, beta 0.2); after
each fit, one noisy trial on each of the 10 held-out training-like corridors at 2 m/s. What
this gives is the ceiling of the cpu route with a perfect encoder.

    python benchmarks/privileged_grid.py [--grid 9 16] [--rounds 5]
"""

from __future__ import annotations

import argparse
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np
import torch as th

from mavca.envs import TeleopEnv
from mavca.expert import Expert
from mavca.pretrain import depth_targets
from mavca.vecenv import held_out_worlds

IMAGE_SIZE, DEPTH_MAX, NOISE_RHO = (36, 64), 20.0, 0.8


def features(obs: dict, grid: tuple[int, int]) -> np.ndarray:
    g = depth_targets(obs["depth"][None], grid, DEPTH_MAX)[0].ravel()
    return np.concatenate([g, obs["state"]]).astype(np.float32)


def mlp(n_in: int) -> th.nn.Module:
    layers, n = [], n_in
    for width in (256, 128, 64):
        layers += [th.nn.Linear(n, width), th.nn.ReLU()]
        n = width
    return th.nn.Sequential(*layers, th.nn.Linear(n, 3), th.nn.Tanh())


def collect(args: tuple) -> tuple[np.ndarray, np.ndarray, int, int]:
    """(features, expert labels, episodes, successes) of n steps; the expert flies (AR(1)
    perturbed, std ~ U(0, 0.6)) when no actor is given, else with probability beta."""
    seed, n, grid, actor_state, beta = args
    th.set_num_threads(1)
    rng, expert = np.random.default_rng(seed), Expert()
    actor = None
    if actor_state is not None:
        actor = mlp(grid[0] * grid[1] + 12)
        actor.load_state_dict(actor_state)
        actor.eval()
    xs, ys, episodes, successes = [], [], 0, 0
    while len(ys) < n:
        env = TeleopEnv(v_d=float(rng.uniform(2.0, 3.5)), image_size=IMAGE_SIZE, with_depth=True)
        obs, info = env.reset(seed=int(rng.integers(2**31)))
        expert.reset(info["world"])
        by_expert = actor is None or rng.random() < beta
        std, noise, done = rng.uniform(0.0, 0.6), np.zeros(3), False
        while not done and len(ys) < n:
            f, label = features(obs, grid), expert.act(obs, info)
            if by_expert:
                noise = NOISE_RHO * noise + np.sqrt(1 - NOISE_RHO**2) * rng.normal(0, std, 3)
                action = np.clip(label + noise, -1, 1)
            else:
                with th.no_grad():
                    action = actor(th.as_tensor(f[None]))[0].numpy()
            xs.append(f)
            ys.append(label)
            obs, _, terminated, truncated, info = env.step(action)
            done = terminated or truncated
        episodes += 1
        successes += int(done and not terminated)
        env.close()
    return np.array(xs), np.array(ys, dtype=np.float32), episodes, successes


def collect_parallel(n: int, seed: int, grid: tuple, actor_state=None, beta: float = 1.0):  # noqa: ANN001, ANN201
    with ProcessPoolExecutor(2) as pool:
        parts = list(
            pool.map(collect, [(seed * 10 + i, n // 2, grid, actor_state, beta) for i in range(2)])
        )
    x, y = (np.concatenate([p[k] for p in parts]) for k in (0, 1))
    return x, y, sum(p[2] for p in parts), sum(p[3] for p in parts)


def fit(x: np.ndarray, y: np.ndarray, seed: int, epochs: int = 15) -> th.nn.Module:
    """MSE on the expert's labels, Adam 1e-3, batch 256 (as `imitation.fit_actor`)."""
    th.manual_seed(seed)
    model, xt, yt = mlp(x.shape[1]), th.as_tensor(x), th.as_tensor(y)
    opt = th.optim.Adam(model.parameters(), lr=1e-3)
    for _ in range(epochs):
        order = th.randperm(len(xt))
        for k in range(0, len(xt), 256):
            idx = order[k : k + 256]
            loss = th.nn.functional.mse_loss(model(xt[idx]), yt[idx])
            opt.zero_grad()
            loss.backward()
            opt.step()
    return model.eval()


def held_out_trial(args: tuple) -> tuple[bool, float]:
    state, k, grid = args
    th.set_num_threads(1)
    actor = mlp(grid[0] * grid[1] + 12)
    actor.load_state_dict(state)
    world = held_out_worlds(1, 10**6 + k)[0]  # the k-th of training's 10 held-out corridors
    env = TeleopEnv(world=world, image_size=IMAGE_SIZE, with_depth=True)
    obs, info = env.reset(seed=k)
    done = terminated = False
    while not done:
        with th.no_grad():
            action = actor(th.as_tensor(features(obs, grid)[None]))[0].numpy()
        obs, _, terminated, truncated, info = env.step(action)
        done = terminated or truncated
    env.close()
    return not terminated, float(info["position"][0])


def held_out(actor: th.nn.Module, grid: tuple) -> tuple[int, list[int]]:
    state = actor.state_dict()
    with ProcessPoolExecutor(2) as pool:
        runs = list(pool.map(held_out_trial, [(state, k, grid) for k in range(10)]))
    return sum(ok for ok, _ in runs), [round(x) for _, x in runs]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--grid", type=int, nargs=2, default=[9, 16])
    parser.add_argument("--rounds", type=int, default=5)
    args = parser.parse_args()
    grid, t0 = tuple(args.grid), time.time()
    x, y, episodes, wins = collect_parallel(30_000, 0, grid)
    print(f"demonstrations: {len(y)} steps, {wins}/{episodes} episodes succeeded", flush=True)
    actor = None
    for r in range(args.rounds + 1):
        if actor is not None:
            state = {k: v.clone() for k, v in actor.state_dict().items()}
            xn, yn, episodes, wins = collect_parallel(15_000, r, grid, state, beta=0.2)
            x, y = np.concatenate([x, xn]), np.concatenate([y, yn])
        actor = fit(x, y, seed=r)
        sr, reached = held_out(actor, grid)
        print(
            f"round {r}: {len(y)} labels, held-out SR {sr}/10 at 2 m/s, x reached {reached} "
            f"({time.time() - t0:.0f} s)",
            flush=True,
        )


if __name__ == "__main__":
    main()
