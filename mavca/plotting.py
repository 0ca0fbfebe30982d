"""Figures of worlds: top-down (x, y) and side (x, z) views of the obstacles.

Each primitive is drawn as the convex outline of its projection, coloured by the mean colour of
its material; walls, floors, ceilings and fences are drawn lightly, the requested line dashed.
"""

from __future__ import annotations

import numpy as np
from matplotlib.axes import Axes
from matplotlib.collections import PolyCollection

from mavca.worlds import barriers, materials
from mavca.worlds.primitives import STRUCTURE_LABELS, Primitive, World

STRUCTURE_ALPHA = 0.25  # walls, floors and fences are context, not the obstacles of interest
OBJECT_ALPHA = 0.9
RIM_POINTS = 24  # points per circle when outlining cylinders and spheres


def _surface_points(prim: Primitive) -> np.ndarray:
    """Points (N, 3) whose convex hull is the primitive (exact for boxes, polygonal otherwise)."""
    c, rot = np.asarray(prim.position, dtype=float), prim.rotation()
    if prim.kind == "box":
        signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
        local = signs * np.asarray(prim.size)
    elif prim.kind == "cylinder":
        r, hh = prim.size
        a = np.linspace(0, 2 * np.pi, RIM_POINTS, endpoint=False)
        rim = np.stack([r * np.cos(a), r * np.sin(a), np.zeros_like(a)], axis=1)
        local = np.concatenate([rim + [0, 0, -hh], rim + [0, 0, hh]])
    else:
        return c  # spheres are outlined as circles directly
    return c + local @ rot.T


def _hull(points: np.ndarray) -> np.ndarray:
    """Convex hull of 2-D points (Andrew's monotone chain), counter-clockwise."""
    pts = sorted({(round(float(x), 9), round(float(y), 9)) for x, y in points})
    if len(pts) < 3:
        return np.asarray(pts)

    def half(seq):
        out: list[tuple[float, float]] = []
        for p in seq:
            while (
                len(out) >= 2
                and (
                    (out[-1][0] - out[-2][0]) * (p[1] - out[-2][1])
                    - (out[-1][1] - out[-2][1]) * (p[0] - out[-2][0])
                )
                <= 0
            ):
                out.pop()
            out.append(p)
        return out[:-1]

    return np.asarray(half(pts) + half(reversed(pts)))


def outline(prim: Primitive, axes: tuple[int, int]) -> np.ndarray:
    """Polygon (K, 2) of the primitive projected onto two world axes (0 = x, 1 = y, 2 = z)."""
    if prim.kind == "sphere":
        a = np.linspace(0, 2 * np.pi, RIM_POINTS, endpoint=False)
        c, r = np.asarray(prim.position)[list(axes)], prim.size[0]
        return c + r * np.stack([np.cos(a), np.sin(a)], axis=1)
    return _hull(_surface_points(prim)[:, list(axes)])


def _draw(ax: Axes, prims: list[Primitive], axes: tuple[int, int], alpha: float) -> None:
    if not prims:
        return
    polys = [outline(p, axes) for p in prims]
    colors = [(*materials.mean_color(p.material), alpha) for p in prims]
    edges = [(0.15, 0.15, 0.15, min(1.0, alpha + 0.1)) for _ in prims]
    # barriers are thin walls across a 200 m map: a wider edge keeps them visible
    widths = [1.5 if p.label in barriers.ALL_KINDS else 0.4 for p in prims]
    ax.add_collection(PolyCollection(polys, facecolors=colors, edgecolors=edges, linewidths=widths))


def _draw_line(ax: Axes, world: World) -> None:
    ax.plot([0.0, world.x_max], [0.0, 0.0], "k--", lw=1.0, label="requested line")
    ax.plot([0.0], [0.0], "ko", ms=4)


def draw_world_topdown(world: World, ax: Axes, z_slice: float | None = None) -> Axes:
    """Top-down view. With z_slice, only primitives whose vertical extent contains it are drawn
    (e.g. z_slice=0: what stands in the way of flight at the height of the line)."""
    prims = [p for p in world.primitives if p.label not in ("floor", "ceiling", "ground")]
    if z_slice is not None:
        prims = [p for p in prims if p.aabb()[0][2] <= z_slice <= p.aabb()[1][2]]
    structure = [p for p in prims if p.label in STRUCTURE_LABELS]
    objects = sorted(
        (p for p in prims if p.label not in STRUCTURE_LABELS), key=lambda p: p.aabb()[1][2]
    )
    _draw(ax, structure, (0, 1), STRUCTURE_ALPHA)
    _draw(ax, objects, (0, 1), OBJECT_ALPHA)
    _draw_line(ax, world)
    (x0, y0, _), (x1, y1, _) = world.bounds
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    title = world.name if z_slice is None else f"{world.name} (z = {z_slice:g} m)"
    ax.set_title(title)
    return ax


def draw_world_side(world: World, ax: Axes) -> Axes:
    """Side view (x, z), seen from -y: objects nearer the line are drawn on top; side walls and
    fences, which would hide everything, are left out."""
    structure = [p for p in world.primitives if p.label in ("floor", "ceiling", "ground")]
    structure += [p for p in world.primitives if p.label == "wall" and _spans_y(p)]
    objects = sorted(
        (p for p in world.primitives if p.label not in STRUCTURE_LABELS),
        key=lambda p: -abs(p.position[1]),
    )
    _draw(ax, structure, (0, 2), STRUCTURE_ALPHA)
    _draw(ax, objects, (0, 2), OBJECT_ALPHA)
    _draw_line(ax, world)
    (x0, _, z0), (x1, _, z1) = world.bounds
    margin = 0.5
    ax.set_xlim(x0, x1)
    ax.set_ylim(z0 - margin, z1 + margin)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("z [m]")
    ax.set_title(f"{world.name} (side)")
    return ax


def _spans_y(prim: Primitive) -> bool:
    lo, hi = prim.aabb()
    return (hi[1] - lo[1]) > (hi[0] - lo[0])
