"""Compare policies on more held-out training-like corridors than training's evaluation uses.

Training picks its checkpoint on 30 held-out corridors (the cpu profile's `eval`: generator
seeds 2·10^6 ... 2·10^6 + 29; until 2026-12-14 10 from 10^6) at 2 m/s, one trial each. To
choose between two training routes without looking at Table I, this flies each policy on
`--worlds` other corridors (seeds from 10^6 + 10, never used for training or for picking a
checkpoint, never TL/TU/FP/PG) at each speed, one noisy trial each (trial seed k), on two
worker processes.

    python benchmarks/held_out_check.py POLICY.zip [POLICY.zip ...] [--worlds 30]

A policy given as A.zip+B.zip+C.zip is flown as an ensemble: the mean of their deterministic
actions, each policy seeing the same RGB frame and state through its own encoder.
"""

from __future__ import annotations

import argparse
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np
from policy_check import fly  # benchmarks/policy_check.py, beside this script

from mavca import paper
from mavca.evaluation import load_policy
from mavca.worlds import make_world

FIRST_SEED = 10**6 + 10  # past the 10 corridors training once evaluated on (now 2·10^6 on)
_MODELS: dict = {}


class Ensemble:
    """The mean deterministic action of several policies (each with its own encoder)."""

    def __init__(self, models: list) -> None:
        self.models = models
        self.observation_space = models[0].observation_space

    def predict(self, obs, deterministic: bool = True):  # noqa: ANN001
        actions = [m.predict(obs, deterministic=deterministic)[0] for m in self.models]
        return np.mean(actions, axis=0), None


def trial(args: tuple[str, int, float]) -> tuple[bool, float]:
    """(success, x reached) of one noisy trial of a policy on held-out corridor k."""
    import torch as th

    th.set_num_threads(1)
    path, k, v_d = args
    if path not in _MODELS:
        paths = path.split("+")
        models = [load_policy(p) for p in paths]
        _MODELS[path] = models[0] if len(models) == 1 else Ensemble(models)
    world = make_world("train", rng=np.random.default_rng(FIRST_SEED + k))
    run = fly(world, "sac", _MODELS[path], v_d, seed=k)
    return bool(run["success"]), float(run["x"])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("policies", nargs="+")
    parser.add_argument("--worlds", type=int, default=30)
    parser.add_argument("--speeds", type=float, nargs="+", default=list(paper.EVAL_SPEEDS))
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()
    with ProcessPoolExecutor(args.workers) as pool:
        for path in args.policies:
            for v_d in args.speeds:
                t0 = time.time()
                jobs = [(path, k, v_d) for k in range(args.worlds)]
                runs = list(pool.map(trial, jobs))
                sr = np.mean([ok for ok, _ in runs])
                x = np.mean([x for _, x in runs])
                print(
                    f"{path} {v_d} m/s: SR {sr:.2f} ({sum(ok for ok, _ in runs)}/{args.worlds}), "
                    f"mean x reached {x:.0f} m, {time.time() - t0:.0f} s",
                    flush=True,
                )


if __name__ == "__main__":
    main()
