"""Probe corridors: hand-built layouts that do not come from the corridor generator.

A policy tuned to one generator can learn its habits (where gaps tend to be, which heights are
open). These layouts are built directly from `Primitive`s with other rules, so flying them
tests what the policy perceives. They are never used for training or checkpoint selection.

- `slalom`: full-height walls from alternate side walls, each leaving a gap on the other side.
- `windows`: full cross-section walls, each with one square window at a different (y, z).
- `over_under`: alternating floor blocks and ceiling blocks that overlap in height, so the MAV
  weaves up and down; every few metres a column pair narrows the width.
- `forest`: columns of random radius on a jittered grid (seeded), no two closer than a gap
  the MAV fits through.
"""

from __future__ import annotations

import numpy as np

from mavca import paper
from mavca.worlds import scenes
from mavca.worlds.barriers import box_between, post
from mavca.worlds.primitives import Primitive, World

PROBES = ("slalom", "windows", "over_under", "forest")
W = scenes.CORRIDOR_HALF_WIDTH
Z0, Z1 = paper.FLOOR_Z, scenes.CEILING_Z


def _slalom() -> list[Primitive]:
    prims = []
    for k, x in enumerate(np.arange(14.0, 176.0, 18.0)):
        gap = 3.5
        if k % 2 == 0:
            prims.append(
                box_between((x - 0.15, -W, Z0), (x + 0.15, W - gap, Z1), "plaster", "probe_wall")
            )
        else:
            prims.append(
                box_between((x - 0.15, -W + gap, Z0), (x + 0.15, W, Z1), "plaster", "probe_wall")
            )
    return prims


def _windows() -> list[Primitive]:
    rng = np.random.default_rng(7)
    prims = []
    for x in np.arange(16.0, 176.0, 20.0):
        size = 3.0
        yc = rng.uniform(-W + size, W - size)
        zc = rng.uniform(Z0 + size / 2 + 0.5, Z1 - size / 2 - 0.5)
        y0, y1, z0, z1 = yc - size / 2, yc + size / 2, zc - size / 2, zc + size / 2
        m, lab = "brick", "probe_window_wall"
        prims.append(box_between((x - 0.2, -W, Z0), (x + 0.2, y0, Z1), m, lab))
        prims.append(box_between((x - 0.2, y1, Z0), (x + 0.2, W, Z1), m, lab))
        prims.append(box_between((x - 0.2, y0, Z0), (x + 0.2, y1, z0), m, lab))
        prims.append(box_between((x - 0.2, y0, z1), (x + 0.2, y1, Z1), m, lab))
    return prims


def _over_under() -> list[Primitive]:
    prims = []
    for k, x in enumerate(np.arange(14.0, 176.0, 14.0)):
        if k % 2 == 0:  # floor block up to 3.5 m above the floor: fly over
            prims.append(
                box_between((x - 1.0, -W, Z0), (x + 1.0, W, Z0 + 3.5), "wood", "probe_block")
            )
        else:  # ceiling block down to 1.0 m above the floor's line height: fly under
            prims.append(
                box_between((x - 1.0, -W, Z0 + 3.0), (x + 1.0, W, Z1), "wood", "probe_block")
            )
        if k % 3 == 2:
            for y in (-5.0, 5.0):
                prims.append(post(x + 7.0, y, Z0, Z1, 0.5, "concrete", "probe_column"))
    return prims


def _forest() -> list[Primitive]:
    rng = np.random.default_rng(11)
    prims = []
    for x in np.arange(12.0, 176.0, 6.0):
        for y in np.arange(-6.0, 6.1, 3.0):
            px, py = x + rng.uniform(-1.5, 1.5), y + rng.uniform(-0.7, 0.7)
            r = rng.uniform(0.25, 0.6)
            prims.append(post(px, py, Z0, Z1, r, "bark", "probe_tree"))
    return prims


_BUILDERS = {"slalom": _slalom, "windows": _windows, "over_under": _over_under, "forest": _forest}


def probe_world(name: str) -> World:
    """One probe corridor (the corridor shell of `empty` around hand-built obstacles)."""
    if name not in _BUILDERS:
        raise ValueError(f"unknown probe {name!r}; valid: {PROBES}")
    shell = scenes.corridor_shell(*scenes.EMPTY_MATERIALS)
    prims = tuple(shell) + tuple(_BUILDERS[name]())
    meta = dict(kind="probe", n_structure=len(shell), objects=[])
    return World(
        f"probe_{name}", prims, scenes.CORRIDOR_BOUNDS, paper.X_MAX_CORRIDOR, False, None, meta
    )
