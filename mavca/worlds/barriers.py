"""Barriers: structures that span the corridor's cross-section and leave one way through.

A catalog object stands on a small footprint, so 40-70 of them leave straight lanes along x
free (above them, beside them) and a policy can learn to hold such a lane instead of looking.
A barrier closes most of the cross-section at one x and leaves a single opening:

| role   | opening                  | training kind    | held-out kind (TU) |
|--------|--------------------------|------------------|--------------------|
| wall   | a gap in y, full height  | `partition_wall` | `glass_screen`     |
| low    | everything above its top | `counter`        | `barrier_rail`     |
| high   | everything below it      | `hanging_panel`  | `banner`           |
| beam   | above and below a band   | `duct`           | `pipe_rack`        |

Walls are the paper's "wide obstacles" in front of which APF-CATF falls into local minima. Every
opening is at least 2.6 m wide or high (`WALL_GAP`, `HIGH_BOTTOM`, the others leave more), so a
barrier alone never closes the corridor. Builders take the corridor's frame (x of the barrier,
half width, floor and ceiling heights) and draw the opening from `rng`.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from mavca import paper
from mavca.worlds.primitives import Primitive

WALL_GAP = (2.6, 4.5)  # width of a wall's gap [m]
WALL_GAP_CENTRE = 5.0  # |y| of the gap centre at most [m]
LOW_TOP = (2.3, 4.0)  # top of a low barrier above the floor [m] (the line is 2 m up)
HIGH_BOTTOM = (2.6, 4.0)  # bottom of a hanging barrier above the floor [m]
BEAM_CENTRE = (0.8, 5.5)  # centre height of a beam above the floor [m]
BEAM_HALF = (0.25, 0.6)  # half height of a beam (or of a pipe rack's bundle) [m]

ROLES = ("wall", "low", "high", "beam")
TRAIN_KINDS = {"wall": "partition_wall", "low": "counter", "high": "hanging_panel", "beam": "duct"}
HELDOUT_KINDS = {
    "wall": "glass_screen",
    "low": "barrier_rail",
    "high": "banner",
    "beam": "pipe_rack",
}

Frame = tuple[float, float, float, float]  # x, half width, floor z, ceiling z


def _prim(kind: str, centre, size, rpy, material: str, label: str) -> Primitive:  # noqa: ANN001
    """A primitive with plain Python floats (no numpy scalars in a World)."""
    return Primitive(
        kind,
        tuple(float(v) for v in centre),
        tuple(float(v) for v in size),
        tuple(float(v) for v in rpy),
        material,
        label,
    )


def box_between(lo, hi, material: str, label: str) -> Primitive:  # noqa: ANN001 (3-sequences)
    """An axis-aligned box by its corners lo, hi."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    return _prim("box", (lo + hi) / 2, (hi - lo) / 2, (0, 0, 0), material, label)


def _bar_y(x: float, y0: float, y1: float, zc: float, r: float, material: str, label: str):  # noqa: ANN202
    """A horizontal cylinder along y from y0 to y1 at height zc."""
    return _prim(
        "cylinder", (x, (y0 + y1) / 2, zc), (r, (y1 - y0) / 2), (np.pi / 2, 0, 0), material, label
    )


def post(
    x: float, y: float, z0: float, z1: float, r: float, material: str, label: str
) -> Primitive:  # noqa: E501
    """A vertical cylinder of radius r from z0 to z1 at (x, y)."""
    return _prim("cylinder", (x, y, (z0 + z1) / 2), (r, (z1 - z0) / 2), (0, 0, 0), material, label)


def _gap(rng: np.random.Generator, w: float) -> tuple[float, float]:
    width = rng.uniform(*WALL_GAP)
    centre = rng.uniform(-min(WALL_GAP_CENTRE, w - width / 2), min(WALL_GAP_CENTRE, w - width / 2))
    return centre - width / 2, centre + width / 2


# --- Walls: a gap in y ---------------------------------------------------------------------


def partition_wall(frame: Frame, rng: np.random.Generator, material: str) -> list[Primitive]:
    """Office partition panels floor to ceiling across the corridor, one gap with door posts."""
    x, w, z0, z1 = frame
    g0, g1 = _gap(rng, w)
    t, label = rng.uniform(0.08, 0.2), "partition_wall"
    prims = []
    for a, b in ((-w, g0), (g1, w)):
        edges = np.linspace(a, b, max(1, round((b - a) / 2.0)) + 1)
        for c0, c1 in zip(edges[:-1], edges[1:], strict=True):
            prims.append(box_between((x - t, c0, z0), (x + t, c1 - 0.03, z1), material, label))
    for y in (g0, g1):
        prims.append(
            box_between((x - 0.12, y - 0.06, z0), (x + 0.12, y + 0.06, z1), material, label)
        )
    return prims


def glass_screen(frame: Frame, rng: np.random.Generator, material: str) -> list[Primitive]:
    """Framed screens floor to ceiling: mullions every ~1.5 m, a transom, one open bay."""
    x, w, z0, z1 = frame
    g0, g1 = _gap(rng, w)
    label, t = "glass_screen", 0.05
    zt = z0 + rng.uniform(2.6, 3.2)
    prims = []
    for a, b in ((-w, g0), (g1, w)):
        edges = np.linspace(a, b, max(1, round((b - a) / 1.5)) + 1)
        prims.append(box_between((x - t, a, z0), (x + t, b, z1), material, label))
        prims += [post(x, y, z0, z1, 0.07, material, label) for y in edges if abs(y) < w - 0.1]
    prims.append(box_between((x - 0.1, -w, zt), (x + 0.1, w, zt + 0.15), material, label))
    prims.append(
        box_between((x - t, g0, zt + 0.15), (x + t, g1, z1), material, label)
    )  # above the bay
    return prims


# --- Low barriers: fly over ----------------------------------------------------------------


def counter(frame: Frame, rng: np.random.Generator, material: str) -> list[Primitive]:
    """A long counter across the corridor, with a top slab and a plinth: fly over it."""
    x, w, z0, _ = frame
    top = z0 + rng.uniform(*LOW_TOP)
    d, label = rng.uniform(0.3, 0.6), "counter"
    return [
        box_between((x - d, -w, z0 + 0.1), (x + d, w, top - 0.05), material, label),
        box_between((x - d - 0.08, -w, top - 0.05), (x + d + 0.08, w, top), material, label),
        box_between((x - d + 0.05, -w, z0), (x + d - 0.05, w, z0 + 0.1), material, label),
    ]


def barrier_rail(frame: Frame, rng: np.random.Generator, material: str) -> list[Primitive]:
    """Crowd-control barriers across the corridor on a hoarding: posts, rails, panels."""
    x, w, z0, _ = frame
    top = z0 + rng.uniform(*LOW_TOP)
    label = "barrier_rail"
    prims = [box_between((x - 0.05, -w, z0), (x + 0.05, w, top - 0.25), material, label)]
    prims += [post(x, y, z0, top, 0.05, material, label) for y in np.linspace(-w, w, 9)[1:-1]]
    prims.append(_bar_y(x, -w, w, top - 0.04, 0.04, material, label))
    prims.append(_bar_y(x, -w, w, top - 0.6, 0.03, material, label))
    return prims


# --- High barriers: fly under --------------------------------------------------------------


def hanging_panel(frame: Frame, rng: np.random.Generator, material: str) -> list[Primitive]:
    """A bulkhead hanging from the ceiling across the corridor, with a lip: fly under it."""
    x, w, z0, z1 = frame
    bottom = z0 + rng.uniform(*HIGH_BOTTOM)
    label = "hanging_panel"
    return [
        box_between((x - 0.1, -w, bottom + 0.15), (x + 0.1, w, z1), material, label),
        box_between((x - 0.25, -w, bottom), (x + 0.25, w, bottom + 0.15), material, label),
    ]


def banner(frame: Frame, rng: np.random.Generator, material: str) -> list[Primitive]:
    """Banners side by side from a ceiling rail, each weighted by a bar: fly under them."""
    x, w, z0, z1 = frame
    bottom = z0 + rng.uniform(*HIGH_BOTTOM)
    label = "banner"
    edges = np.linspace(-w, w, int(rng.integers(3, 6)) + 1)
    prims = [_bar_y(x, -w, w, z1 - 0.1, 0.06, material, label)]
    for c0, c1 in zip(edges[:-1], edges[1:], strict=True):
        low = bottom + rng.uniform(0.0, 0.3)
        prims.append(
            box_between(
                (x - 0.02, c0 + 0.02, low + 0.05), (x + 0.02, c1 - 0.02, z1 - 0.1), material, label
            )
        )
        prims.append(_bar_y(x, c0 + 0.02, c1 - 0.02, low + 0.05, 0.05, material, label))
    return prims


# --- Beams: fly over or under --------------------------------------------------------------


def duct(frame: Frame, rng: np.random.Generator, material: str) -> list[Primitive]:
    """A rectangular ventilation duct across the corridor on hangers from the ceiling."""
    x, w, z0, z1 = frame
    zc, hh = z0 + rng.uniform(*BEAM_CENTRE), rng.uniform(*BEAM_HALF)
    d, label = rng.uniform(0.3, 0.6), "duct"
    prims = [box_between((x - d, -w, zc - hh), (x + d, w, zc + hh), material, label)]
    prims += [post(x, y, zc + hh, z1, 0.02, material, label) for y in np.linspace(-w, w, 6)[1:-1]]
    return prims


def pipe_rack(frame: Frame, rng: np.random.Generator, material: str) -> list[Primitive]:
    """Two or three pipes across the corridor, stacked, on a hanger frame."""
    x, w, z0, z1 = frame
    zc, hh = z0 + rng.uniform(*BEAM_CENTRE), rng.uniform(*BEAM_HALF)
    n, label = int(rng.integers(2, 4)), "pipe_rack"
    r = hh / n
    prims = [
        _bar_y(x, -w, w, z, r, material, label) for z in np.linspace(zc - hh + r, zc + hh - r, n)
    ]
    for y in np.linspace(-w, w, 5)[1:-1]:
        prims.append(post(x + r + 0.05, y, zc - hh, z1, 0.03, material, label))
    return prims


BUILDERS: dict[str, Callable[[Frame, np.random.Generator, str], list[Primitive]]] = {
    "partition_wall": partition_wall,
    "glass_screen": glass_screen,
    "counter": counter,
    "barrier_rail": barrier_rail,
    "hanging_panel": hanging_panel,
    "banner": banner,
    "duct": duct,
    "pipe_rack": pipe_rack,
}
ALL_KINDS = tuple(BUILDERS)


def build_barrier(
    kind: str,
    x: float,
    rng: np.random.Generator,
    material: str,
    half_width: float = paper.CORRIDOR_WIDTH / 2,
    floor_z: float = paper.FLOOR_Z,
    ceiling_z: float = paper.FLOOR_Z + paper.CORRIDOR_HEIGHT,
) -> list[Primitive]:
    """The primitives of one barrier of `kind` at x across the corridor (opening from rng)."""
    if kind not in BUILDERS:
        raise ValueError(f"unknown barrier kind {kind!r}; valid: {ALL_KINDS}")
    return BUILDERS[kind](
        (float(x), float(half_width), float(floor_z), float(ceiling_z)), rng, material
    )
