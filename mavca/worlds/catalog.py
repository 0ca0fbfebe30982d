"""The object catalog: recognisable multi-part bodies built from boxes, cylinders and spheres.

Each builder describes one object in its own frame (origin on the floor, z up, metres, scale 1)
and `build_object` scales, rotates (yaw) and places it. Corridor objects take one material for
all their parts, so that a held-out corridor shows held-out materials only; outdoor objects may
fix some parts (a tree's foliage, a goal's white frame).

The requested line runs 2 m above the floor. Tall types are sized (>= 2.5 m at scale 1) so that
even at the smallest scale (0.7) they block a MAV flying on the line; low ones can be flown over.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from mavca import paper
from mavca.worlds.primitives import Primitive, cached_rotation, rpy_to_matrix  # noqa: F401

HALF_PI = math.pi / 2
SIGN_BOTTOM = 1.5  # hanging signs reach down to 1.5 m above the floor, i.e. to z = -0.5 [m]


@dataclass(frozen=True)
class Part:
    """A primitive in the object's own frame; material None means "the object's material"."""

    kind: str
    centre: tuple[float, float, float]
    size: tuple[float, ...]
    rpy: tuple[float, float, float] = (0.0, 0.0, 0.0)
    material: str | None = None


Vec3 = tuple[float, float, float]
NO_TURN: Vec3 = (0.0, 0.0, 0.0)


def box(
    x: float,
    y: float,
    z: float,
    hx: float,
    hy: float,
    hz: float,
    rpy: Vec3 = NO_TURN,
    material: str | None = None,
) -> Part:
    """Box by centre and half extents."""
    return Part("box", (x, y, z), (hx, hy, hz), rpy, material)


def block(
    x0: float, x1: float, y0: float, y1: float, z0: float, z1: float, material: str | None = None
) -> Part:
    """Axis-aligned box by its corner coordinates."""
    centre = ((x0 + x1) / 2, (y0 + y1) / 2, (z0 + z1) / 2)
    return box(*centre, (x1 - x0) / 2, (y1 - y0) / 2, (z1 - z0) / 2, material=material)


def cyl(
    x: float,
    y: float,
    z: float,
    r: float,
    hh: float,
    rpy: Vec3 = NO_TURN,
    material: str | None = None,
) -> Part:
    """Cylinder by centre, radius and half height (axis = local z before rpy)."""
    return Part("cylinder", (x, y, z), (r, hh), rpy, material)


def post(x: float, y: float, z0: float, z1: float, r: float, material: str | None = None) -> Part:
    """Vertical cylinder from z0 to z1."""
    return cyl(x, y, (z0 + z1) / 2, r, (z1 - z0) / 2, material=material)


def rod(p0: Vec3, p1: Vec3, r: float, material: str | None = None) -> Part:
    """Cylinder between two points (any direction)."""
    a, b = np.asarray(p0, float), np.asarray(p1, float)
    d = b - a
    pitch = math.atan2(math.hypot(d[0], d[1]), d[2])  # tilt of the axis away from +z
    yaw = math.atan2(d[1], d[0])
    centre = tuple(float(v) for v in (a + b) / 2)
    return cyl(*centre, r, float(np.linalg.norm(d)) / 2, rpy=(0.0, pitch, yaw), material=material)


def ball(x: float, y: float, z: float, r: float, material: str | None = None) -> Part:
    """Sphere by centre and radius."""
    return Part("sphere", (x, y, z), (r,), NO_TURN, material)


def scaled(parts: list[Part], s: float) -> list[Part]:
    """Uniformly scale parts about the object's origin."""
    return [
        Part(
            p.kind, tuple(s * c for c in p.centre), tuple(s * v for v in p.size), p.rpy, p.material
        )
        for p in parts
    ]


# --- Training types ----------------------------------------------------------------------


def _chair(s: float, room_h: float) -> list[Part]:
    """Four legs, a seat, two back uprights and a backrest."""
    parts = [post(sx * 0.2, sy * 0.2, 0.0, 0.43, 0.022) for sx in (-1, 1) for sy in (-1, 1)]
    parts.append(block(-0.24, 0.24, -0.24, 0.24, 0.43, 0.48))
    parts += [post(-0.2, sy * 0.2, 0.48, 0.95, 0.022) for sy in (-1, 1)]
    parts.append(block(-0.24, -0.2, -0.24, 0.24, 0.72, 0.95))
    return scaled(parts, s)


def _desk(s: float, room_h: float) -> list[Part]:
    """Desk top on four legs, with a drawer block under one end."""
    parts = [block(-0.7, 0.7, -0.38, 0.38, 0.72, 0.76)]
    parts += [
        block(sx * 0.66 - 0.03, sx * 0.66 + 0.03, sy * 0.34 - 0.03, sy * 0.34 + 0.03, 0.0, 0.72)
        for sx in (-1, 1)
        for sy in (-1, 1)
    ]
    parts.append(block(0.22, 0.6, -0.3, 0.3, 0.3, 0.72))
    return scaled(parts, s)


def _column(s: float, room_h: float) -> list[Part]:
    """Floor-to-ceiling round column with a square base and capital (height not scaled)."""
    r = 0.35 * s
    return [
        block(-0.5 * s, 0.5 * s, -0.5 * s, 0.5 * s, 0.0, 0.3),
        post(0.0, 0.0, 0.3, room_h - 0.3, r),
        block(-0.5 * s, 0.5 * s, -0.5 * s, 0.5 * s, room_h - 0.3, room_h),
    ]


def _shelf(s: float, room_h: float) -> list[Part]:
    """Open shelving unit: two side panels, six boards, a few boxes on the boards."""
    h, w, d = 2.7, 0.8, 0.22
    parts = [block(-d, d, sy * w - 0.02, sy * w + 0.02, 0.0, h) for sy in (-1, 1)]
    levels = np.linspace(0.1, h - 0.02, 6)
    parts += [block(-d, d, -w, w, z - 0.02, z + 0.02) for z in levels]
    for i, z in enumerate(levels[:-1]):
        y0 = -w + 0.1 + 0.25 * (i % 3)
        parts.append(block(-d + 0.03, d - 0.03, y0, y0 + 0.3, z + 0.02, z + 0.3))
    return scaled(parts, s)


def _couch(s: float, room_h: float) -> list[Part]:
    """Seat block, backrest, two armrests and four feet."""
    parts = [post(sx * 0.9, sy * 0.38, 0.0, 0.1, 0.04) for sx in (-1, 1) for sy in (-1, 1)]
    parts.append(block(-0.95, 0.95, -0.45, 0.45, 0.1, 0.45))
    parts.append(block(-0.95, 0.95, -0.45, -0.25, 0.45, 0.9))
    parts += [block(sx * 0.95 - 0.1, sx * 0.95 + 0.1, -0.45, 0.45, 0.45, 0.65) for sx in (-1, 1)]
    return scaled(parts, s)


def _cabinet(s: float, room_h: float) -> list[Part]:
    """Tall two-door cabinet on a plinth, with door panels and handles."""
    parts = [block(-0.28, 0.28, -0.5, 0.5, 0.0, 0.1), block(-0.3, 0.3, -0.55, 0.55, 0.1, 2.55)]
    parts += [block(0.3, 0.32, sy * 0.27 - 0.24, sy * 0.27 + 0.24, 0.2, 2.45) for sy in (-1, 1)]
    parts += [post(0.34, sy * 0.06, 1.1, 1.5, 0.015) for sy in (-1, 1)]
    parts.append(block(-0.32, 0.32, -0.57, 0.57, 2.55, 2.62))
    return scaled(parts, s)


def _crate_stack(s: float, room_h: float) -> list[Part]:
    """Two crates side by side, one on top of them, a smaller one on top of that."""
    parts = [box(0.0, sy * 0.52, 0.5, 0.5, 0.5, 0.5) for sy in (-1, 1)]
    parts.append(box(0.05, 0.1, 1.5, 0.5, 0.5, 0.5, rpy=(0.0, 0.0, 0.2)))
    parts.append(box(0.0, 0.0, 2.35, 0.35, 0.35, 0.35, rpy=(0.0, 0.0, -0.35)))
    return scaled(parts, s)


def _lamp(s: float, room_h: float) -> list[Part]:
    """Floor lamp: weighted base, pole, shade."""
    parts = [post(0.0, 0.0, 0.0, 0.05, 0.28), post(0.0, 0.0, 0.05, 2.35, 0.03)]
    parts.append(post(0.0, 0.0, 2.25, 2.6, 0.3))
    return scaled(parts, s)


def _locker(s: float, room_h: float) -> list[Part]:
    """A bank of three tall lockers with doors, vents and a top cornice."""
    parts = [block(-0.25, 0.25, -0.66, 0.66, 0.0, 2.5)]
    for i in range(3):
        yc = -0.44 + 0.44 * i
        parts.append(block(0.25, 0.27, yc - 0.2, yc + 0.2, 0.08, 2.42))
        parts.append(block(0.27, 0.28, yc - 0.12, yc + 0.12, 2.1, 2.3))
        parts.append(post(0.29, yc + 0.14, 1.2, 1.35, 0.012))
    parts.append(block(-0.27, 0.27, -0.68, 0.68, 2.5, 2.56))
    return scaled(parts, s)


def _partition(s: float, room_h: float) -> list[Part]:
    """Free-standing office partition: a tall panel in a frame on two feet."""
    parts = [block(-0.03, 0.03, -0.9, 0.9, 0.12, 2.5)]
    parts += [block(-0.05, 0.05, sy * 0.95 - 0.05, sy * 0.95 + 0.05, 0.0, 2.55) for sy in (-1, 1)]
    parts += [block(-0.35, 0.35, sy * 0.95 - 0.05, sy * 0.95 + 0.05, 0.0, 0.06) for sy in (-1, 1)]
    return scaled(parts, s)


# --- Held-out types (TU only) ------------------------------------------------------------


def _piano(s: float, room_h: float) -> list[Part]:
    """Grand piano: straight bass side, curved treble side, three legs, keyboard, propped lid
    and a bench."""
    top, lid_angle = 0.98, 0.55
    parts = [block(-0.3, 0.8, -0.75, 0.75, 0.65, top), cyl(0.85, 0.05, 0.815, 0.7, 0.165)]
    parts.append(block(0.8, 1.75, -0.75, -0.15, 0.65, top))
    parts += [post(x, y, 0.0, 0.65, 0.06) for x, y in ((-0.15, -0.6), (-0.15, 0.6), (1.5, -0.4))]
    parts.append(block(-0.55, -0.3, -0.72, 0.72, 0.68, 0.8))
    yc, zc = -0.75 + 0.75 * math.cos(lid_angle), top + 0.75 * math.sin(lid_angle)
    parts.append(box(0.7, yc, zc, 0.95, 0.75, 0.015, rpy=(lid_angle, 0.0, 0.0)))
    parts.append(post(0.7, 0.55, top, top + 1.3 * math.sin(lid_angle) - 0.02, 0.012))
    parts.append(block(-1.15, -0.8, -0.4, 0.4, 0.0, 0.5))
    return scaled(parts, s)


def _sofa_bed(s: float, room_h: float) -> list[Part]:
    """Unfolded sofa bed: frame, mattress, backrest, arms and two pillows."""
    parts = [block(-1.0, 1.0, -0.8, 0.8, 0.05, 0.3), block(-0.95, 0.95, -0.75, 0.75, 0.3, 0.5)]
    parts.append(block(-1.0, 1.0, -0.8, -0.6, 0.3, 0.95))
    parts += [block(sx * 1.0 - 0.12, sx * 1.0 + 0.12, -0.8, 0.8, 0.05, 0.7) for sx in (-1, 1)]
    parts += [box(sx * 0.45, -0.42, 0.6, 0.3, 0.15, 0.1, rpy=(0.3, 0.0, 0.0)) for sx in (-1, 1)]
    parts += [post(sx * 0.9, sy * 0.7, 0.0, 0.05, 0.04) for sx in (-1, 1) for sy in (-1, 1)]
    return scaled(parts, s)


def _plant_pot(s: float, room_h: float) -> list[Part]:
    """A potted tree: pot with rim, trunk, a crown of foliage balls."""
    parts = [post(0.0, 0.0, 0.0, 0.7, 0.38), post(0.0, 0.0, 0.65, 0.75, 0.43)]
    parts.append(post(0.0, 0.0, 0.75, 1.9, 0.06))
    crown = (
        (0.0, 0.0, 2.2, 0.55),
        (0.35, 0.2, 1.95, 0.4),
        (-0.3, 0.25, 2.0, 0.42),
        (0.05, -0.35, 2.05, 0.4),
        (0.0, 0.05, 2.6, 0.38),
    )
    parts += [ball(x, y, z, r) for x, y, z, r in crown]
    return scaled(parts, s)


def _hanging_sign(s: float, room_h: float) -> list[Part]:
    """A sign board on two rods from the ceiling; its bottom edge hangs 1.5 m above the floor."""
    w, h, t = 1.3 * s, 0.7 * s, 0.05 * s
    z0 = SIGN_BOTTOM
    parts = [block(-t, t, -w, w, z0, z0 + 2 * h)]
    parts += [post(0.0, sy * 0.8 * w, z0 + 2 * h, room_h, 0.02 * s) for sy in (-1, 1)]
    parts += [
        block(
            -0.1 * s, 0.1 * s, sy * 0.8 * w - 0.1 * s, sy * 0.8 * w + 0.1 * s, room_h - 0.04, room_h
        )
        for sy in (-1, 1)
    ]
    parts.append(block(-t - 0.02, t + 0.02, -w - 0.04, w + 0.04, z0 + 2 * h - 0.06, z0 + 2 * h))
    return parts


def _arch(s: float, room_h: float) -> list[Part]:
    """Two pillars on bases, a lintel and a keystone: a gate one can fly through."""
    parts = [block(-0.35, 0.35, sy * 1.55 - 0.35, sy * 1.55 + 0.35, 0.0, 0.3) for sy in (-1, 1)]
    parts += [block(-0.25, 0.25, sy * 1.55 - 0.25, sy * 1.55 + 0.25, 0.3, 3.0) for sy in (-1, 1)]
    parts.append(block(-0.35, 0.35, -2.0, 2.0, 3.0, 3.5))
    parts.append(block(-0.38, 0.38, -0.25, 0.25, 2.85, 3.6))
    return scaled(parts, s)


def _barrel_cluster(s: float, room_h: float) -> list[Part]:
    """Standing barrels stacked 3-2-1, each with two hoops."""
    parts = []
    r, hh = 0.3, 0.43
    for tier, ys in enumerate(((-0.62, 0.0, 0.62), (-0.31, 0.31), (0.0,))):
        zc = hh + tier * 2 * hh
        for y in ys:
            parts.append(cyl(0.0, y, zc, r, hh))
            parts += [cyl(0.0, y, zc + dz, r + 0.015, 0.03) for dz in (-0.22, 0.22)]
    return scaled(parts, s)


def _vending_machine(s: float, room_h: float) -> list[Part]:
    """Tall vending machine: cabinet, glass front, keypad, delivery slot, lit header."""
    parts = [block(-0.4, 0.4, -0.5, 0.5, 0.0, 2.4), block(0.4, 0.43, -0.45, 0.2, 0.7, 2.1)]
    parts.append(block(0.4, 0.45, 0.26, 0.44, 1.2, 1.7))
    parts.append(block(0.4, 0.47, -0.4, 0.15, 0.15, 0.45))
    parts.append(block(-0.42, 0.48, -0.52, 0.52, 2.4, 2.7))
    return scaled(parts, s)


def _statue(s: float, room_h: float) -> list[Part]:
    """A figure on a plinth: legs, torso, arms, head."""
    parts = [block(-0.45, 0.45, -0.45, 0.45, 0.0, 1.1), block(-0.5, 0.5, -0.5, 0.5, 1.1, 1.2)]
    parts += [post(0.0, sy * 0.12, 1.2, 1.95, 0.09) for sy in (-1, 1)]
    parts.append(post(0.0, 0.0, 1.95, 2.55, 0.2))
    parts.append(rod((0.0, -0.22, 2.5), (0.15, -0.45, 2.0), 0.06))
    parts.append(rod((0.0, 0.22, 2.5), (0.1, 0.35, 3.0), 0.06))
    parts.append(ball(0.0, 0.0, 2.75, 0.17))
    return scaled(parts, s)


def _pipe_riser(s: float, room_h: float) -> list[Part]:
    """A vertical pipe from floor to ceiling with flanges every ~2.5 m (height not scaled)."""
    r = 0.3 * s
    parts = [post(0.0, 0.0, 0.0, room_h, r)]
    parts += [cyl(0.0, 0.0, z, r + 0.06, 0.04) for z in np.arange(0.5, room_h - 0.2, 2.5)]
    return parts


# --- Outdoor types: football pitch (FP) --------------------------------------------------


def _concrete_box(s: float, room_h: float) -> list[Part]:
    """One concrete cube, 1.5 m at scale 1 (1.05-2.1 m over the scale range)."""
    return scaled([block(-0.75, 0.75, -0.75, 0.75, 0.0, 1.5)], s)


def _box_stack(s: float, room_h: float) -> list[Part]:
    """Two cubes stacked, the top one smaller and turned."""
    parts = [block(-0.75, 0.75, -0.75, 0.75, 0.0, 1.5)]
    parts.append(box(0.1, -0.05, 2.05, 0.55, 0.55, 0.55, rpy=(0.0, 0.0, 0.4)))
    return scaled(parts, s)


def _box_pyramid(s: float, room_h: float) -> list[Part]:
    """Two cubes side by side and one across them on top."""
    parts = [block(-0.6, 0.6, sy * 0.62 - 0.6, sy * 0.62 + 0.6, 0.0, 1.2) for sy in (-1, 1)]
    parts.append(box(0.0, 0.0, 1.8, 0.6, 0.6, 0.6, rpy=(0.0, 0.0, 0.15)))
    return scaled(parts, s)


def _box_barricade(s: float, room_h: float) -> list[Part]:
    """Cubes stacked in a stepped wall, five, four and three wide: 7.5 m wide and 4.2 m high at
    scale 1, the kind of wide obstacle in front of which a potential field meets a local minimum
    and that cannot be hopped over in a few steps."""
    parts = []
    for level, (n, z0) in enumerate(((5, 0.0), (4, 1.5), (3, 2.9))):
        half = 0.75 - 0.05 * level
        for k in range(n):
            y = (k - (n - 1) / 2) * 1.5
            parts.append(block(-half, half, y - half, y + half, z0, z0 + 2 * half))
    return scaled(parts, s)


def _football_goal(s: float, room_h: float) -> list[Part]:
    """A 7.32 x 2.44 m goal, mouth facing +x: posts, crossbar, back frame (white)."""
    white, hw, h, d = "painted_white", 3.66, 2.44, 2.0
    parts = [post(0.0, sy * hw, 0.0, h, 0.06, white) for sy in (-1, 1)]
    parts.append(rod((0.0, -hw, h), (0.0, hw, h), 0.06, white))
    parts += [rod((0.0, sy * hw, h), (-d, sy * hw, 0.0), 0.03, white) for sy in (-1, 1)]
    parts.append(rod((-d, -hw, 0.03), (-d, hw, 0.03), 0.03, white))
    return parts


# --- Outdoor types: playground (PG) ------------------------------------------------------


def _slide(s: float, room_h: float) -> list[Part]:
    """Platform on four posts with a roof, a ladder behind and an inclined chute in front."""
    parts = [post(sx * 0.5, sy * 0.5, 0.0, 2.6, 0.05) for sx in (-1, 1) for sy in (-1, 1)]
    parts.append(block(-0.55, 0.55, -0.55, 0.55, 1.45, 1.5))
    parts.append(box(0.0, 0.0, 2.7, 0.65, 0.65, 0.1))
    parts += [block(-0.55, 0.55, sy * 0.5 - 0.02, sy * 0.5 + 0.02, 1.9, 1.95) for sy in (-1, 1)]
    parts += [rod((-0.5, sy * 0.3, 1.5), (-1.3, sy * 0.3, 0.0), 0.03) for sy in (-1, 1)]
    for k in range(1, 5):
        t = k / 5.0
        parts.append(
            rod((-0.5 - 0.8 * t, -0.3, 1.5 * (1 - t)), (-0.5 - 0.8 * t, 0.3, 1.5 * (1 - t)), 0.02)
        )
    angle = math.atan2(1.3, 2.6)
    parts.append(box(1.85, 0.0, 0.8, 1.45, 0.3, 0.02, rpy=(0.0, angle, 0.0)))
    parts += [box(1.85, sy * 0.3, 0.88, 1.45, 0.02, 0.08, rpy=(0.0, angle, 0.0)) for sy in (-1, 1)]
    return scaled(parts, s)


def _swing(s: float, room_h: float) -> list[Part]:
    """A-frame swing: top beam, splayed legs, two seats on ropes."""
    h, half = 2.5, 1.5
    parts = [rod((0.0, -half, h), (0.0, half, h), 0.06)]
    for sy in (-1, 1):
        parts += [
            rod((0.0, sy * half, h), (sx * 0.9, sy * (half + 0.1), 0.0), 0.05) for sx in (-1, 1)
        ]
    for yc in (-0.7, 0.7):
        parts.append(box(0.0, yc, 0.5, 0.12, 0.25, 0.02, material="rubber"))
        parts += [post(0.0, yc + dy, 0.52, h - 0.05, 0.012) for dy in (-0.22, 0.22)]
    return scaled(parts, s)


def _climbing_frame(s: float, room_h: float) -> list[Part]:
    """A 2.4 m jungle-gym cube: a 3 x 3 grid of uprights, rungs along x and y at three levels."""
    parts = []
    coords = (-1.2, 0.0, 1.2)
    for x in coords:
        for y in coords:
            parts.append(post(x, y, 0.0, 2.4, 0.035))
    for z in (0.8, 1.6, 2.4):
        for c in coords:
            parts.append(rod((-1.2, c, z), (1.2, c, z), 0.03))
            parts.append(rod((c, -1.2, z), (c, 1.2, z), 0.03))
    return scaled(parts, s)


def _bench(s: float, room_h: float) -> list[Part]:
    """Park bench: three seat slats, two back slats, two side frames."""
    parts = [block(-0.9, 0.9, y - 0.06, y + 0.06, 0.42, 0.46) for y in (-0.15, 0.0, 0.15)]
    parts += [box(0.0, -0.25, z, 0.9, 0.02, 0.06, rpy=(0.15, 0.0, 0.0)) for z in (0.62, 0.8)]
    for sx in (-0.8, 0.8):
        parts += [block(sx - 0.03, sx + 0.03, y - 0.03, y + 0.03, 0.0, 0.42) for y in (-0.2, 0.2)]
        parts.append(block(sx - 0.03, sx + 0.03, -0.28, -0.22, 0.42, 0.88))
    return scaled(parts, s)


def _seesaw(s: float, room_h: float) -> list[Part]:
    """Pivot block, tilted beam, a seat and a handle at each end."""
    tilt = 0.18
    parts = [
        block(-0.2, 0.2, -0.25, 0.25, 0.0, 0.5),
        box(0.0, 0.0, 0.55, 1.8, 0.15, 0.05, rpy=(0.0, tilt, 0.0)),
    ]
    for sx in (-1, 1):
        x, z = sx * 1.5 * math.cos(tilt), 0.55 - sx * 1.5 * math.sin(tilt)
        parts.append(box(x, 0.0, z + 0.06, 0.2, 0.18, 0.03, rpy=(0.0, tilt, 0.0)))
        parts.append(post(x - sx * 0.3, 0.0, z, z + 0.4, 0.025))
    return scaled(parts, s)


def _playhouse(s: float, room_h: float) -> list[Part]:
    """Small house: three walls, a front wall with a doorway, a pitched roof."""
    w, d, h = 0.9, 0.9, 1.5
    parts = [block(-d, -d + 0.06, -w, w, 0.0, h), block(-d, d, -w, -w + 0.06, 0.0, h)]
    parts.append(block(-d, d, w - 0.06, w, 0.0, h))
    parts += [block(d - 0.06, d, -w, -0.35, 0.0, h), block(d - 0.06, d, 0.35, w, 0.0, h)]
    parts.append(block(d - 0.06, d, -0.35, 0.35, 1.15, h))
    roof = math.radians(35)
    half_span = (w + 0.15) / math.cos(roof) / 2
    for sy in (-1, 1):
        yc = sy * (w + 0.15) / 2
        zc = h + (w + 0.15) / 2 * math.tan(roof)
        parts.append(box(0.0, yc, zc, d + 0.15, half_span, 0.04, rpy=(-sy * roof, 0.0, 0.0)))
    return scaled(parts, s)


def _roundabout(s: float, room_h: float) -> list[Part]:
    """Merry-go-round: turntable disc, centre post, four handle hoops."""
    parts = [post(0.0, 0.0, 0.0, 0.25, 0.2), post(0.0, 0.0, 0.25, 0.33, 1.1)]
    parts.append(post(0.0, 0.0, 0.33, 1.0, 0.05))
    for k in range(4):
        a = k * HALF_PI
        tip = (0.9 * math.cos(a), 0.9 * math.sin(a))
        parts.append(rod((0.0, 0.0, 1.0), (tip[0], tip[1], 0.9), 0.025))
        parts.append(post(tip[0], tip[1], 0.33, 0.9, 0.025))
    return scaled(parts, s)


def _tree(s: float, room_h: float) -> list[Part]:
    """Tree: bark trunk with two branches, a crown of foliage balls (canopy from ~2.3 m up)."""
    bark, leaves = "bark", "foliage"
    parts = [post(0.0, 0.0, 0.0, 3.2, 0.18, bark)]
    parts += [rod((0.0, 0.0, 2.4), (0.7 * sx, 0.3 * sx, 3.3), 0.08, bark) for sx in (-1, 1)]
    crown = (
        (0.0, 0.0, 3.8, 1.3),
        (0.8, 0.4, 3.4, 0.9),
        (-0.8, -0.3, 3.5, 0.95),
        (0.2, -0.8, 3.3, 0.85),
        (-0.2, 0.7, 4.3, 0.8),
    )
    parts += [ball(x, y, z, r, leaves) for x, y, z, r in crown]
    return scaled(parts, s)


Builder = Callable[[float, float], list[Part]]

_BUILDERS: dict[str, Builder] = {
    "chair": _chair,
    "desk": _desk,
    "column": _column,
    "shelf": _shelf,
    "couch": _couch,
    "cabinet": _cabinet,
    "crate_stack": _crate_stack,
    "lamp": _lamp,
    "locker": _locker,
    "partition": _partition,
    "piano": _piano,
    "sofa_bed": _sofa_bed,
    "plant_pot": _plant_pot,
    "hanging_sign": _hanging_sign,
    "arch": _arch,
    "barrel_cluster": _barrel_cluster,
    "vending_machine": _vending_machine,
    "statue": _statue,
    "pipe_riser": _pipe_riser,
    "concrete_box": _concrete_box,
    "box_stack": _box_stack,
    "box_pyramid": _box_pyramid,
    "box_barricade": _box_barricade,
    "football_goal": _football_goal,
    "slide": _slide,
    "swing": _swing,
    "climbing_frame": _climbing_frame,
    "bench": _bench,
    "seesaw": _seesaw,
    "playhouse": _playhouse,
    "roundabout": _roundabout,
    "tree": _tree,
}

TRAIN_TYPES = (
    "chair",
    "desk",
    "column",
    "shelf",
    "couch",
    "cabinet",
    "crate_stack",
    "lamp",
    "locker",
    "partition",
)
HELDOUT_TYPES = (
    "piano",
    "sofa_bed",
    "plant_pot",
    "hanging_sign",
    "arch",
    "barrel_cluster",
    "vending_machine",
    "statue",
    "pipe_riser",
)
FP_TYPES = ("concrete_box", "box_stack", "box_pyramid", "box_barricade")  # on the pitch
PG_TYPES = (
    "slide",
    "swing",
    "climbing_frame",
    "bench",
    "seesaw",
    "playhouse",
    "roundabout",
    "tree",
)
OUTDOOR_TYPES = FP_TYPES + ("football_goal",) + PG_TYPES
ALL_TYPES = tuple(_BUILDERS)


def check_type(type_name: str) -> str:
    """Return type_name if it is in the catalog, else raise ValueError naming the valid ones."""
    if type_name not in _BUILDERS:
        raise ValueError(f"unknown object type {type_name!r}; valid: {ALL_TYPES}")
    return type_name


def build_object(
    type_name: str,
    x: float,
    y: float,
    yaw: float,
    scale: float,
    material: str,
    floor_z: float = paper.FLOOR_Z,
    ceiling_z: float = paper.FLOOR_Z + paper.CORRIDOR_HEIGHT,
) -> list[Primitive]:
    """The primitives of one object standing at (x, y) on the floor, turned by yaw [rad].

    scale multiplies every dimension (floor-to-ceiling and ceiling-hung types keep their span).
    Every part is labelled type_name and takes `material` unless the type fixes it.
    """
    check_type(type_name)
    if scale <= 0:
        raise ValueError(f"scale must be positive, got {scale}")
    parts = _BUILDERS[type_name](float(scale), float(ceiling_z - floor_z))
    rot = cached_rotation(0.0, 0.0, float(yaw))
    origin = np.array([x, y, floor_z], dtype=float)
    prims = []
    for p in parts:
        centre = origin + rot @ np.asarray(p.centre, dtype=float)
        rpy = _yawed(p.rpy, yaw)
        prims.append(
            Primitive(
                p.kind,
                tuple(centre.tolist()),
                tuple(map(float, p.size)),
                rpy,
                p.material or material,
                type_name,
            )
        )
    return prims


def _yawed(rpy: tuple[float, float, float], yaw: float) -> tuple[float, float, float]:
    """rpy of Rz(yaw) @ R(rpy): with R = Rz Ry Rx, a world yaw simply adds to the part's yaw."""
    roll, pitch, part_yaw = rpy
    total = math.remainder(part_yaw + yaw, 2 * math.pi)
    return (float(roll), float(pitch), float(total))
