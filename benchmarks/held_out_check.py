"""Compare policies on more held-out training-like corridors than training's evaluation uses.

Training picks its checkpoint on 30 held-out corridors (the cpu profile's `eval`: generator
seeds 2·10^6 ... 2·10^6 + 29; until 2026-12-14 10 from 10^6) at 2 m/s, one trial each. To
choose between two training routes without looking at Table I, this flies each policy on
`--worlds` other corridors (seeds from 10^6 + 10, never used for training or for picking a
checkpoint, never TL/TU/FP/PG) at each speed, one noisy trial each (trial seed k), on two
worker processes. Beside the SR (through the encoder) it prints the successful trials' mean
height above the operator's line (e_z): outdoors a success can be a flight over the obstacles
rather than around them, which the SR does not show.

    python benchmarks/held_out_check.py POLICY.zip [POLICY.zip ...] [--worlds 30]

A policy given as A.zip+B.zip+C.zip is flown as an ensemble: the mean of their deterministic
actions, each policy seeing the same RGB frame and state through its own encoder.

`--group` flies fresh scenes of another kind instead, for transfer: "tu" (TU-style
corridors: held-out catalog and materials), "hb" (barrier corridors, TL catalog), "fp" and "pg"
(football pitches, playgrounds), all from generator seeds 4·10^6 + k that nothing else uses
(never TU1-TU4, HB1-HB4, FP or PG themselves).

`--first K` flies scenes K ... K + worlds - 1 of the same sequences (trial seeds k likewise):
a confirmation set. A route chosen as the best of several on scenes 0 ... n - 1 is partly chosen
for its luck there; its margin is measured again on scenes no choice has seen.

`--true-grid` flies each policy's actor on `mavca/TeleopGrid-v0` instead (the exact proximity
grid in place of the encoder's, same worlds and trial seeds; `mavca.heldout.fly_true_grid`): the
gap between the two is what perception costs.
"""

from __future__ import annotations

import argparse
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np
from policy_check import fly  # benchmarks/policy_check.py, beside this script

from mavca import paper
from mavca.evaluation import load_policy
from mavca.perception import group_scene
from mavca.worlds import World

FIRST_SEED = 10**6 + 10  # past the 10 corridors training once evaluated on (now 2·10^6 on)
FRESH_SEED = 4 * 10**6  # the fresh scenes of the other groups
GROUPS = ("train", "tu", "hb", "fp", "pg")
_MODELS: dict = {}


class Ensemble:
    """The mean deterministic action of several policies (each with its own encoder)."""

    def __init__(self, models: list) -> None:
        self.models = models
        self.observation_space = models[0].observation_space

    def predict(self, obs, deterministic: bool = True):  # noqa: ANN001
        actions = [m.predict(obs, deterministic=deterministic)[0] for m in self.models]
        return np.mean(actions, axis=0), None


def held_out_world(group: str, k: int) -> World:
    """The k-th held-out scene of a group (see the module docstring)."""
    if group == "train":
        return group_scene("train", FIRST_SEED + k)
    if group not in GROUPS:
        raise ValueError(f"unknown group {group!r}; valid: {GROUPS}")
    return group_scene(group.upper(), FRESH_SEED + k, f"{group}-like {k}")


def trial(args: tuple[str, str, int, float]) -> tuple[bool, float, float]:
    """(success, x reached, mean height above the line) of one noisy trial of a policy on
    held-out scene k."""
    import torch as th

    th.set_num_threads(1)
    path, group, k, v_d = args
    if path not in _MODELS:
        paths = path.split("+")
        models = [load_policy(p) for p in paths]
        _MODELS[path] = models[0] if len(models) == 1 else Ensemble(models)
    world = held_out_world(group, k)
    run = fly(world, "sac", _MODELS[path], v_d, seed=k)
    return bool(run["success"]), float(run["x"]), float(np.mean(run["e_z"]))


def success_height(ok: np.ndarray, e_z: np.ndarray) -> str:
    """The successful trials' mean height above the line, as the logs print it ("-": none)."""
    return f"{e_z[ok].mean():+.2f} m" if ok.any() else "-"


def true_grid(paths: list[str], group: str, scenes: range, speeds: list[float]) -> None:
    """Each policy's actor on the true grid of the same held-out scenes and trial seeds."""
    from mavca.heldout import fly_true_grid

    worlds = [held_out_world(group, k) for k in scenes]
    n_worlds = len(worlds)
    for path in paths:
        model = load_policy(path)
        for v_d in speeds:
            t0 = time.time()
            run = fly_true_grid(model, worlds, v_d, first_trial_seed=scenes.start)
            print(
                f"{path} {group} true grid {v_d} m/s: SR {run['success_rate']:.2f} "
                f"({round(run['success_rate'] * n_worlds)}/{n_worlds}), "
                f"mean x reached {run['mean_x']:.0f} m, {time.time() - t0:.0f} s, "
                f"scenes {scenes.start}-{scenes.stop - 1}",
                flush=True,
            )


def add_scene_arguments(parser: argparse.ArgumentParser) -> None:
    """The options that choose the held-out scenes and speeds (shared with teacher_check.py)."""
    parser.add_argument("--worlds", type=int, default=30)
    parser.add_argument("--speeds", type=float, nargs="+", default=list(paper.EVAL_SPEEDS))
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--group", choices=GROUPS, default="train")
    parser.add_argument("--first", type=int, default=0, help="index of the first scene flown")


def scene_range(parser: argparse.ArgumentParser, args: argparse.Namespace) -> range:
    """The scene indices of `--first` and `--worlds` (a parser error unless first >= 0 and
    worlds >= 1)."""
    if args.first < 0 or args.worlds < 1:
        parser.error(f"--first must be >= 0 and --worlds >= 1, got {args.first}, {args.worlds}")
    return range(args.first, args.first + args.worlds)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("policies", nargs="+")
    add_scene_arguments(parser)
    parser.add_argument("--true-grid", action="store_true", help="fly the actor on the true grid")
    args = parser.parse_args()
    scenes = scene_range(parser, args)
    if args.true_grid:
        true_grid(args.policies, args.group, scenes, args.speeds)
        return
    with ProcessPoolExecutor(args.workers) as pool:
        for path in args.policies:
            for v_d in args.speeds:
                t0 = time.time()
                jobs = [(path, args.group, k, v_d) for k in scenes]
                runs = list(pool.map(trial, jobs))
                ok = np.array([r[0] for r in runs])
                x = np.mean([r[1] for r in runs])
                climb = success_height(ok, np.array([r[2] for r in runs]))
                print(
                    f"{path} {args.group} {v_d} m/s: SR {ok.mean():.2f} "
                    f"({ok.sum()}/{args.worlds}), "
                    f"mean x reached {x:.0f} m, successes' mean e_z {climb}, "
                    f"{time.time() - t0:.0f} s, "
                    f"scenes {scenes.start}-{scenes.stop - 1}",
                    flush=True,
                )


if __name__ == "__main__":
    main()
