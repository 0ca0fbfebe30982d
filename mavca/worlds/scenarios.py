"""The scenario catalog: which world each scenario name stands for.

Evaluation scenarios are fixed layouts (one generator seed each, below), so every trial of a
scenario sees the same world. TL1-TU4 and the training corridors are furnished corridors
(`scenes.FURNISHED`, calibrated against the paper's APF-CATF); HB1-HB4, the hard suite beyond
the paper, are barrier corridors (`scenes.BARRIERS`): HB1-HB2 with the training catalog, HB3-HB4
with the held-out one (never trained on). "train" draws a fresh corridor from the caller's
generator; its seeds are drawn from [2^32, 2^63), disjoint from the evaluation seeds (all
< 2^32), so training never sees an evaluation layout.
"""

from __future__ import annotations

import functools

import numpy as np

from mavca.worlds import barriers, catalog, materials, scenes
from mavca.worlds.primitives import World

SCENARIOS = ("TL1", "TL2", "TL3", "TL4", "TU1", "TU2", "TU3", "TU4", "FP", "PG")  # Table I order
HARD_SUITE = ("HB1", "HB2", "HB3", "HB4")  # barrier corridors, beyond the paper
ALL_SCENARIOS = ("train", "empty") + SCENARIOS + HARD_SUITE

SCENARIO_SEEDS = {
    "TL1": 1101,
    "TL2": 1102,
    "TL3": 1103,
    "TL4": 1104,
    "TU1": 2101,
    "TU2": 2102,
    "TU3": 2103,
    "TU4": 2104,
    "FP": 3101,
    "PG": 4101,
    # the barrier corridors that were TL1, TL2, TU1 and TU2 before the calibration
    "HB1": 1101,
    "HB2": 1102,
    "HB3": 2101,
    "HB4": 2102,
}
TRAIN_SEED_RANGE = (2**32, 2**63)  # training corridor seeds; evaluation seeds lie below


def check_world_scenario(name: str) -> str:
    """Return name if make_world builds it (every scenario, "train" and "empty" included), else
    raise ValueError naming the valid ones. Trials accept fewer: mavca.evaluation.check_scenario."""
    if name not in ALL_SCENARIOS:
        raise ValueError(f"unknown scenario {name!r}; valid: {ALL_SCENARIOS}")
    return name


def make_world(scenario: str, rng: np.random.Generator | None = None) -> World:
    """The World of a scenario. "train": a new corridor drawn from rng (fresh entropy if None);
    every other scenario: the same cached World on every call (rng is ignored)."""
    check_world_scenario(scenario)
    if scenario != "train":
        return _fixed_world(scenario)
    rng = np.random.default_rng() if rng is None else rng
    seed = int(rng.integers(*TRAIN_SEED_RANGE))
    return scenes.corridor(seed, catalog.TRAIN_TYPES, materials.TRAIN_MATERIALS, "train")


def heldout_corridor(seed: int, name: str, style: scenes.CorridorStyle = scenes.FURNISHED) -> World:
    """A TU-style corridor: held-out object types, barrier kinds, filler and materials."""
    return scenes.corridor(
        seed,
        catalog.HELDOUT_TYPES,
        materials.HELDOUT_MATERIALS,
        name,
        barrier_kinds=barriers.HELDOUT_KINDS,
        filler=scenes.FILLER_HELDOUT,
        style=style,
    )


@functools.cache
def _fixed_world(scenario: str) -> World:
    if scenario == "empty":
        return scenes.empty_corridor()
    seed = SCENARIO_SEEDS[scenario]
    if scenario.startswith("TL"):
        return scenes.corridor(seed, catalog.TRAIN_TYPES, materials.TRAIN_MATERIALS, scenario)
    if scenario.startswith("TU"):
        return heldout_corridor(seed, scenario)
    if scenario in ("HB1", "HB2"):
        return scenes.corridor(
            seed, catalog.TRAIN_TYPES, materials.TRAIN_MATERIALS, scenario, style=scenes.BARRIERS
        )
    if scenario in ("HB3", "HB4"):
        return heldout_corridor(seed, scenario, style=scenes.BARRIERS)
    if scenario == "FP":
        return scenes.football_pitch(seed)
    return scenes.playground(seed)
