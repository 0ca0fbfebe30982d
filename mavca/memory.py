"""The replay-buffer memory guard: how much SB3 will allocate, and a clear stop before it does.

SB3 allocates the whole replay buffer when the model is built; a buffer that does not fit is
found out only when the machine starts swapping or the process is killed. `mavca.train` calls
`check_replay_buffer_fits(replay_buffer_bytes(...), profile.memory_fraction)` first.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from gymnasium import spaces


def replay_buffer_bytes(
    observation_space: spaces.Space,
    action_space: spaces.Box,
    buffer_size: int,
) -> int:
    """Bytes SB3's (Dict)ReplayBuffer allocates: observations and next observations, float32
    actions, rewards, dones and timeouts."""
    if isinstance(observation_space, spaces.Dict):
        obs = sum(
            int(np.prod(s.shape)) * np.dtype(s.dtype).itemsize for s in observation_space.values()
        )
    else:
        obs = int(np.prod(observation_space.shape)) * np.dtype(observation_space.dtype).itemsize
    other = (int(np.prod(action_space.shape)) + 3) * 4
    return buffer_size * (2 * obs + other)


def available_memory_bytes() -> int:
    """MemAvailable of the machine (psutil when present, else /proc/meminfo)."""
    try:
        import psutil

        return int(psutil.virtual_memory().available)
    except ImportError:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemAvailable:"):
                return int(line.split()[1]) * 1024
        raise RuntimeError("cannot read the available memory") from None


def check_replay_buffer_fits(needed: int, fraction: float, available: int | None = None) -> None:
    """MemoryError before allocation when the buffer exceeds `fraction` of the free memory."""
    available = available_memory_bytes() if available is None else available
    if needed > fraction * available:
        raise MemoryError(
            f"the replay buffer needs {needed / 2**30:.1f} GiB but only "
            f"{available / 2**30:.1f} GiB "
            f"are available (the limit is memory_fraction={fraction} of it); lower sac.buffer_size "
            "or env.image_size in the profile"
        )
