"""PPO on the grid env: the advantage estimate, the SAC actor round trip, a resumable run."""

import csv

import numpy as np
import pytest
import torch as th

from mavca import ppo
from mavca.gridenv import TeleopGridVecEnv

SHIPPED = "data/models/cpu/policy.zip"


def test_gae_matches_hand_computation():
    # one env, three steps, the episode ends after step 1 (index 1)
    r = np.array([[1.0], [2.0], [0.5]])
    done = np.array([[0.0], [1.0], [0.0]])
    v = np.array([[0.5], [1.0], [0.2]])
    next_v = np.array([0.4])
    g, lam = 0.9, 0.5
    d2 = 0.5 + g * 0.4 - 0.2
    d1 = 2.0 - 1.0  # cut: no bootstrap past the end
    d0 = 1.0 + g * 1.0 - 0.5
    expected = [d0 + g * lam * d1, d1, d2]
    np.testing.assert_allclose(ppo._gae(r, done, v, next_v, g, lam)[:, 0], expected)


def test_config_refuses_bad_values():
    with pytest.raises(ValueError, match="num_envs"):
        ppo.PPOConfig(num_envs=0)
    with pytest.raises(ValueError, match="speeds"):
        ppo.PPOConfig(speeds=(2.0, 5.0))


def test_refresh_every_is_checked():
    with pytest.raises(ValueError, match="refresh_every"):
        TeleopGridVecEnv(2, refresh_every=0)


def test_sac_actor_round_trip(tmp_path):
    agent = ppo.Agent()
    agent.load_sac_actor(SHIPPED)
    from mavca.evaluation import load_policy

    sac = load_policy(SHIPPED).policy.actor
    x = th.rand(5, ppo.N_INPUTS)
    with th.no_grad():
        mu = sac.mu(sac.latent_pi(x))
        np.testing.assert_allclose(agent.mean(x).numpy(), th.tanh(mu).numpy(), atol=1e-6)
        agent.mu.bias += 0.1  # a tuned actor, exported into the SAC policy, flies as tuned
    ppo.export_sac(agent, SHIPPED, tmp_path / "policy.zip")
    tuned = load_policy(tmp_path / "policy.zip").policy.actor
    with th.no_grad():
        np.testing.assert_allclose(
            th.tanh(tuned.mu(tuned.latent_pi(x))).numpy(), agent.mean(x).numpy(), atol=1e-6
        )


def test_training_runs_and_resumes(tmp_path):
    small = dict(num_envs=4, rollout_steps=8, minibatch=16, eval_worlds=1, eval_every=2)
    small |= dict(value_warmup=1, refresh_every=2, seed=3)
    ppo.train(ppo.PPOConfig(total_steps=64, **small), tmp_path, log=lambda m: None)

    def updates(name):
        return [int(r["update"]) for r in csv.DictReader(open(tmp_path / name))]

    assert updates("progress.csv") == [0, 1] and updates("eval.csv") == [0, 2]
    assert (tmp_path / "best_agent.pt").exists() and (tmp_path / "checkpoint.pt").exists()
    messages = []
    ppo.train(ppo.PPOConfig(total_steps=128, **small), tmp_path, log=messages.append)
    assert messages[0] == "resumed at update 2"
    assert updates("progress.csv") == [0, 1, 2, 3] and updates("eval.csv") == [0, 2, 4]
    rows = list(csv.DictReader(open(tmp_path / "eval.csv")))
    assert all(0.0 <= float(r[f"sr_{v}"]) <= 1.0 for r in rows for v in (2.0, 3.0, 3.5))


def test_perceive_spoils_only_the_grid():
    x = th.rand(50, ppo.N_INPUTS)
    gen = th.Generator().manual_seed(0)
    assert ppo.perceive(x, ppo.PPOConfig(), gen) is x  # no noise: the true grid
    noisy = ppo.perceive(x, ppo.PPOConfig(grid_noise=0.2, grid_dropout=0.3), gen)
    grid = noisy[:, :-12]
    assert grid.min() >= 0 and grid.max() <= 1 and not th.equal(grid, x[:, :-12])
    assert th.equal(noisy[:, -12:], x[:, -12:])
    with pytest.raises(ValueError, match="grid_noise"):
        ppo.PPOConfig(grid_noise=-0.1)


def test_training_world_mix():
    from mavca.worlds import make_world
    from mavca.worlds.scenarios import training_world

    same = training_world(np.random.default_rng(5))
    assert same.fingerprint() == make_world("train", rng=np.random.default_rng(5)).fingerprint()
    rng = np.random.default_rng(1)
    worlds = [training_world(rng, {"corridor": 0.5, "barriers": 0.5}) for _ in range(6)]
    assert all(w.x_max == 180.0 for w in worlds)
    with pytest.raises(ValueError, match="kinds"):
        training_world(rng, {"forest": 1.0})
    with pytest.raises(ValueError, match="sum to 1"):
        training_world(rng, {"corridor": 0.5})
