"""Imitation with a perfect depth grid: separates perception from imitation.

The cpu warm start (`mavca.imitation`) with one change: the actor reads the TRUE proximity
grid of the frame (`pretrain.depth_targets` of the ground-truth depth, 9 x 16, 1 - d / 20 m)
instead of the encoder's output. Same MLP (256-128-64 ReLU, tanh), demonstrations (the
profile's 30 k perturbed expert steps, v_d ~ U(2, 3.5); `--demo-steps`) and DAgger (5 rounds of
the profile's 15 k steps, `--dagger-steps`, with its beta 0.2); after each fit, one noisy trial
on each of the 10 held-out training-like corridors at 2 m/s. What this gives is the ceiling of
the cpu route with a perfect encoder.

`--frames K` gives the actor the last K grids (the oldest repeated at an episode's start): does
memory of what has left the view help? `--temperature` / `--rollouts` / `--reach` /
`--clearance-gain` / `--path-gain` / `--path-room` / `--room-from-obstacles` pick the expert
(default: the cpu profile's). `--worlds N` flies the last round's actor on held_out_check.py's N
further held-out corridors at each evaluation speed, one noisy trial each.

    python benchmarks/privileged_grid.py [--grid 9 16] [--rounds 5] [--frames 1] [--worlds 0]
        [--seed 0] [--student-aware SCALE] [--near-weight K] [--crash-weight W]
        [--demo-steps 30000] [--dagger-steps 15000] [--epochs 15] [--widths 256 128 64]

`--student-aware SCALE` labels the actor's DAgger steps with `Expert.act(obs, info,
near=action, near_scale=SCALE)`:
among candidates that score alike the label leans to the way round the actor already takes,
so that the labels of similar views do not average two ways round an obstacle.

`--near-weight K` weighs each label of every fit by 1 + K * the nearest proximity of its true
grid (as `warm_start.bc_near_weight` in the route); `--crash-weight W` weighs by W the labels of
the actor's last CRASH_STEPS (2 s) before each of its DAgger collisions.

`--epochs` / `--widths` change the behaviour-cloning fit (the profile's 15 epochs; the paper's
256-128-64 heads): is the actor too small, or under-fitted? Each round goes on fitting the last
round's actor, as the route does; `--fresh` refits a new one every round, as this script did
before (its earlier numbers in the README).
"""

from __future__ import annotations

import argparse
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np
import torch as th
from expert_check import add_expert_arguments, expert_arguments  # benchmarks/, beside this
from held_out_check import FIRST_SEED as FURTHER_SEED  # benchmarks/, beside this script

from mavca import paper
from mavca.envs import TeleopEnv
from mavca.expert import Expert
from mavca.imitation import weighted_mse
from mavca.pretrain import depth_targets
from mavca.profiles import load_profile
from mavca.worlds import make_world

CPU = load_profile("cpu")  # image size, depth range and demonstration noise of the cpu route
IMAGE_SIZE, DEPTH_MAX = tuple(CPU.env.image_size), CPU.pretrain.depth_max
CRASH_STEPS = 10  # 2 s at 5 Hz: the steps before a collision that --crash-weight weighs
SPEEDS, NOISE_STD, NOISE_RHO = (
    CPU.warm_start.speeds,
    CPU.warm_start.noise_std,
    CPU.warm_start.noise_rho,
)


class Features:
    """concat(the last `frames` true grids, newest first; state) of one episode."""

    def __init__(self, grid: tuple[int, int], frames: int) -> None:
        self.grid, self.frames = grid, frames
        self.past: list[np.ndarray] = []

    def __call__(self, obs: dict) -> np.ndarray:
        g = depth_targets(obs["depth"][None], self.grid, DEPTH_MAX)[0].ravel()
        self.past = ([g] + self.past)[: self.frames]
        stack = self.past + [self.past[-1]] * (self.frames - len(self.past))
        return np.concatenate([*stack, obs["state"]]).astype(np.float32)


def mlp(n_in: int, widths: tuple[int, ...] = (256, 128, 64)) -> th.nn.Module:
    layers, n = [], n_in
    for width in widths:
        layers += [th.nn.Linear(n, width), th.nn.ReLU()]
        n = width
    return th.nn.Sequential(*layers, th.nn.Linear(n, 3), th.nn.Tanh())


def actor_from_state(state: dict) -> th.nn.Module:
    """The MLP whose weights `state` holds (its input and hidden widths read off the weights)."""
    weights = [w for name, w in state.items() if name.endswith("weight")]
    actor = mlp(weights[0].shape[1], tuple(w.shape[0] for w in weights[:-1]))
    actor.load_state_dict(state)
    return actor.eval()


def collect(args: tuple) -> tuple[np.ndarray, np.ndarray, int, int, np.ndarray]:
    """(features, expert labels, episodes, successes, crash flags) of n steps; the expert flies
    (AR(1) perturbed like the profile's demonstrations) when no actor is given, else with
    p = beta. A step's crash flag: it is one of the last CRASH_STEPS of an episode the actor
    flew into a collision."""
    seed, n, grid, frames, expert_args, actor_state, beta, student_aware = args
    th.set_num_threads(1)
    rng, expert = np.random.default_rng(seed), Expert(**expert_args)
    actor = None
    if actor_state is not None:
        actor = actor_from_state(actor_state)
    xs, ys, crash, episodes, successes = [], [], [], 0, 0
    while len(ys) < n:
        env = TeleopEnv(v_d=float(rng.uniform(*SPEEDS)), image_size=IMAGE_SIZE, with_depth=True)
        obs, info = env.reset(seed=int(rng.integers(2**31)))
        expert.reset(info["world"])
        features = Features(grid, frames)
        by_expert = actor is None or rng.random() < beta
        first = len(ys)
        std, noise, done = rng.uniform(*NOISE_STD), np.zeros(3), False
        while not done and len(ys) < n:
            f = features(obs)
            if by_expert:
                label = expert.act(obs, info)
                noise = NOISE_RHO * noise + np.sqrt(1 - NOISE_RHO**2) * rng.normal(0, std, 3)
                action = np.clip(label + noise, -1, 1)
            else:
                with th.no_grad():
                    action = actor(th.as_tensor(f[None]))[0].numpy()
                near = action[1:] if student_aware > 0 else None
                label = expert.act(obs, info, near=near, near_scale=student_aware)
            xs.append(f)
            ys.append(label)
            obs, _, terminated, truncated, info = env.step(action)
            done = terminated or truncated
        episodes += 1
        successes += int(done and not terminated)
        flags = np.zeros(len(ys) - first, bool)
        if terminated and not by_expert and info.get("collision", False):
            flags[-CRASH_STEPS:] = True
        crash.append(flags)
        env.close()
    return np.array(xs), np.array(ys, dtype=np.float32), episodes, successes, np.concatenate(crash)


def collect_parallel(
    n: int, seed: int, common: tuple, actor_state=None, beta: float = 1.0, student_aware=0.0
):  # noqa: ANN001, ANN201
    """`common`: (grid, frames, expert's arguments)."""
    jobs = [(seed * 10 + i, n // 2, *common, actor_state, beta, student_aware) for i in range(2)]
    with ProcessPoolExecutor(2) as pool:
        parts = list(pool.map(collect, jobs))
    x, y, crash = (np.concatenate([p[k] for p in parts]) for k in (0, 1, 4))
    return x, y, sum(p[2] for p in parts), sum(p[3] for p in parts), crash


def fit(
    x: np.ndarray,
    y: np.ndarray,
    seed: int,
    epochs: int = 15,
    widths: tuple[int, ...] = (256, 128, 64),
    actor: th.nn.Module | None = None,
    weight: np.ndarray | None = None,
) -> tuple[th.nn.Module, float]:
    """MSE on the expert's labels, Adam 1e-3, batch 256, as `imitation.fit_actor`: continues
    `actor` (the route goes on fitting one actor round after round) or starts a fresh one;
    `weight`, one per sample, weighs each sample's squared error (a minibatch's loss is its
    weighted mean). Returns (actor, mean unweighted loss of the last epoch)."""
    th.manual_seed(seed)
    model = mlp(x.shape[1], widths) if actor is None else actor.train()
    xt, yt = th.as_tensor(x), th.as_tensor(y)
    wt = None if weight is None else th.as_tensor(weight, dtype=th.float32)
    opt = th.optim.Adam(model.parameters(), lr=1e-3)
    for _ in range(epochs):
        order, total = th.randperm(len(xt)), 0.0
        for k in range(0, len(xt), 256):
            idx = order[k : k + 256]
            out = model(xt[idx])
            mse = th.nn.functional.mse_loss(out, yt[idx])
            loss = mse if wt is None else weighted_mse(out, yt[idx], wt[idx])
            opt.zero_grad()
            loss.backward()
            opt.step()
            total += mse.item() * len(idx)
    return model.eval(), total / len(xt)


def held_out_trial(args: tuple) -> tuple[bool, float]:
    """One noisy trial (trial seed k) on held-out corridor `first_seed + k` at v_d."""
    state, k, grid, frames, first_seed, v_d = args
    th.set_num_threads(1)
    actor = actor_from_state(state)
    world = make_world("train", rng=np.random.default_rng(first_seed + k))
    env = TeleopEnv(world=world, v_d=v_d, image_size=IMAGE_SIZE, with_depth=True)
    obs, info = env.reset(seed=k)
    features, done, terminated = Features(grid, frames), False, False
    while not done:
        with th.no_grad():
            action = actor(th.as_tensor(features(obs)[None]))[0].numpy()
        obs, _, terminated, truncated, info = env.step(action)
        done = terminated or truncated
    env.close()
    return not terminated, float(info["position"][0])


def held_out(
    actor: th.nn.Module,
    grid: tuple,
    frames: int,
    n: int = 10,
    first_seed: int = 10**6,
    v_d: float = 2.0,
) -> tuple[int, list[int]]:
    """Successes and x reached on n held-out corridors (default: training's 10, at 2 m/s)."""
    state = actor.state_dict()
    jobs = [(state, k, grid, frames, first_seed, v_d) for k in range(n)]
    with ProcessPoolExecutor(2) as pool:
        runs = list(pool.map(held_out_trial, jobs))
    return sum(ok for ok, _ in runs), [round(x) for _, x in runs]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--grid", type=int, nargs=2, default=[9, 16])
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--frames", type=int, default=1, help="grids the actor sees")
    ws = CPU.warm_start
    add_expert_arguments(parser)
    parser.add_argument("--worlds", type=int, default=0, help="further held-out corridors")
    parser.add_argument("--demo-steps", type=int, default=ws.demo_steps)
    parser.add_argument("--dagger-steps", type=int, default=ws.dagger_steps)
    parser.add_argument("--epochs", type=int, default=ws.bc_epochs, help="BC epochs per fit")
    parser.add_argument(
        "--widths", type=int, nargs="+", default=[256, 128, 64], help="the actor's hidden layers"
    )
    parser.add_argument(
        "--fresh", action="store_true", help="refit a fresh actor every round (before)"
    )
    parser.add_argument(
        "--seed", type=int, default=0, help="another run of the route (0: the README's numbers)"
    )
    parser.add_argument(
        "--student-aware",
        type=float,
        default=0.0,
        metavar="SCALE",
        help="DAgger labels lean to the actor's own way round, at this near_scale (0: off)",
    )
    parser.add_argument(
        "--near-weight",
        type=float,
        default=0.0,
        metavar="K",
        help="weigh each label by 1 + K * the nearest proximity of its true grid (0: off)",
    )
    parser.add_argument(
        "--crash-weight",
        type=float,
        default=1.0,
        metavar="W",
        help="weigh the labels of the actor's last CRASH_STEPS before a collision by W",
    )
    args = parser.parse_args()
    if args.frames < 1:
        raise ValueError(f"--frames must be >= 1, got {args.frames}")
    grid, frames, t0 = tuple(args.grid), args.frames, time.time()
    common = (grid, frames, expert_arguments(args))
    base = 1000 * args.seed  # collection and fit seeds of run 0 are 0..rounds
    x, y, episodes, wins, crash = collect_parallel(args.demo_steps, base, common)
    print(f"demonstrations: {len(y)} steps, {wins}/{episodes} episodes succeeded", flush=True)
    actor = None
    for r in range(args.rounds + 1):
        if actor is not None:
            state = {k: v.clone() for k, v in actor.state_dict().items()}
            xn, yn, episodes, wins, crashn = collect_parallel(
                args.dagger_steps,
                base + r,
                common,
                state,
                beta=ws.beta,
                student_aware=args.student_aware,
            )
            x, y = np.concatenate([x, xn]), np.concatenate([y, yn])
            crash = np.concatenate([crash, crashn])
        previous = None if args.fresh else actor
        weight = None
        if args.near_weight > 0 or args.crash_weight != 1.0:
            nearest = x[:, : grid[0] * grid[1]].max(axis=1)  # the newest grid's nearest cell
            weight = (1 + args.near_weight * nearest) * np.where(crash, args.crash_weight, 1.0)
        actor, loss = fit(x, y, base + r, args.epochs, tuple(args.widths), previous, weight)
        sr, reached = held_out(actor, grid, frames)
        print(
            f"round {r}: {len(y)} labels ({int(crash.sum())} before a crash), BC loss "
            f"{loss:.4f}, held-out SR {sr}/10 at 2 m/s, "
            f"x reached {reached} "
            f"({time.time() - t0:.0f} s)",
            flush=True,
        )
    for v_d in paper.EVAL_SPEEDS if args.worlds else ():
        sr, _ = held_out(actor, grid, frames, args.worlds, FURTHER_SEED, v_d)
        print(f"further held-out at {v_d} m/s: {sr}/{args.worlds}", flush=True)


if __name__ == "__main__":
    main()
