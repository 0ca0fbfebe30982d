"""Free lanes: the straight paths along x that a MAV could fly without meeting an obstacle.

A lane is a line {(x, y, z): 0 <= x <= x_max} at one (y, z) of a grid over the flyable cross-
section (floor to ceiling, wall to wall, the MAV radius kept off both). It is *free* when the
MAV sphere flying it touches no object. A scene with a free lane can be "solved" by holding that
lane and never looking, which is why the training corridors and TL1-TU4 must have none.

Exact, not sampled: for a convex primitive the closest approach of a line along x is the 2-D
distance from (y, z) to the primitive's shadow on the yz-plane (min over x of a distance to a
convex set). The shadow of a box turned about z only, or of a cylinder along y or z, is its
bounding rectangle; of a sphere or a cylinder along x, a disk; any other shadow is the convex
hull of projected corners (rims of round parts sampled by an inscribed polygon, so a lane is
never reported blocked when it is not). A
primitive counts when its bounding box reaches into 0 <= x <= x_max.
"""

from __future__ import annotations

import math

import numpy as np

from mavca import paper
from mavca.worlds.primitives import STRUCTURE_LABELS, Primitive, World

LANE_SPACING = 0.4  # grid spacing of lanes across the cross-section [m]
RIM_POINTS = 24  # points per rim of a round part whose shadow is not a rectangle


def lane_grid(
    world: World, spacing: float = LANE_SPACING, radius: float = paper.MAV_RADIUS
) -> tuple[np.ndarray, np.ndarray]:
    """(ys, zs): lane coordinates across world.bounds, `radius` in from each side, centred."""
    if spacing <= 0:
        raise ValueError(f"spacing must be positive, got {spacing}")
    (_, y0, z0), (_, y1, z1) = world.bounds
    axes = []
    for lo, hi in ((y0 + radius, y1 - radius), (z0 + radius, z1 - radius)):
        n = int(math.floor((hi - lo) / spacing + 1e-9)) + 1
        start = (lo + hi) / 2 - (n - 1) * spacing / 2
        axes.append(start + spacing * np.arange(n))
    return axes[0], axes[1]


def _shadow_kind(prim: Primitive) -> str:
    """ "rect" when the yz-shadow is exactly the bounding rectangle, "disk" for spheres and
    cylinders along x, else "hull"."""
    if prim.kind == "sphere":
        return "disk"
    if prim.kind == "box":
        roll, pitch = (math.remainder(a, math.pi / 2) for a in prim.rpy[:2])
        return "rect" if abs(roll) < 1e-9 and abs(pitch) < 1e-9 else "hull"
    axis = np.abs(prim.rotation()[:, 2])  # a cylinder: rectangle along y or z, disk along x
    if axis[0] > 1.0 - 1e-9:
        return "disk"
    return "rect" if max(axis[1], axis[2]) > 1.0 - 1e-9 else "hull"


def _shadow_points(prim: Primitive) -> np.ndarray:
    """Points (N, 2) whose convex hull is the (inscribed) yz-shadow of the primitive."""
    c, r = np.asarray(prim.position, float), prim.rotation()
    if prim.kind == "box":
        signs = np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1])).reshape(3, -1).T
        pts = c + (signs * np.asarray(prim.size)) @ r.T
    else:
        radius, hh = prim.size
        t = np.linspace(0.0, 2 * np.pi, RIM_POINTS, endpoint=False)
        rim = np.stack([radius * np.cos(t), radius * np.sin(t), np.zeros_like(t)], axis=1)
        pts = c + np.concatenate([rim + [0, 0, -hh], rim + [0, 0, hh]]) @ r.T
    return pts[:, 1:]


def _hull(points: np.ndarray) -> np.ndarray:
    """Convex hull (counter-clockwise vertices) of 2-D points: Andrew's monotone chain."""
    pts = sorted({(round(float(a), 9), round(float(b), 9)) for a, b in points})
    if len(pts) <= 2:
        return np.array(pts)

    def half(seq: list) -> list:
        out: list = []
        for p in seq:
            while len(out) >= 2 and _cross(out[-2], out[-1], p) <= 0:
                out.pop()
            out.append(p)
        return out

    lower, upper = half(pts), half(pts[::-1])
    return np.array(lower[:-1] + upper[:-1])


def _cross(o: tuple, a: tuple, b: tuple) -> float:
    return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])


def _polygon_distance(points: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """Distance from points (N, 2) to a convex polygon (CCW vertices); 0 inside."""
    a, b = poly, np.roll(poly, -1, axis=0)
    ab = b - a
    ap = points[:, None, :] - a[None]
    t = np.clip(np.einsum("nkj,kj->nk", ap, ab) / np.maximum((ab * ab).sum(1), 1e-18), 0, 1)
    edge = np.linalg.norm(ap - t[..., None] * ab[None], axis=2).min(axis=1)
    inside = np.all(ab[None, :, 0] * ap[..., 1] - ab[None, :, 1] * ap[..., 0] >= 0, axis=1)
    return np.where(inside, 0.0, edge)


def blocked_by(
    prim: Primitive,
    ys: np.ndarray,
    zs: np.ndarray,
    radius: float = paper.MAV_RADIUS,
    box: tuple[np.ndarray, np.ndarray] | None = None,
) -> tuple[slice, slice, np.ndarray] | None:
    """The lanes of the (ys, zs) grid that the primitive blocks, as (rows, cols, mask) of the
    grid window it can reach, or None when it reaches none. box: prim.aabb(), if at hand."""
    lo, hi = prim.aabb() if box is None else box
    i = np.flatnonzero((ys >= lo[1] - radius) & (ys <= hi[1] + radius))
    j = np.flatnonzero((zs >= lo[2] - radius) & (zs <= hi[2] + radius))
    if len(i) == 0 or len(j) == 0:
        return None
    rows, cols = slice(i[0], i[-1] + 1), slice(j[0], j[-1] + 1)
    gy, gz = np.meshgrid(ys[rows], zs[cols], indexing="ij")
    kind = _shadow_kind(prim)
    if kind == "disk":
        d = np.hypot(gy - prim.position[1], gz - prim.position[2]) - prim.size[0]
    elif kind == "rect":
        dy = np.maximum(np.maximum(lo[1] - gy, gy - hi[1]), 0.0)
        dz = np.maximum(np.maximum(lo[2] - gz, gz - hi[2]), 0.0)
        d = np.hypot(dy, dz)
    else:
        poly = _hull(_shadow_points(prim))
        pts = np.stack([gy.ravel(), gz.ravel()], axis=1)
        d = _polygon_distance(pts, poly).reshape(gy.shape)
    return rows, cols, d <= radius


class LaneMap:
    """Which lanes of a world's cross-section are blocked, updated one primitive at a time;
    a primitive counts when its bounding box reaches into 0 <= x <= x_max."""

    def __init__(
        self, world: World, spacing: float = LANE_SPACING, radius: float = paper.MAV_RADIUS
    ) -> None:
        self.ys, self.zs = lane_grid(world, spacing, radius)
        self.radius, self.x_max = radius, world.x_max
        self.blocked = np.zeros((len(self.ys), len(self.zs)), dtype=bool)
        self.first_x = np.full(self.blocked.shape, np.inf)  # where each lane is first blocked

    def add(self, prims: list[Primitive] | tuple[Primitive, ...]) -> None:
        """Block the lanes that these primitives block (rectangle and disk shadows measured
        all at once, elementwise as `blocked_by` measures them; hull shadows one by one)."""
        reaching = [p for p in prims if p.aabb()[1][0] >= 0.0 and p.aabb()[0][0] <= self.x_max]
        kinds = [_shadow_kind(p) for p in reaching]
        flat = [(p, k) for p, k in zip(reaching, kinds, strict=True) if k != "hull"]
        if flat:
            self._mark([p for p, _ in flat], *self._flat_hits(*zip(*flat, strict=True)))
        for prim in (p for p, k in zip(reaching, kinds, strict=True) if k == "hull"):
            hit = blocked_by(prim, self.ys, self.zs, self.radius)
            if hit is not None:
                rows, cols, mask = hit
                iy, iz = np.nonzero(mask)
                self._mark([prim], np.zeros(len(iy), dtype=int), iy + rows.start, iz + cols.start)

    def _flat_hits(
        self, prims: tuple[Primitive, ...], kinds: tuple[str, ...]
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(primitive, y, z) indices of the lanes that rectangle and disk shadows block: the
        distance of `blocked_by`, taken only in its window (lanes within radius of the
        bounding box), where y and z parts meet."""
        lo = np.array([p.aabb()[0] for p in prims])
        hi = np.array([p.aabb()[1] for p in prims])
        r, gy, gz = self.radius, self.ys[None, :], self.zs[None, :]
        y0, y1, z0, z1 = lo[:, 1:2], hi[:, 1:2], lo[:, 2:3], hi[:, 2:3]
        in_y, in_z = (gy >= y0 - r) & (gy <= y1 + r), (gz >= z0 - r) & (gz <= z1 + r)
        n, iy, iz = np.nonzero(in_y[:, :, None] & in_z[:, None, :])
        dy = np.maximum(np.maximum(y0 - gy, gy - y1), 0.0)
        dz = np.maximum(np.maximum(z0 - gz, gz - z1), 0.0)
        d = np.hypot(dy[n, iy], dz[n, iz])
        disk = np.array([k == "disk" for k in kinds])[n]
        if disk.any():
            centre = np.array([p.position[1:] for p in prims])
            radii = np.array([p.size[0] for p in prims])
            m, my, mz = n[disk], iy[disk], iz[disk]
            d[disk] = np.hypot(gy[0, my] - centre[m, 0], gz[0, mz] - centre[m, 1]) - radii[m]
        hit = d <= r
        return n[hit], iy[hit], iz[hit]

    def _mark(self, prims: list[Primitive], n: np.ndarray, iy: np.ndarray, iz: np.ndarray) -> None:
        """Block lanes (iy, iz), each by primitive n; first_x takes the x where the primitive
        starts (at least 0)."""
        self.blocked[iy, iz] = True
        x0 = np.array([max(0.0, float(p.aabb()[0][0])) for p in prims])
        np.minimum.at(self.first_x, (iy, iz), x0[n])

    @property
    def free(self) -> np.ndarray:
        return ~self.blocked


def lane_map(
    world: World, spacing: float = LANE_SPACING, radius: float = paper.MAV_RADIUS
) -> LaneMap:
    """The lanes of `world` blocked by its obstacles (every primitive but the structure)."""
    lanes = LaneMap(world, spacing, radius)
    lanes.add([p for p in world.primitives if p.label not in STRUCTURE_LABELS])
    return lanes


def first_block_x(
    world: World, spacing: float = LANE_SPACING, radius: float = paper.MAV_RADIUS
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(ys, zs, x): for each lane, the x [m] of the first obstacle that blocks it (inf: free)."""
    lanes = lane_map(world, spacing, radius)
    return lanes.ys, lanes.zs, lanes.first_x


def free_lanes(
    world: World, spacing: float = LANE_SPACING, radius: float = paper.MAV_RADIUS
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(ys, zs, free): the lane grid of `world` and a (len(ys), len(zs)) mask of free lanes.

    >>> ys, zs, free = free_lanes(make_world("TL1")); int(free.sum())
    0
    """
    lanes = lane_map(world, spacing, radius)
    return lanes.ys, lanes.zs, lanes.free
