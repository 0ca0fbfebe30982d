"""SAC's replay buffer with the warm start's transitions kept apart, sampled at a fixed share.

RLPD (Ball et al. 2023, "Efficient Online Reinforcement Learning with Offline Data") draws
each minibatch half from the offline data and half from the agent's own: "symmetric
sampling". With the warm start's 135 k transitions in the same buffer as SAC's 15 k, SAC's own
flights are about a tenth of every batch; with `warm_start.offline_fraction` 0.5 they are half.
"""

from __future__ import annotations

import torch as th
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.type_aliases import ReplayBufferSamples


class MixedReplayBuffer(ReplayBuffer):
    """A ReplayBuffer of the agent's own transitions plus an `offline` one (attached after
    construction, `attach_offline`) from which `offline_fraction` of every minibatch is drawn.
    While the agent's part is empty (the critic warm-up) a minibatch is offline only. The
    offline buffer is pickled with this one, so a checkpoint resumes with it."""

    def __init__(self, *args, offline_fraction: float = 0.5, **kwargs) -> None:  # noqa: ANN002, ANN003
        if not 0.0 <= offline_fraction <= 1.0:
            raise ValueError(f"offline_fraction must be in [0, 1], got {offline_fraction}")
        super().__init__(*args, **kwargs)
        self.offline_fraction = float(offline_fraction)
        self.offline: ReplayBuffer | None = None

    def attach_offline(self, offline: ReplayBuffer) -> None:
        self.offline = offline

    def sample(self, batch_size: int, env=None) -> ReplayBufferSamples:  # noqa: ANN001
        if self.offline is None or self.offline.size() == 0:
            return super().sample(batch_size, env=env)
        if self.size() == 0:
            return self.offline.sample(batch_size, env=env)
        n_off = round(batch_size * self.offline_fraction)
        if n_off == batch_size:
            return self.offline.sample(batch_size, env=env)
        own = super().sample(batch_size - n_off, env=env)
        if n_off == 0:
            return own
        offline = self.offline.sample(n_off, env=env)
        return ReplayBufferSamples(
            *(None if a is None else th.cat([a, b]) for a, b in zip(offline, own, strict=True))
        )
