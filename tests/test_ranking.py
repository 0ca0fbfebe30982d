"""Action contrast from the expert's candidate scores (mavca.ranking, mavca.expert)."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch as th
from stable_baselines3 import SAC

from mavca import imitation, ranking
from mavca.envs import TeleopEnv
from mavca.expert import FIRST_MOVES, Expert, first_move_scores


class _Fixed(th.nn.Module):
    """A 'head' returning one fixed lattice for every feature row."""

    def __init__(self, lattice: np.ndarray) -> None:
        super().__init__()
        self.lattice = th.nn.Parameter(th.as_tensor(lattice, dtype=th.float32))

    def forward(self, x: th.Tensor) -> th.Tensor:
        return self.lattice.expand(len(x), -1)


class _Const(th.nn.Module):
    """An 'actor' whose action is a learnable constant."""

    def __init__(self, action: np.ndarray) -> None:
        super().__init__()
        self.action = th.nn.Parameter(th.as_tensor(action, dtype=th.float32))

    def forward(self, x: th.Tensor) -> th.Tensor:
        return self.action.expand(len(x), -1)


def test_advantages_by_hand():
    scores = np.array([[3.0, 1.0, 61.0, 7.0]])
    assert np.allclose(ranking.advantages(scores, 2.0), [[-1.0, 0.0, -10.0, -3.0]])
    with pytest.raises(ValueError, match="temperature must be > 0"):
        ranking.advantages(scores, 0.0)


def test_q_value_interpolates_the_lattice_bilinearly():
    lattice = th.as_tensor(np.arange(25, dtype=np.float32))[None]  # 5 * i_lateral + i_vertical
    at_points = ranking.q_value(lattice.expand(25, -1), th.as_tensor(FIRST_MOVES, dtype=th.float32))
    assert np.allclose(at_points.numpy(), np.arange(25))
    # between lattice points: the value is linear in each axis (0.25 of a step = 0.125 units)
    a = th.tensor([[-0.875, -1.0], [-1.0, 0.25], [0.9, 0.9]], requires_grad=True)
    q = ranking.q_value(lattice.expand(3, -1), a)
    assert np.allclose(q.detach().numpy(), [1.25, 2.5, 5 * 3.8 + 3.8])
    (grad,) = th.autograd.grad(q.sum(), a)
    assert np.allclose(grad.numpy(), [[10.0, 2.0]] * 3)  # d/d lateral = 5 / 0.5, vertical 1 / 0.5


def test_gradient_cosine_points_to_the_label():
    label_yz = np.array([0.4, -0.6])
    lattice = -((FIRST_MOVES - label_yz) ** 2).sum(axis=1)  # best at the label
    features = np.zeros((6, 3), np.float32)
    labels = np.tile([0.0, *label_yz], (6, 1))
    toward = ranking.gradient_cosine(_Fixed(lattice), _Const(np.zeros(3)), features, labels)
    assert toward["cosine"] > 0.9 and toward["positive"] == 1.0 and toward["states"] == 6
    away = ranking.gradient_cosine(_Fixed(-lattice), _Const(np.zeros(3)), features, labels)
    assert away["cosine"] < -0.9
    # an actor already at the label: no direction to compare with
    at_label = ranking.gradient_cosine(_Fixed(lattice), _Const(labels[0]), features, labels)
    assert at_label["states"] == 0


def test_fit_actor_ranked_leans_towards_higher_q_and_alpha_zero_is_bc():
    lattice = FIRST_MOVES[:, 0].astype(np.float32)  # Q grows with lateral jerk
    features = np.zeros((64, 3), np.float32)
    labels = np.zeros((64, 3), np.float32)
    fits = {}
    for alpha in (0.0, 0.2):
        actor = _Const(np.zeros(3))
        ranking.fit_actor_ranked(
            actor, _Fixed(lattice), features, labels, np.ones(64, bool), alpha, 20, 16, 0.05
        )
        fits[alpha] = actor.action.detach().numpy()
    assert np.allclose(fits[0.0], 0.0, atol=1e-3)  # the labels alone
    assert fits[0.2][1] > 0.05 and abs(fits[0.2][2]) < 1e-3  # pushed up the lateral slope only
    with pytest.raises(ValueError, match="alpha must be >= 0"):
        ranking.fit_actor_ranked(
            _Const(np.zeros(3)), _Fixed(lattice), features, labels, np.ones(64, bool), -1, 1, 8, 0.1
        )


def test_expert_scores_agree_with_its_action():
    env = TeleopEnv(image_size=(36, 64), with_depth=False)
    obs, info = env.reset(seed=4)
    world = info["world"]
    for _ in range(10):
        obs, _, _, _, info = env.step(np.array([0.3, 0.0, 0.0], np.float32))
    env.close()
    expert = Expert(temperature=0.0)
    expert.reset(world)
    action, scores = expert.scored_act(obs, info)
    assert scores.shape == (25,)
    assert np.array_equal(action, expert.act(obs, info))
    assert np.allclose(action[1:], FIRST_MOVES[int(np.argmin(scores))])
    assert np.allclose(first_move_scores(np.arange(225.0)), np.arange(25) * 9)


def test_collect_keeps_scores_only_when_asked():
    common = dict(seed=0, n_steps=12, image_size=(36, 64), grid=(4, 8), depth_max=20.0)
    plain = imitation.collect(**common, speeds=(2.0, 2.0))
    scored = imitation.collect(**common, speeds=(2.0, 2.0), scores=True)
    assert "scores" not in plain and scored["scores"].shape == (12, 25)
    assert np.array_equal(plain["action"], scored["action"])


@pytest.mark.slow
def test_collect_and_fit_end_to_end(smoke_policy, tmp_path):
    prof, policy = smoke_policy
    for name, seed in (("s.npz", 1), ("v.npz", 2)):
        report = ranking.collect_scored(policy, tmp_path / name, 30, prof, seed=seed)
        assert report["stats"][0] >= 1
    with np.load(tmp_path / "s.npz") as z:
        assert z["scores"].shape == (30, 25) and z["feature"].shape[0] == 30
    before = SAC.load(policy, device="cpu")
    report = ranking.fit(
        policy,
        tmp_path / "fit",
        [tmp_path / "s.npz"],
        val=tmp_path / "v.npz",
        alpha=0.1,
        profile=prof,
        log=lambda *_: None,
    )
    assert report["scored"] == 30 and -1.0 <= report["cosine_before"]["cosine"] <= 1.0
    assert json.loads((tmp_path / "fit" / "ranking.json").read_text())["alpha"] == 0.1
    after = SAC.load(tmp_path / "fit" / "policy.zip", device="cpu")
    mu_a = [p.detach() for p in after.policy.actor.mu.parameters()]
    mu_b = [p.detach() for p in before.policy.actor.mu.parameters()]
    assert any(not th.allclose(a, b) for a, b in zip(mu_a, mu_b, strict=True))
    # the head is kept and read back on a rerun; a file of another encoder is refused
    mtime = (tmp_path / "fit" / "head.pt").stat().st_mtime_ns
    ranking.fit(policy, tmp_path / "fit", [tmp_path / "s.npz"], profile=prof, log=lambda *_: None)
    assert (tmp_path / "fit" / "head.pt").stat().st_mtime_ns == mtime
    with np.load(tmp_path / "s.npz") as z:
        np.savez(tmp_path / "other.npz", **{**z, "encoder": np.array("0123")})
    with pytest.raises(ValueError, match="was encoded by encoder 0123"):
        ranking.fit(policy, tmp_path / "f2", [tmp_path / "other.npz"], profile=prof)
    # an adapt round file (no scores) is BC data only, not a scored file
    with np.load(tmp_path / "s.npz") as z:
        np.savez(tmp_path / "round.npz", **{k: z[k] for k in z.files if k != "scores"})
    with pytest.raises(ValueError, match="must hold first-move scores"):
        ranking.fit(policy, tmp_path / "f3", [tmp_path / "round.npz"], profile=prof)
