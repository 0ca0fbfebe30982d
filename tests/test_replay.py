"""The replay buffer that keeps the warm start's transitions apart (mavca.replay)."""

from __future__ import annotations

import numpy as np
import pytest


def test_mixed_replay_draws_its_share_from_the_offline_transitions():
    import pickle

    from gymnasium import spaces
    from stable_baselines3.common.buffers import ReplayBuffer

    from mavca.replay import MixedReplayBuffer

    obs, act = spaces.Box(-1, 1, (2,), np.float32), spaces.Box(-1, 1, (1,), np.float32)
    own = MixedReplayBuffer(50, obs, act, "cpu", offline_fraction=0.25)
    offline = ReplayBuffer(40, obs, act, "cpu")
    for _ in range(40):
        offline.add(np.zeros(2), np.zeros(2), np.zeros(1), np.array([-1.0]), np.array([0]), [{}])
    own.attach_offline(offline)
    assert np.all(own.sample(64).rewards.numpy() == -1.0)  # nothing of its own yet
    for _ in range(10):
        own.add(np.ones(2), np.ones(2), np.ones(1), np.array([1.0]), np.array([0]), [{}])
    rewards = own.sample(64).rewards.numpy().ravel()
    assert (rewards == -1.0).sum() == 16 and (rewards == 1.0).sum() == 48
    again = pickle.loads(pickle.dumps(own))  # as a checkpoint saves it
    assert again.offline.size() == 40 and (again.sample(8).rewards.numpy() == -1.0).sum() == 2
    with pytest.raises(ValueError, match="offline_fraction"):
        MixedReplayBuffer(50, obs, act, "cpu", offline_fraction=1.5)
