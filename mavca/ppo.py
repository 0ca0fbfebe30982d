"""PPO on the depth-only vector env, warm-started from a cloned actor (CleanRL's shape).

The cloned student (`mavca.imitation`, then SAC) reads concat(proximity grid, state): the
encoder's predicted 9 x 16 grid when it flies, so its actor also reads the true grid of
`mavca/TeleopGrid-v0`, where thousands of env steps a second are cheap. Here that actor keeps
learning by PPO on the task's own reward (eq. 8), many MAVs at once, on-policy: each update
climbs the advantage of actions it actually tried, so it does not need the SAC critic's
extrapolated dQ/da (docs/experiments.md: the critic does not rank actions). The critic is
fresh and learns first on its own (`value_warmup` updates with the actor frozen), so the
first actor updates follow a value that already knows the task.

Actions: a = tanh(mu(s)) + sigma * eps, sigma a learnt per-axis constant; the env clips to
[-1, 1]. The deterministic action tanh(mu(s)) is SAC's, so the tuned actor is written back
into a copy of the SAC policy it started from (`export_sac`) and flies through the encoder
with the evaluation code unchanged.

    python -m mavca.ppo --init data/models/cpu/policy.zip --out data/ppo/run0 --steps 2000000
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import time
from pathlib import Path

import numpy as np
import torch as th
from gymnasium.vector import AutoresetMode
from torch import nn

from mavca import metrics, paper
from mavca.atomic import atomic_path, write_atomic
from mavca.gridenv import TeleopGridEnv, TeleopGridVecEnv
from mavca.vecenv import held_out_worlds
from mavca.worlds import World
from mavca.worlds.scenarios import check_training_mix

NET_ARCH = (256, 128, 64)  # the SAC heads of Fig. 2
N_INPUTS = 9 * 16 + 12  # proximity grid + state
EVAL_SPEEDS = paper.EVAL_SPEEDS
PROGRESS_COLUMNS = (
    "update", "env_steps", "seconds", "episodes", "success_rate", "mean_return", "mean_length",
    "policy_loss", "value_loss", "approx_kl", "clip_fraction", "std",
)  # fmt: skip
EVAL_COLUMNS = ("update", "env_steps", "seconds", "sr_2.0", "sr_3.0", "sr_3.5", "x_mean")


@dataclasses.dataclass
class PPOConfig:
    """Every setting of a run; saved beside its checkpoints."""

    total_steps: int = 2_000_000  # env steps (all sub-envs together)
    num_envs: int = 64
    rollout_steps: int = 64  # per sub-env and update: 4096 transitions an update
    epochs: int = 4
    minibatch: int = 1024
    learning_rate: float = 1e-4
    gamma: float = 0.99
    gae_lambda: float = 0.95
    clip: float = 0.2
    vf_coef: float = 0.5
    ent_coef: float = 0.0
    max_grad_norm: float = 0.5
    target_kl: float = 0.03  # the epochs of an update stop once the policy has moved this far
    reward_scale: float = 0.01  # eq. 8 per step is <= 1, a failure -i_max (about -450)
    init_std: float = 0.3  # exploration std of the actions at the start (action units)
    value_warmup: int = 20  # first updates train the critic only
    speeds: tuple[float, float] = (2.0, 3.5)  # v_d ~ U per episode: the evaluation's range
    refresh_every: int = 8  # episode starts per fresh corridor of the vector env's pool
    scene_mix: dict | None = None  # training scene kinds -> shares (None: furnished corridors)
    grid_noise: float = 0.0  # std of Gaussian noise on each cell's proximity (the encoder's error)
    grid_dropout: float = 0.0  # chance a cell reads farther: proximity times U(0, 1) (a miss)
    eval_every: int = 25  # updates between held-out evaluations
    eval_worlds: int = 30  # held-out training-like corridors (the cpu profile's eval rule)
    eval_first_seed: int = 2_000_000
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("total_steps", "num_envs", "rollout_steps", "epochs", "minibatch"):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < 1:
                raise ValueError(f"{name} must be a positive int, got {value!r}")
        if not 0.5 <= self.speeds[0] <= self.speeds[1] <= 3.5:
            raise ValueError(f"speeds must be (low, high) within [0.5, 3.5] m/s, got {self.speeds}")
        self.speeds = tuple(float(v) for v in self.speeds)
        check_training_mix(self.scene_mix)
        if not (0 <= self.grid_noise < 1 and 0 <= self.grid_dropout <= 1):
            raise ValueError(
                f"grid_noise must be in [0, 1) and grid_dropout in [0, 1], "
                f"got {self.grid_noise} and {self.grid_dropout}"
            )


def mlp(sizes: tuple[int, ...]) -> nn.Sequential:
    layers: list[nn.Module] = []
    for a, b in zip(sizes[:-1], sizes[1:], strict=True):
        layers += [nn.Linear(a, b), nn.ReLU()]
    return nn.Sequential(*layers)


class Agent(nn.Module):
    """Gaussian actor around tanh(mu(s)) (SAC's layout, so SAC weights load) and a value net."""

    def __init__(self, init_std: float = 0.3) -> None:
        super().__init__()
        self.latent_pi = mlp((N_INPUTS, *NET_ARCH))
        self.mu = nn.Linear(NET_ARCH[-1], 3)
        self.log_std = nn.Parameter(th.full((3,), float(np.log(init_std))))
        self.value = nn.Sequential(mlp((N_INPUTS, *NET_ARCH)), nn.Linear(NET_ARCH[-1], 1))

    def mean(self, x: th.Tensor) -> th.Tensor:
        return th.tanh(self.mu(self.latent_pi(x)))

    def dist(self, x: th.Tensor) -> th.distributions.Normal:
        return th.distributions.Normal(self.mean(x), self.log_std.exp().expand(len(x), 3))

    def load_sac_actor(self, sac_policy_path: str | Path) -> None:
        """Copy latent_pi and mu from a saved SAC policy (`mavca.evaluation.load_policy`)."""
        from mavca.evaluation import load_policy

        actor = load_policy(sac_policy_path).policy.actor
        self.latent_pi.load_state_dict(actor.latent_pi.state_dict())
        self.mu.load_state_dict(actor.mu.state_dict())


def features(obs: dict[str, np.ndarray]) -> th.Tensor:
    """concat(flattened grid, state): what the SAC actor reads after the encoder."""
    grid = np.asarray(obs["grid"], np.float32).reshape(len(obs["state"]), -1)
    return th.as_tensor(np.concatenate([grid, np.asarray(obs["state"], np.float32)], axis=1))


def perceive(x: th.Tensor, cfg: PPOConfig, gen: th.Generator) -> th.Tensor:
    """The features as an imperfect encoder might give them: the grid part (first 144) with
    Gaussian noise (grid_noise) and missed cells read farther (grid_dropout), clipped to
    [0, 1]; the state is exact. Control trained on it learns not to trust one cell."""
    if cfg.grid_noise == 0 and cfg.grid_dropout == 0:
        return x
    grid = x[:, : N_INPUTS - 12]
    noisy = grid + cfg.grid_noise * th.randn(grid.shape, generator=gen)
    missed = th.rand(grid.shape, generator=gen) < cfg.grid_dropout
    noisy = th.where(missed, grid * th.rand(grid.shape, generator=gen), noisy)
    return th.cat([noisy.clamp(0.0, 1.0), x[:, N_INPUTS - 12 :]], dim=1)


# --- held-out evaluation on the true grid --------------------------------------------------


def evaluate_grid(
    agent: Agent, worlds: list[World], v_d: float, first_trial_seed: int = 0
) -> dict[str, float]:
    """One noisy trial per world (trial seed first_trial_seed + k), deterministic actions,
    all worlds flown in lockstep: success rate and mean x reached."""
    envs = [TeleopGridEnv(world=w, v_d=v_d) for w in worlds]
    obs = [e.reset(seed=first_trial_seed + k)[0] for k, e in enumerate(envs)]
    live = list(range(len(envs)))
    ok = np.zeros(len(envs), bool)
    while live:
        batch = {k: np.stack([obs[i][k] for i in live]) for k in ("grid", "state")}
        with th.no_grad():
            actions = agent.mean(features(batch)).numpy()
        still = []
        for i, a in zip(live, actions, strict=True):
            obs[i], _, terminated, truncated, info = envs[i].step(a)
            if terminated or truncated:
                ok[i] = bool(metrics.success(info))
            else:
                still.append(i)
        live = still
    x = [e.state.p[0] for e in envs]
    return {"success_rate": float(ok.mean()), "mean_x": float(np.mean(x))}


# --- training ------------------------------------------------------------------------------


def _set_speeds(venv: TeleopGridVecEnv, index: np.ndarray, rng: np.random.Generator, lo, hi):  # noqa: ANN001
    """The next episode of each sub-env in index flies v_d ~ U(lo, hi) (read at its start)."""
    for i in index:
        venv.envs[i].apply_options({"v_d": float(rng.uniform(lo, hi))})


def train(cfg: PPOConfig, out: Path, init: str | Path | None = None, log=print) -> Path:  # noqa: ANN001
    """Run (or resume) PPO: progress.csv (per update), eval.csv (held-out SR on the true grid,
    every `eval_every` updates), checkpoint.pt (at each evaluation) and best_agent.pt go to out."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    th.manual_seed(cfg.seed)
    rng = np.random.default_rng(cfg.seed)
    agent = Agent(cfg.init_std)
    if init is not None:
        agent.load_sac_actor(init)
    optimizer = th.optim.Adam(agent.parameters(), lr=cfg.learning_rate, eps=1e-5)
    start_update, best, elapsed = 0, (-1.0, -np.inf), 0.0
    ckpt = out / "checkpoint.pt"
    resumed = ckpt.exists()
    if resumed:  # at the last evaluation, with its best so far
        state = th.load(ckpt, weights_only=False)
        agent.load_state_dict(state["agent"])
        optimizer.load_state_dict(state["optimizer"])
        start_update, best, elapsed = state["update"], tuple(state["best"]), state["seconds"]
        rng = np.random.default_rng([cfg.seed, start_update])
        th.manual_seed(cfg.seed + start_update)
        log(f"resumed at update {start_update}")
    write_atomic(out / "config.json", json.dumps(dataclasses.asdict(cfg), indent=1))

    venv = TeleopGridVecEnv(
        cfg.num_envs,
        autoreset_mode=AutoresetMode.SAME_STEP,
        refresh_every=cfg.refresh_every,
        scene_mix=cfg.scene_mix,
    )
    gen = th.Generator().manual_seed(int(rng.integers(2**31)))
    _set_speeds(venv, np.arange(cfg.num_envs), rng, *cfg.speeds)
    obs, _ = venv.reset(seed=int(rng.integers(2**31)))
    _set_speeds(venv, np.arange(cfg.num_envs), rng, *cfg.speeds)  # for each one's next episode
    eval_worlds = held_out_worlds(cfg.eval_worlds, cfg.eval_first_seed)
    n_updates = cfg.total_steps // (cfg.num_envs * cfg.rollout_steps)
    T, N = cfg.rollout_steps, cfg.num_envs
    t0 = time.perf_counter() - elapsed
    returns = np.zeros(N)
    lengths = np.zeros(N, int)

    for update in range(start_update, n_updates + 1):
        row = {"update": update, "env_steps": update * T * N}
        due = update % cfg.eval_every == 0 or update == n_updates
        if due and not (resumed and update == start_update):  # a checkpoint follows an eval
            scores = _evaluate(agent, eval_worlds)
            rank = (scores["sr_mean"], scores["x_mean"])
            if rank > best:
                best = rank
                _save_agent(agent, out / "best_agent.pt", update)
            log(
                f"update {update} steps {row['env_steps']}: held-out SR "
                + " / ".join(f"{scores[f'sr_{v}']:.2f}" for v in EVAL_SPEEDS)
            )
            scores |= row | {"seconds": time.perf_counter() - t0}
            _append_row(out / "eval.csv", scores, EVAL_COLUMNS)
            _checkpoint(ckpt, agent, optimizer, update, best, time.perf_counter() - t0)
        if update == n_updates:
            break
        # --- rollout ---
        buf_x = th.zeros(T, N, N_INPUTS)
        buf_a, buf_logp = th.zeros(T, N, 3), th.zeros(T, N)
        buf_r, buf_done, buf_v = np.zeros((T, N)), np.zeros((T, N)), th.zeros(T, N)
        ended_returns, ended_lengths, ended_ok = [], [], []
        for t in range(T):
            x = perceive(features(obs), cfg, gen)
            with th.no_grad():
                d = agent.dist(x)
                a = d.sample()
                buf_logp[t] = d.log_prob(a).sum(1)
                buf_v[t] = agent.value(x)[:, 0]
            buf_x[t], buf_a[t] = x, a
            obs, reward, terminated, truncated, infos = venv.step(a.numpy())
            returns += reward
            lengths += 1
            r = reward * cfg.reward_scale
            ended = terminated | truncated
            cut = np.flatnonzero(truncated & ~terminated)
            if len(cut):  # a time limit is not a failure: bootstrap from the last state
                last = {k: np.stack([infos["final_obs"][i][k] for i in cut]) for k in obs}
                with th.no_grad():
                    r[cut] += (
                        cfg.gamma * agent.value(perceive(features(last), cfg, gen))[:, 0].numpy()
                    )
            buf_r[t], buf_done[t] = r, ended
            for i in np.flatnonzero(ended):
                ended_returns.append(returns[i])
                ended_lengths.append(lengths[i])
                ended_ok.append(not terminated[i])
                returns[i], lengths[i] = 0.0, 0
            _set_speeds(venv, np.flatnonzero(ended), rng, *cfg.speeds)
        with th.no_grad():
            next_v = agent.value(perceive(features(obs), cfg, gen))[:, 0].numpy()
        adv = _gae(buf_r, buf_done, buf_v.numpy(), next_v, cfg.gamma, cfg.gae_lambda)
        ret = adv + buf_v.numpy()
        stats = _update(
            agent, optimizer, cfg,
            buf_x.reshape(-1, N_INPUTS), buf_a.reshape(-1, 3), buf_logp.reshape(-1),
            th.as_tensor(adv.reshape(-1), dtype=th.float32),
            th.as_tensor(ret.reshape(-1), dtype=th.float32),
            actor=update >= cfg.value_warmup,
        )  # fmt: skip
        row |= stats | {
            "seconds": time.perf_counter() - t0,
            "episodes": len(ended_ok),
            "success_rate": float(np.mean(ended_ok)) if ended_ok else np.nan,
            "mean_return": float(np.mean(ended_returns)) if ended_ok else np.nan,
            "mean_length": float(np.mean(ended_lengths)) if ended_ok else np.nan,
            "std": agent.log_std.detach().exp().mean().item(),
        }
        _append_row(out / "progress.csv", row, PROGRESS_COLUMNS)
    venv.close()
    return out / "best_agent.pt"


def _evaluate(agent: Agent, worlds: list[World]) -> dict[str, float]:
    runs = {v: evaluate_grid(agent, worlds, v) for v in EVAL_SPEEDS}
    row = {f"sr_{v}": runs[v]["success_rate"] for v in EVAL_SPEEDS}
    row["sr_mean"] = float(np.mean(list(row.values())))
    row["x_mean"] = float(np.mean([r["mean_x"] for r in runs.values()]))
    return row


def _gae(r, done, v, next_v, gamma: float, lam: float) -> np.ndarray:  # noqa: ANN001
    """Generalised advantage estimates; done[t] cuts the trace after step t."""
    adv = np.zeros_like(r)
    last = np.zeros(r.shape[1])
    for t in reversed(range(len(r))):
        following = next_v if t == len(r) - 1 else v[t + 1]
        keep = 1.0 - done[t]
        delta = r[t] + gamma * following * keep - v[t]
        last = delta + gamma * lam * keep * last
        adv[t] = last
    return adv


def _update(agent, optimizer, cfg: PPOConfig, x, a, logp_old, adv, ret, actor: bool) -> dict:  # noqa: ANN001
    """PPO's clipped surrogate and value regression over `epochs` passes of minibatches."""
    n = len(x)
    stats = {"policy_loss": 0.0, "value_loss": 0.0, "approx_kl": 0.0, "clip_fraction": 0.0}
    for _ in range(cfg.epochs):
        order = th.randperm(n)
        kls = []
        for k in range(0, n, cfg.minibatch):
            idx = order[k : k + cfg.minibatch]
            value_loss = 0.5 * ((agent.value(x[idx])[:, 0] - ret[idx]) ** 2).mean()
            loss = cfg.vf_coef * value_loss
            if actor:
                d = agent.dist(x[idx])
                logp = d.log_prob(a[idx]).sum(1)
                ratio = (logp - logp_old[idx]).exp()
                mb_adv = (adv[idx] - adv[idx].mean()) / (adv[idx].std() + 1e-8)
                surrogate = th.max(
                    -mb_adv * ratio, -mb_adv * ratio.clamp(1 - cfg.clip, 1 + cfg.clip)
                )
                policy_loss = surrogate.mean() - cfg.ent_coef * d.entropy().sum(1).mean()
                loss = loss + policy_loss
                with th.no_grad():
                    kls.append(float(((ratio - 1) - (logp - logp_old[idx])).mean()))
                    stats["clip_fraction"] = float(((ratio - 1).abs() > cfg.clip).float().mean())
                stats["policy_loss"] = policy_loss.item()
            optimizer.zero_grad()
            loss.backward()
            nn.utils.clip_grad_norm_(agent.parameters(), cfg.max_grad_norm)
            optimizer.step()
            stats["value_loss"] = value_loss.item()
        if kls:
            stats["approx_kl"] = float(np.mean(kls))
            if stats["approx_kl"] > cfg.target_kl:
                break
    return stats


def _append_row(path: Path, row: dict, columns: tuple[str, ...]) -> None:
    """Append one row (a line written whole; a crash loses at most the line being written)."""
    new = not path.exists()
    with open(path, "a", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=columns, extrasaction="ignore")
        if new:
            writer.writeheader()
        writer.writerow({k: row.get(k, "") for k in columns})


def _checkpoint(path: Path, agent, optimizer, update: int, best, seconds: float) -> None:  # noqa: ANN001
    with atomic_path(path) as tmp:
        th.save(
            {
                "agent": agent.state_dict(),
                "optimizer": optimizer.state_dict(),
                "update": update,
                "best": list(best),
                "seconds": seconds,
            },
            tmp,
        )


def _save_agent(agent: Agent, path: Path, update: int) -> None:
    with atomic_path(path) as tmp:
        th.save({"agent": agent.state_dict(), "update": update}, tmp)


def load_agent(path: str | Path) -> Agent:
    agent = Agent()
    agent.load_state_dict(th.load(path, weights_only=False)["agent"])
    return agent


def export_sac(agent: Agent, sac_policy_path: str | Path, out: str | Path) -> None:
    """A copy of the SAC policy at sac_policy_path (encoder included) whose actor mean is the
    agent's: it flies through the encoder in every evaluation that takes a SAC policy."""
    from mavca.checkpoints import save_atomic
    from mavca.evaluation import load_policy

    model = load_policy(sac_policy_path)
    model.policy.actor.latent_pi.load_state_dict(agent.latent_pi.state_dict())
    model.policy.actor.mu.load_state_dict(agent.mu.state_dict())
    save_atomic(model, Path(out))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--init", default=None, help="SAC policy zip whose actor starts PPO")
    parser.add_argument("--out", required=True)
    parser.add_argument("--steps", type=int, default=PPOConfig.total_steps)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE")
    args = parser.parse_args()
    th.set_num_threads(1)
    fields = {f.name: f for f in dataclasses.fields(PPOConfig)}
    overrides = {}
    for item in args.set:
        key, _, value = item.partition("=")
        if key not in fields:
            parser.error(f"unknown setting {key!r}; valid: {sorted(fields)}")
        overrides[key] = json.loads(value)
    cfg = PPOConfig(total_steps=args.steps, seed=args.seed, **overrides)
    best = train(cfg, Path(args.out), init=args.init, log=lambda m: print(m, flush=True))
    if args.init is not None:
        export_sac(load_agent(best), args.init, Path(args.out) / "policy.zip")


if __name__ == "__main__":
    main()
