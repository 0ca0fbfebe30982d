"""Closed-loop check of perception transfer: policies flown on fresh scenes of the groups of
`encoder_transfer.py` (seeds from 5·10^6 + 50 000 in each group's block, apart from its
frames' scenes), one noisy trial per scene at one speed, on worker processes.

    python benchmarks/transfer_flights.py as_trained_2.zip data/models/cpu/policy.zip \\
        --groups TU-like FP-like --worlds 10
"""

from __future__ import annotations

import argparse
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np
from encoder_transfer import FIRST_SEED, GROUPS  # beside this script
from policy_check import fly

from mavca.evaluation import load_policy

SCENE_OFFSET = 50_000  # past the frames' scenes of each group's block
_MODELS: dict = {}


def trial(args: tuple[str, str, int, float]) -> tuple[bool, float]:
    """(success, x reached) of one noisy trial of a policy in scene k of a group."""
    import torch as th

    th.set_num_threads(1)
    path, group, k, v_d = args
    if path not in _MODELS:
        _MODELS[path] = load_policy(path)
    seed = FIRST_SEED + list(GROUPS).index(group) * 10**5 + SCENE_OFFSET + k
    run = fly(GROUPS[group](seed, k), "sac", _MODELS[path], v_d, seed=k)
    return bool(run["success"]), float(run["x"])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("policies", nargs="+")
    parser.add_argument("--groups", nargs="+", default=["TU-like", "FP-like"], choices=GROUPS)
    parser.add_argument("--worlds", type=int, default=10)
    parser.add_argument("--speed", type=float, default=2.0)
    parser.add_argument("--workers", type=int, default=1)
    a = parser.parse_args()
    with ProcessPoolExecutor(a.workers) as pool:
        for group in a.groups:
            for path in a.policies:
                t0 = time.time()
                runs = list(pool.map(trial, [(path, group, k, a.speed) for k in range(a.worlds)]))
                ok = sum(s for s, _ in runs)
                x = np.mean([x for _, x in runs])
                print(f"{group} {path} {a.speed} m/s: SR {ok}/{a.worlds}, mean x reached "
                      f"{x:.0f} m, {time.time() - t0:.0f} s", flush=True)  # fmt: skip


if __name__ == "__main__":
    main()
