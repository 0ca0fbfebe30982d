"""Scene generators: the corridor (training, TL, TU, empty), the football pitch, the playground
and the open field (outdoor training frames of the depth encoder only).

Every scene is a `World`: structure (floor or ground, walls, ceiling, fences) plus objects from
the catalog. Structure slabs are split into ~5 m panels because pybullet maps a texture once
onto each box face. Objects are placed by rejection sampling so that they do not overlap, stay
inside the scene, keep the start zone clear and never close the corridor (a path at least
`paper.PASSAGE_MIN` wide runs past every object). At least a third of them are placed on the
requested line: their geometry comes within `paper.LINE_MARGIN` of some point (x, 0, 0).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from mavca import paper
from mavca.worlds import barriers, catalog, lanes, materials
from mavca.worlds.primitives import STRUCTURE_LABELS, Primitive, World

CEILING_Z = paper.FLOOR_Z + paper.CORRIDOR_HEIGHT
CORRIDOR_HALF_WIDTH = paper.CORRIDOR_WIDTH / 2
CORRIDOR_X1 = paper.CORRIDOR_X0 + paper.CORRIDOR_LENGTH
CORRIDOR_BOUNDS = (
    (paper.CORRIDOR_X0, -CORRIDOR_HALF_WIDTH, paper.FLOOR_Z),
    (CORRIDOR_X1, CORRIDOR_HALF_WIDTH, CEILING_Z),
)
EMPTY_MATERIALS = ("concrete", "plaster", "plaster")  # floor, walls, ceiling of `empty`

OBJECT_CLEARANCE = 0.3  # minimum gap between the bounding boxes of two objects [m]
PLACEMENT_TRIES = 200  # rejection-sampling attempts per object
LAYOUT_TRIES = 10  # attempts at a whole corridor layout meeting the counts
PASSAGE_GRID = 0.25  # cell size of the top-down grid of the passability check [m]
BOX_SLACK = 1e-9  # [m] rounding allowance when a bounding box rules a primitive out (near_line)
LINE_SAMPLE_STEP = 0.05  # spacing of the points (x, 0, 0) used to measure distance to the line [m]
FAR_PANEL = 20.0  # panel size of the far ground ring of outdoor scenes [m]
GROUND_RING = 60.0  # width of the ground ring around an outdoor scene's inner area [m]
SHELL_CACHE_SIZE = 256  # corridor shell slabs kept (~0.1 MB each): six per corridor material

# Barriers and fillers of the corridors (no free lane)
BARRIER_X0, BARRIER_X1 = 12.0, 176.0  # barriers stand in this x range (all before x_max) [m]
BARRIER_ZONE = (3.0, 7.0)  # no object within 3 m before and 7 m after a barrier [m]
FILLER_TRAIN, FILLER_HELDOUT = "column", "pipe_riser"  # floor-to-ceiling lane closers
FILLER_REACH = {"column": 0.5, "pipe_riser": 0.45}  # |y - lane| at most: still blocks it [m]
FILLER_SCALE = (1.0, 1.4)
FILL_TRIES = 60


@dataclass(frozen=True)
class CorridorStyle:
    """The layout knobs of a corridor: how many barriers, how many objects, how many on the line.

    Two styles are defined. `FURNISHED` (TL1-TU4 and the training corridors) is the paper's kind
    of corridor, catalog objects on and around the line, calibrated so that APF-CATF with the
    paper's gains lands on the paper's APF-CATF success rates (docs/calibration.md). `BARRIERS`
    (the hard suite HB1-HB4) adds rows of cross-section barriers with one opening each, where
    APF-CATF stalls in front of almost every wall.
    """

    name: str
    barriers: tuple[int, int]  # barriers per corridor, inclusive range
    min_walls: int  # at least this many of them are partition walls (role "wall")
    role_weights: tuple[tuple[str, float], ...]  # draw weights of the barrier roles
    n_objects: tuple[int, int]  # objects per corridor, barriers and fillers included
    line_fraction: float  # at least this share of the objects comes within LINE_MARGIN of the line
    filler_reserve: int  # catalog objects held back for after the lane-closing fillers
    line_blocks: int  # the straight line (MAV sphere) meets at least this many separate obstacles


BARRIERS = CorridorStyle(
    name="barriers",
    barriers=(5, 7),
    min_walls=2,
    role_weights=(("wall", 0.4), ("low", 0.2), ("high", 0.2), ("beam", 0.2)),
    n_objects=paper.N_OBJECTS,
    line_fraction=paper.LINE_FRACTION,
    filler_reserve=12,
    line_blocks=0,  # the layouts of the hard suite are kept as they were first drawn
)
FURNISHED = CorridorStyle(
    name="furnished",
    barriers=(0, 0),
    min_walls=0,
    role_weights=(("wall", 0.0), ("low", 1 / 3), ("high", 1 / 3), ("beam", 1 / 3)),
    n_objects=paper.N_OBJECTS,
    line_fraction=0.2,
    filler_reserve=12,
    line_blocks=5,
)
STYLES = {s.name: s for s in (FURNISHED, BARRIERS)}

# Football pitch (FP)
FP_BOUNDS = ((-10.0, -25.0, paper.FLOOR_Z), (100.0, 25.0, paper.FLOOR_Z + 10.0))
FP_N_OBJECTS = (32, 40)  # concrete boxes and stacks, inclusive range
FP_TYPE_WEIGHTS = (0.2, 0.3, 0.2, 0.3)  # concrete_box, box_stack, box_pyramid, box_barricade
FP_SPREAD_Y = 15.0  # boxes off the line are scattered over |y| <= this [m]
FP_LINE_FRACTION = 0.5  # share of the boxes placed on the line
FP_PITCH_CENTRE_X = 45.0  # the start is 7.5 m in front of one goal line, the pitch runs along +x
FP_BOARD_OFFSET = 4.0  # advertising boards stand this far outside the touch and goal lines [m]
FP_BOARD = (7.5, 0.1, 1.0)  # board length, thickness, height [m]
FP_BOARD_COLORS = ("painted_blue", "painted_white", "painted_red", "painted_yellow")

# Playground (PG)
PG_BOUNDS = ((-10.0, -15.0, paper.FLOOR_Z), (45.0, 15.0, paper.FLOOR_Z + 10.0))
PG_AREA = ((-8.0, -13.0), (42.0, 13.0))  # fenced rubber area (x, y) corners [m]
PG_OBJECTS_X = (6.0, 38.0)  # equipment is placed in this x range [m]
PG_SCALE = (0.85, 1.2)  # playground equipment varies less than corridor furniture
PG_CLEARANCE = 1.0  # room around each piece of equipment [m]
PG_FENCE = (1.0, 2.5, 0.04)  # fence height, post spacing, post radius [m]
PG_EQUIPMENT = ("slide", "swing", "climbing_frame", "seesaw", "playhouse", "roundabout")
PG_EXTRAS = {
    "bench": (3, 4),
    "tree": (3, 5),
    "swing": (0, 1),
    "slide": (0, 1),
    "climbing_frame": (0, 1),
}  # extra pieces: inclusive count ranges
PG_LINE_FRACTION = paper.LINE_FRACTION  # share of the pieces placed on the line
PG_ON_LINE = ("slide", "swing", "climbing_frame", "playhouse", "tree")  # kinds put on the line
PG_MATERIALS = {
    "slide": ("painted_red", "painted_yellow", "painted_blue"),
    "swing": ("painted_blue", "painted_green", "painted_red"),
    "climbing_frame": ("painted_yellow", "painted_red", "painted_green"),
    "seesaw": ("painted_green", "painted_blue", "painted_yellow"),
    "playhouse": ("wood",),
    "roundabout": ("painted_red", "painted_blue"),
    "bench": ("wood",),
    "tree": ("bark",),
}

# Open field (OF): outdoor frames for the encoder's training only, never an evaluation scene
OF_BOUNDS = ((-10.0, -30.0, paper.FLOOR_Z), (110.0, 30.0, paper.FLOOR_Z + 10.0))
OF_X_MAX = paper.X_MAX_FP  # the requested line runs as long as the football pitch's [m]
OF_GROUNDS = materials.TRAIN_MATERIALS + ("grass", "sand")  # none of FP's or PG's own grounds
OF_N_OBJECTS = (20, 45)  # catalog objects and simple solids, inclusive range
OF_SOLID_FRACTION = 0.5  # share of the objects that are simple boxes and cylinders
OF_SPREAD_Y = 20.0  # objects off the line are scattered over |y| <= this [m]
OF_LINE_FRACTION = 0.4  # share of each kind placed on the line
OF_SOLID_HALF = ((0.2, 2.5), (0.2, 2.5), (0.3, 3.0))  # box half extents x, y, z ranges [m]
OF_PILLAR = ((0.15, 1.2), (0.5, 4.0))  # cylinder radius and half height ranges [m]


# --- Geometry ------------------------------------------------------------------------------


def line_distance(prims: Sequence[Primitive], x_max: float) -> float:
    """Distance from a set of primitives to the requested line {(x, 0, 0): 0 <= x <= x_max}."""
    best = math.inf
    for p in prims:
        lo, hi = p.aabb()
        x0, x1 = max(0.0, lo[0] - 1.0), min(x_max, hi[0] + 1.0)
        if x0 > x1:
            continue
        xs = np.append(np.arange(x0, x1, LINE_SAMPLE_STEP), x1)
        pts = np.stack([xs, np.zeros_like(xs), np.zeros_like(xs)], axis=1)
        best = min(best, float(p.distance(pts, signed=True).min()))
    return best


def near_line(prims: Sequence[Primitive], x_max: float, margin: float = paper.LINE_MARGIN) -> bool:
    """line_distance(prims, x_max) <= margin, without measuring the primitives whose bounding
    box alone keeps them farther than margin from the line (a solid lies in its box)."""
    for p in prims:
        lo, hi = p.aabb()
        if math.hypot(max(lo[1], -hi[1], 0.0), max(lo[2], -hi[2], 0.0)) > margin + BOX_SLACK:
            continue
        if line_distance((p,), x_max) <= margin:
            return True
    return False


def line_blocks(prims: Sequence[Primitive], x_max: float, radius: float = paper.MAV_RADIUS) -> int:
    """How many separate times a MAV flying the straight line {(x, 0, 0): 0 <= x <= x_max}
    would hit an obstacle: the x-intervals of the primitives within `radius` of the line,
    overlapping ones merged (a chair's legs and seat are one block)."""
    spans = sorted(
        (float(p.aabb()[0][0]), float(p.aabb()[1][0]))
        for p in prims
        if p.label not in STRUCTURE_LABELS and near_line((p,), x_max, radius)
    )
    count, end = 0, -math.inf
    for x0, x1 in spans:
        if x0 > end:
            count += 1
        end = max(end, x1)
    return count


def _floats(values) -> tuple[float, ...]:
    """Plain Python floats, so that primitives hold no numpy scalars."""
    return tuple(float(v) for v in values)


def footprint(prims: Sequence[Primitive]) -> tuple[np.ndarray, np.ndarray]:
    """Union of the primitives' axis-aligned bounding boxes projected on (x, y)."""
    boxes = [p.aabb() for p in prims]
    lo = np.min([b[0][:2] for b in boxes], axis=0)
    hi = np.max([b[1][:2] for b in boxes], axis=0)
    return lo, hi


def slab(
    lo: Sequence[float],
    hi: Sequence[float],
    material: str,
    label: str,
    panel: float = paper.PANEL_SIZE,
) -> list[Primitive]:
    """An axis-aligned slab [lo, hi] split into ~panel-sized boxes along its two long axes."""
    lo, hi = np.asarray(lo, dtype=float), np.asarray(hi, dtype=float)
    extent = hi - lo
    thin = int(np.argmin(extent))
    counts = [1 if axis == thin else max(1, round(extent[axis] / panel)) for axis in range(3)]
    edges = [np.linspace(lo[a], hi[a], counts[a] + 1) for a in range(3)]
    prims = []
    for i in range(counts[0]):
        for j in range(counts[1]):
            for k in range(counts[2]):
                a = np.array([edges[0][i], edges[1][j], edges[2][k]])
                b = np.array([edges[0][i + 1], edges[1][j + 1], edges[2][k + 1]])
                prims.append(
                    Primitive(
                        "box",
                        _floats((a + b) / 2),
                        _floats((b - a) / 2),
                        material=material,
                        label=label,
                    )
                )
    return prims


# --- Placement -----------------------------------------------------------------------------


@dataclass(frozen=True)
class Placed:
    """One object of a scene: how it was drawn and the primitives it became."""

    type: str
    x: float
    y: float
    yaw: float
    scale: float
    material: str
    prims: tuple[Primitive, ...]
    lo: tuple[float, float]
    hi: tuple[float, float]

    def record(self, x_max: float) -> dict:
        d = dict(
            type=self.type,
            x=self.x,
            y=self.y,
            yaw=self.yaw,
            scale=self.scale,
            material=self.material,
            n_parts=len(self.prims),
        )
        d["on_line"] = self.on_line(x_max)
        return d

    def on_line(self, x_max: float) -> bool:
        """Whether the object comes within LINE_MARGIN of the line (cached: layouts ask often)."""
        cache = self.__dict__.setdefault("_on_line", {})  # frozen, but __dict__ is ours
        if x_max not in cache:
            cache[x_max] = near_line(self.prims, x_max)
        return cache[x_max]


class _BlockedRegions:
    """The blocked cells of a passage grid as 8-connected groups of the rectangles marked.

    Free cells (4-connected) join the grid's first and last rows (along x) unless blocked cells
    (8-connected) join its first and last columns (along y), and never both: on a rectangular
    grid exactly one of the two crossings exists. The blocked cells are a union of marked
    rectangles, and two rectangles are 8-connected when they overlap or touch, so the check is
    a union-find over the rectangles instead of labelling the whole grid for every candidate.
    """

    def __init__(self, shape: tuple[int, int]) -> None:
        self.shape = shape
        self.rects: list[tuple[int, int, int, int]] = []  # i0, i1, j0, j1 (cell slices)
        self.parent: list[int] = []
        self.sides: list[tuple[bool, bool]] = []  # of a root: (touches column 0, the last one)
        self.spans = False  # some group joins the first and the last column

    def _rect(self, cells: tuple[slice, slice]) -> tuple[int, int, int, int] | None:
        (i0, i1, _), (j0, j1, _) = (c.indices(n) for c, n in zip(cells, self.shape, strict=True))
        return (i0, i1, j0, j1) if i0 < i1 and j0 < j1 else None

    def _root(self, k: int) -> int:
        while self.parent[k] != k:
            self.parent[k] = self.parent[self.parent[k]]
            k = self.parent[k]
        return k

    def _touching(self, rect: tuple[int, int, int, int]) -> set[int]:
        """Roots of the groups with a rectangle overlapping or 8-adjacent to rect."""
        i0, i1, j0, j1 = rect
        return {
            self._root(k)
            for k, (a0, a1, b0, b1) in enumerate(self.rects)
            if a0 <= i1 and i0 <= a1 and b0 <= j1 and j0 <= b1
        }

    def _sides_with(self, rect: tuple[int, int, int, int], roots: set[int]) -> tuple[bool, bool]:
        low = rect[2] == 0 or any(self.sides[r][0] for r in roots)
        high = rect[3] == self.shape[1] or any(self.sides[r][1] for r in roots)
        return low, high

    def add(self, cells: tuple[slice, slice]) -> None:
        """Mark a rectangle of cells blocked."""
        rect = self._rect(cells)
        if rect is None:
            return
        roots = self._touching(rect)
        k = len(self.rects)
        self.rects.append(rect)
        self.parent.append(k)
        self.sides.append(self._sides_with(rect, roots))
        for r in roots:
            self.parent[r] = k
        self.spans = self.spans or all(self.sides[k])

    def would_span(self, cells: tuple[slice, slice]) -> bool:
        """Whether, with this rectangle also blocked, blocked cells join the first and the last
        column (free cells then no longer join the first and the last row)."""
        rect = self._rect(cells)
        if self.spans or rect is None:
            return self.spans
        return all(self._sides_with(rect, self._touching(rect)))


class Layout:
    """Objects placed so far in a rectangular region, with the placement rules of the scenes.

    Passability is checked on a top-down occupancy grid: with every object's bounding box (and
    the region's sides) grown by passage / 2, free cells must still connect the region's two
    ends, so a path at least `passage` wide runs past every object. Conservative: it ignores
    flying over low objects or under hanging ones.
    """

    def __init__(
        self,
        x_range: tuple[float, float],
        y_range: tuple[float, float],
        clearance: float = OBJECT_CLEARANCE,
        passage: float | None = paper.PASSAGE_MIN,
    ):
        self.x_range, self.y_range = x_range, y_range
        self.clearance, self.passage = clearance, passage
        self.items: list[Placed] = []
        self.reserved: list[tuple[float, float]] = []  # x-intervals kept free of objects
        if passage is not None:
            pad = passage / 2 + PASSAGE_GRID
            self._x0, self._y0 = x_range[0] - pad, y_range[0]
            nx = math.ceil((x_range[1] + pad - self._x0) / PASSAGE_GRID)
            ny = math.ceil((y_range[1] - y_range[0]) / PASSAGE_GRID)
            self._blocked = np.zeros((nx, ny), dtype=bool)
            self._blocks = _BlockedRegions((nx, ny))
            x_all = (self._x0, self._x0 + nx * PASSAGE_GRID)
            for y_side in y_range:  # the sides (walls, fences) keep the path off them too
                self._mark((x_all[0], y_side), (x_all[1], y_side))

    def fits(self, lo: np.ndarray, hi: np.ndarray) -> bool:
        """Inside the region, clear of every object, and the scene stays passable."""
        if lo[0] < self.x_range[0] or hi[0] > self.x_range[1]:
            return False
        if lo[1] < self.y_range[0] or hi[1] > self.y_range[1]:
            return False
        if any(lo[0] < x1 and hi[0] > x0 for x0, x1 in self.reserved):
            return False
        c = self.clearance
        for it in self.items:
            if (
                lo[0] < it.hi[0] + c
                and hi[0] > it.lo[0] - c
                and lo[1] < it.hi[1] + c
                and hi[1] > it.lo[1] - c
            ):
                return False
        return self.passage is None or self._passable(lo, hi)

    def _cells(self, lo: Sequence[float], hi: Sequence[float]) -> tuple[slice, slice]:
        """Grid cells whose centres lie within passage / 2 of the box [lo, hi]."""
        g, m = PASSAGE_GRID, self.passage / 2
        nx, ny = self._blocked.shape
        i0 = max(0, math.ceil((lo[0] - m - self._x0) / g - 0.5))
        i1 = min(nx, math.floor((hi[0] + m - self._x0) / g - 0.5) + 1)
        j0 = max(0, math.ceil((lo[1] - m - self._y0) / g - 0.5))
        j1 = min(ny, math.floor((hi[1] + m - self._y0) / g - 0.5) + 1)
        return slice(i0, i1), slice(j0, j1)

    def _mark(self, lo: Sequence[float], hi: Sequence[float]) -> None:
        cells = self._cells(lo, hi)
        self._blocked[cells] = True
        self._blocks.add(cells)

    def _passable(self, lo: np.ndarray, hi: np.ndarray) -> bool:
        """With the candidate added, free cells still connect the first and the last column."""
        si, sj = self._cells(lo, hi)
        ring = (slice(max(0, si.start - 1), si.stop + 1), slice(max(0, sj.start - 1), sj.stop + 1))
        if not self._blocked[ring].any():
            return True  # an obstacle touching no other cannot cut the free space in two
        return not self._blocks.would_span((si, sj))

    def add(self, item: Placed) -> None:
        self.items.append(item)
        if self.passage is not None:
            self._mark(item.lo, item.hi)

    def reserve(self, x0: float, x1: float) -> None:
        """Keep objects out of x0 <= x <= x1 (around a barrier, which the 2-D passage grid
        cannot represent: its opening may be above or below)."""
        self.reserved.append((float(x0), float(x1)))


def place(
    layout: Layout,
    rng: np.random.Generator,
    types: Sequence[str],
    type_weights: Sequence[float] | None,
    materials_: Sequence[str],
    x_range: tuple[float, float],
    y_range: tuple[float, float],
    scale_range: tuple[float, float],
    x_max: float | None = None,
    floor_z: float = paper.FLOOR_Z,
    ceiling_z: float = CEILING_Z,
) -> Placed | None:
    """Draw one object (type, material, pose, scale) until it fits the layout, or give up (None).

    With x_max given, the object must also come within LINE_MARGIN of the requested line.
    """
    for _ in range(PLACEMENT_TRIES):
        t = str(rng.choice(types, p=type_weights))
        mat = str(rng.choice(materials_))
        x, y = rng.uniform(*x_range), rng.uniform(*y_range)
        yaw, s = rng.uniform(-math.pi, math.pi), rng.uniform(*scale_range)
        prims = catalog.build_object(t, x, y, yaw, s, mat, floor_z, ceiling_z)
        lo, hi = footprint(prims)
        if not layout.fits(lo, hi):
            continue
        if x_max is not None and not near_line(prims, x_max):
            continue
        item = Placed(
            t,
            float(x),
            float(y),
            float(yaw),
            float(s),
            mat,
            tuple(prims),
            (float(lo[0]), float(lo[1])),
            (float(hi[0]), float(hi[1])),
        )
        layout.add(item)
        return item
    return None


def scatter(
    layout: Layout,
    rng: np.random.Generator,
    n: int,
    types: Sequence[str],
    materials_: Sequence[str],
    x_range: tuple[float, float],
    y_half: float,
    x_max: float,
    type_weights: Sequence[float] | None = None,
    scale_range: tuple[float, float] = paper.OBJECT_SCALE,
    line_fraction: float = paper.LINE_FRACTION,
) -> None:
    """Place n objects: ceil(n * line_fraction) on the line, one per equal x-stratum (so they
    do not bunch up), then the rest anywhere in |y| <= y_half."""
    n_line = math.ceil(n * line_fraction)
    edges = np.linspace(x_range[0], min(x_range[1], x_max), n_line + 1)
    m = paper.LINE_MARGIN
    for k in range(n_line):
        place(
            layout,
            rng,
            types,
            type_weights,
            materials_,
            (edges[k], edges[k + 1]),
            (-m, m),
            scale_range,
            x_max,
        )
    for _ in range(PLACEMENT_TRIES):
        if len(layout.items) >= n:
            break
        place(layout, rng, types, type_weights, materials_, x_range, (-y_half, y_half), scale_range)


# --- Scenes --------------------------------------------------------------------------------


def _check_names(names: Sequence[str], valid: Sequence[str], what: str) -> tuple[str, ...]:
    if len(names) == 0:
        raise ValueError(f"need at least one {what}; valid: {tuple(valid)}")
    for name in names:
        if name not in valid:
            raise ValueError(f"unknown {what} {name!r}; valid: {tuple(valid)}")
    return tuple(names)


def corridor_shell(floor: str, walls: str, ceiling: str) -> list[Primitive]:
    """Floor, ceiling, side walls and end walls of the corridor, as ~5 m panels.

    Floor, ceiling and side walls run under/over the end walls (x0 - t to x1 + t), which also
    keeps every panel edge off x = 0: TinyRenderer drops a triangle with a vertex exactly in
    the camera plane, and every episode starts at x = 0.
    """
    t, y, x0, x1 = paper.WALL_THICKNESS, CORRIDOR_HALF_WIDTH, paper.CORRIDOR_X0, CORRIDOR_X1
    z0, z1 = paper.FLOOR_Z, CEILING_Z
    prims = _shell_slab((x0 - t, -y - t, z0 - t), (x1 + t, y + t, z0), floor, "floor")
    prims += _shell_slab((x0 - t, -y - t, z1), (x1 + t, y + t, z1 + t), ceiling, "ceiling")
    prims += _shell_slab((x0 - t, -y - t, z0), (x1 + t, -y, z1), walls, "wall")
    prims += _shell_slab((x0 - t, y, z0), (x1 + t, y + t, z1), walls, "wall")
    prims += _shell_slab((x0 - t, -y, z0), (x0, y, z1), walls, "wall")
    prims += _shell_slab((x1, -y, z0), (x1 + t, y, z1), walls, "wall")
    return list(prims)


@functools.lru_cache(maxsize=SHELL_CACHE_SIZE)
def _shell_slab(
    lo: tuple[float, float, float], hi: tuple[float, float, float], material: str, label: str
) -> tuple[Primitive, ...]:
    """`slab`, kept: primitives are immutable, so corridors with the same material share the
    panels of a shell slab (~100 each) instead of building them anew."""
    return tuple(slab(lo, hi, material, label))


def corridor(
    seed: int,
    object_types: Sequence[str],
    materials_: Sequence[str],
    name: str,
    barrier_kinds: dict[str, str] | None = None,
    filler: str = FILLER_TRAIN,
    style: CorridorStyle = FURNISHED,
) -> World:
    """A 200 x 16 x 10 m corridor with 40-70 objects and no free lane; deterministic in seed.

    Barriers (`mavca.worlds.barriers`, one per x-stratum, each with one opening) and catalog
    objects (a third on the line) are laid out first; then, while some straight lane along x
    is still free (`mavca.worlds.lanes`), a floor-to-ceiling `filler` object is placed on it;
    last, catalog objects are added up to the drawn count (barriers and fillers included), on
    the line while fewer than a third of all objects are.
    Every object respects the 2-D passage rule and keeps out of the zone around each barrier,
    so a path past everything always exists (tested in 3-D on the metrics' grid).
    barrier_kinds maps each role of `barriers.ROLES` to a kind; default: the training kinds.
    """
    object_types = _check_names(object_types, catalog.ALL_TYPES, "object type")
    materials_ = _check_names(materials_, materials.ALL_MATERIALS, "material")
    barrier_kinds = dict(barriers.TRAIN_KINDS if barrier_kinds is None else barrier_kinds)
    _check_names(tuple(barrier_kinds), barriers.ROLES, "barrier role")
    _check_names(tuple(barrier_kinds.values()), barriers.ALL_KINDS, "barrier kind")
    catalog.check_type(filler)
    if not isinstance(style, CorridorStyle):
        raise ValueError(f"style must be one of {tuple(STYLES)} (a CorridorStyle), got {style!r}")
    n_objects = style.n_objects
    if not 1 <= n_objects[0] <= n_objects[1]:
        raise ValueError(f"n_objects must be (lo, hi) with 1 <= lo <= hi, got {n_objects}")
    rng = np.random.default_rng(seed)
    floor, walls, ceiling = (str(m) for m in rng.choice(materials_, size=3))
    n = int(rng.integers(n_objects[0], n_objects[1] + 1))
    y, x_max = CORRIDOR_HALF_WIDTH, paper.X_MAX_CORRIDOR
    for _ in range(LAYOUT_TRIES):
        layout = Layout((paper.START_CLEAR_X, paper.CORRIDOR_OBJECTS_X_END), (-y, y))
        gates = _barriers(layout, rng, barrier_kinds, materials_, style)
        n_regular = max(0, n - len(gates) - style.filler_reserve)
        scatter(
            layout, rng, n_regular, object_types, materials_, layout.x_range, y, x_max,
            line_fraction=style.line_fraction,
        )  # fmt: skip
        if len(layout.items) < n_regular or not _close_lanes(layout, rng, filler, materials_):
            continue
        n_fillers = len(layout.items) - n_regular
        _top_up(layout, rng, n - len(gates), gates, object_types, materials_, style.line_fraction)
        total = len(gates) + len(layout.items)
        on_line = sum(it.on_line(x_max) for it in gates + layout.items)
        blocks = line_blocks([p for it in gates + layout.items for p in it.prims], x_max)
        if (
            n <= total <= n_objects[1]
            and on_line >= math.ceil(total * style.line_fraction)
            and blocks >= style.line_blocks
        ):
            break
    else:
        raise RuntimeError(f"could not lay out corridor seed {seed} with no free lane")
    shell = corridor_shell(floor, walls, ceiling)
    meta = dict(kind="corridor", floor=floor, walls=walls, ceiling=ceiling)
    meta.update(barriers=[g.type for g in gates], n_fillers=n_fillers, style=style.name)
    return _world(
        name, shell, gates + layout.items, CORRIDOR_BOUNDS, paper.X_MAX_CORRIDOR, False, seed, meta
    )


def _barriers(
    layout: Layout,
    rng: np.random.Generator,
    kinds: dict[str, str],
    materials_: Sequence[str],
    style: CorridorStyle,
) -> list[Placed]:
    """One barrier per x-stratum of [BARRIER_X0, BARRIER_X1], roles drawn (at least
    style.min_walls walls); each reserves the zone around it in the layout."""
    n = int(rng.integers(style.barriers[0], style.barriers[1] + 1))
    if n == 0:
        return []
    roles = list(kinds)
    role_weights = dict(style.role_weights)
    weights = np.array([role_weights[r] for r in roles])
    drawn = [str(r) for r in rng.choice(roles, size=n, p=weights / weights.sum())]
    walls = style.min_walls
    if "wall" in kinds and walls > 0:
        for k in rng.choice(n, size=min(walls, n), replace=False)[
            : max(0, walls - drawn.count("wall"))
        ]:
            drawn[int(k)] = "wall"
    edges = np.linspace(BARRIER_X0, BARRIER_X1, n + 1)
    gates = []
    for role, a, b in zip(drawn, edges[:-1], edges[1:], strict=True):
        x = float(rng.uniform(a + BARRIER_ZONE[0], b - BARRIER_ZONE[1]))
        kind, material = kinds[role], str(rng.choice(materials_))
        prims = barriers.build_barrier(
            kind, x, rng, material, CORRIDOR_HALF_WIDTH, paper.FLOOR_Z, CEILING_Z
        )
        lo, hi = footprint(prims)
        lo_xy, hi_xy = (float(lo[0]), float(lo[1])), (float(hi[0]), float(hi[1]))
        gates.append(Placed(kind, x, 0.0, 0.0, 1.0, material, tuple(prims), lo_xy, hi_xy))
        layout.reserve(x - BARRIER_ZONE[0], x + BARRIER_ZONE[1])
    return gates


def _top_up(
    layout: Layout,
    rng: np.random.Generator,
    n: int,
    gates: list[Placed],
    types: Sequence[str],
    materials_: Sequence[str],
    line_fraction: float = paper.LINE_FRACTION,
) -> None:
    """Add catalog objects until the layout holds n: on the line while fewer than
    line_fraction of all objects (barriers included) are, anywhere otherwise."""
    x_max, m, y = paper.X_MAX_CORRIDOR, paper.LINE_MARGIN, CORRIDOR_HALF_WIDTH
    on_line = sum(it.on_line(x_max) for it in gates + layout.items)
    for _ in range(PLACEMENT_TRIES):
        if len(layout.items) >= n:
            return
        short = on_line < math.ceil((len(gates) + n) * line_fraction)
        y_range = (-m, m) if short else (-y, y)
        item = place(
            layout,
            rng,
            types,
            None,
            materials_,
            layout.x_range,
            y_range,
            paper.OBJECT_SCALE,
            x_max if short else None,
        )
        if item is not None:
            on_line += item.on_line(x_max)


def _close_lanes(
    layout: Layout, rng: np.random.Generator, filler: str, materials_: Sequence[str]
) -> bool:
    """Place floor-to-ceiling `filler` objects on free lanes until none is left (True) or
    FILL_TRIES fail (False)."""
    frame = World("lanes", (), CORRIDOR_BOUNDS, paper.X_MAX_CORRIDOR)
    lane_map = lanes.LaneMap(frame)
    lane_map.add([p for it in layout.items for p in it.prims])
    reach = FILLER_REACH[filler]
    for _ in range(FILL_TRIES):
        free = np.argwhere(lane_map.free)
        if len(free) == 0:
            return True
        y_lane = float(lane_map.ys[free[rng.integers(len(free))][0]])
        x_range = (layout.x_range[0], paper.X_MAX_CORRIDOR - 2.0)
        y_range = (y_lane - reach, y_lane + reach)
        item = place(layout, rng, (filler,), None, materials_, x_range, y_range, FILLER_SCALE)
        if item is not None:
            lane_map.add(item.prims)
    return not lane_map.free.any()


def empty_corridor() -> World:
    """The corridor with no objects (tests, debugging)."""
    shell = corridor_shell(*EMPTY_MATERIALS)
    floor, walls, ceiling = EMPTY_MATERIALS
    return _world(
        "empty",
        shell,
        [],
        CORRIDOR_BOUNDS,
        paper.X_MAX_CORRIDOR,
        False,
        None,
        dict(kind="corridor", floor=floor, walls=walls, ceiling=ceiling),
    )


def ground_with_ring(
    lo: tuple[float, float],
    hi: tuple[float, float],
    material: str,
    panel: float | None,
    ring_material: str = "grass",
) -> list[Primitive]:
    """Ground slab (top at FLOOR_Z) over [lo, hi] plus a coarser ring of grass around it.

    panel None keeps the inner area one box (the football pitch texture covers it whole).
    """
    z0, z1, w = paper.FLOOR_Z - paper.WALL_THICKNESS, paper.FLOOR_Z, GROUND_RING
    (x0, y0), (x1, y1) = lo, hi
    inner = panel if panel is not None else math.inf
    prims = slab((x0, y0, z0), (x1, y1, z1), material, "ground", panel=inner)
    rings = (
        ((x0 - w, y0 - w), (x0, y1 + w)),
        ((x1, y0 - w), (x1 + w, y1 + w)),
        ((x0, y0 - w), (x1, y0)),
        ((x0, y1), (x1, y1 + w)),
    )
    for (a0, b0), (a1, b1) in rings:
        prims += slab((a0, b0, z0), (a1, b1, z1), ring_material, "ground", panel=FAR_PANEL)
    return prims


def _boards(x0: float, x1: float, y0: float, y1: float) -> list[Primitive]:
    """Advertising boards around the rectangle [x0, x1] x [y0, y1], colours cycling."""
    length, thick, height = FP_BOARD
    prims, k = [], 0
    z = paper.FLOOR_Z + height / 2
    for (a, b), along_x, fixed in (
        ((x0, x1), True, y0),
        ((x0, x1), True, y1),
        ((y0, y1), False, x0),
        ((y0, y1), False, x1),
    ):
        n = max(1, round((b - a) / length))
        edges = np.linspace(a, b, n + 1)
        for c0, c1 in zip(edges[:-1], edges[1:], strict=True):
            mid, half = (c0 + c1) / 2, (c1 - c0) / 2 - 0.05
            pos = _floats((mid, fixed, z) if along_x else (fixed, mid, z))
            size = (half, thick / 2, height / 2) if along_x else (thick / 2, half, height / 2)
            prims.append(
                Primitive("box", pos, _floats(size), material=FP_BOARD_COLORS[k % 4], label="fence")
            )
            k += 1
    return prims


def football_pitch(seed: int) -> World:
    """FP: a football pitch under open sky, concrete boxes on and around the line (x 6-90 m)."""
    rng = np.random.default_rng(seed)
    half = materials.PITCH_GROUND_SIZE / 2
    cx = FP_PITCH_CENTRE_X
    structure = ground_with_ring((cx - half, -half), (cx + half, half), "grass_pitch", None)
    hl, hw = materials.PITCH_LENGTH / 2, materials.PITCH_WIDTH / 2
    off = FP_BOARD_OFFSET
    structure += _boards(cx - hl - off, cx + hl + off, -hw - off, hw + off)
    goals = [
        catalog.build_object("football_goal", cx + sx * hl, 0.0, yaw, 1.0, "painted_white")
        for sx, yaw in ((-1, 0.0), (1, math.pi))
    ]
    n = int(rng.integers(FP_N_OBJECTS[0], FP_N_OBJECTS[1] + 1))
    layout = Layout((paper.START_CLEAR_X, paper.X_MAX_FP), (-hw, hw), passage=None)
    scatter(
        layout,
        rng,
        n,
        catalog.FP_TYPES,
        ("concrete",),
        layout.x_range,
        FP_SPREAD_Y,
        paper.X_MAX_FP,
        type_weights=FP_TYPE_WEIGHTS,
        line_fraction=FP_LINE_FRACTION,
    )
    structure += [p for g in goals for p in g]
    return _world(
        "FP",
        structure,
        layout.items,
        FP_BOUNDS,
        paper.X_MAX_FP,
        True,
        seed,
        dict(kind="football_pitch", ground="grass_pitch"),
    )


def _fence(lo: tuple[float, float], hi: tuple[float, float]) -> list[Primitive]:
    """A post-and-rail fence around the rectangle [lo, hi]."""
    height, spacing, r = PG_FENCE
    z0, mat = paper.FLOOR_Z, "painted_green"
    (x0, y0), (x1, y1) = lo, hi
    prims = []
    for (a, b), c, along_x in (
        ((x0, x1), y0, True),
        ((x0, x1), y1, True),
        ((y0, y1), x0, False),
        ((y0, y1), x1, False),
    ):
        n = max(1, round((b - a) / spacing))
        for v in np.linspace(a, b, n + 1):
            pos = (v, c, z0 + height / 2) if along_x else (c, v, z0 + height / 2)
            prims.append(
                Primitive(
                    "cylinder",
                    tuple(float(q) for q in pos),
                    (r, height / 2),
                    material=mat,
                    label="fence",
                )
            )
        for zr in (0.45 * height, 0.9 * height):
            mid = (a + b) / 2
            pos = _floats((mid, c, z0 + zr) if along_x else (c, mid, z0 + zr))
            half = ((b - a) / 2, 0.03, 0.04) if along_x else (0.03, (b - a) / 2, 0.04)
            prims.append(Primitive("box", pos, _floats(half), material=mat, label="fence"))
    return prims


def playground(seed: int) -> World:
    """PG: a fenced playground on rubber ground; slides, swings, climbing frames, benches, trees."""
    rng = np.random.default_rng(seed)
    structure = ground_with_ring(PG_AREA[0], PG_AREA[1], "rubber", paper.PANEL_SIZE)
    structure += _fence(PG_AREA[0], PG_AREA[1])
    kinds = list(PG_EQUIPMENT)
    for kind, (lo, hi) in PG_EXTRAS.items():
        kinds += [kind] * int(rng.integers(lo, hi + 1))
    kinds = [str(k) for k in rng.permutation(kinds)]
    candidates = sorted((k for k in kinds if k in PG_ON_LINE), key=lambda k: k == "tree")
    on_line = candidates[: math.ceil(len(kinds) * PG_LINE_FRACTION)]  # equipment first
    rest = list(kinds)
    for k in on_line:
        rest.remove(k)
    inner_y = (PG_AREA[0][1] + 1.0, PG_AREA[1][1] - 1.0)
    layout = Layout(PG_OBJECTS_X, inner_y, clearance=PG_CLEARANCE)
    edges = np.linspace(PG_OBJECTS_X[0], paper.X_MAX_PG, len(on_line) + 1)
    m = paper.LINE_MARGIN
    for k, kind in enumerate(on_line):
        place(
            layout,
            rng,
            (kind,),
            None,
            PG_MATERIALS[kind],
            (edges[k], edges[k + 1]),
            (-m, m),
            PG_SCALE,
            paper.X_MAX_PG,
        )
    for kind in rest:
        place(layout, rng, (kind,), None, PG_MATERIALS[kind], PG_OBJECTS_X, inner_y, PG_SCALE)
    return _world(
        "PG",
        structure,
        layout.items,
        PG_BOUNDS,
        paper.X_MAX_PG,
        True,
        seed,
        dict(kind="playground", ground="rubber"),
    )


def open_field(
    seed: int,
    object_types: Sequence[str] = catalog.TRAIN_TYPES,
    materials_: Sequence[str] = materials.TRAIN_MATERIALS,
    grounds: Sequence[str] = OF_GROUNDS,
    name: str = "OF",
) -> World:
    """OF: open ground under open sky, catalog objects and simple boxes and cylinders on and
    around the line, no walls, ceiling or fence. Outdoor frames for the encoder's training
    (mavca.randomization) that are neither FP nor PG; deterministic in seed."""
    object_types = _check_names(object_types, catalog.ALL_TYPES, "object type")
    materials_ = _check_names(materials_, materials.ALL_MATERIALS, "material")
    grounds = _check_names(grounds, materials.ALL_MATERIALS, "ground material")
    rng = np.random.default_rng(seed)
    ground, ring = (str(m) for m in rng.choice(grounds, size=2))
    (x0, y0, _), (x1, y1, _) = OF_BOUNDS
    structure = ground_with_ring((x0, y0), (x1, y1), ground, paper.PANEL_SIZE, ring)
    n = int(rng.integers(OF_N_OBJECTS[0], OF_N_OBJECTS[1] + 1))
    n_solids = int(round(n * OF_SOLID_FRACTION))
    layout = Layout((paper.START_CLEAR_X, OF_X_MAX), (y0, y1), passage=None)
    scatter(
        layout, rng, n - n_solids, object_types, materials_, layout.x_range, OF_SPREAD_Y,
        OF_X_MAX, line_fraction=OF_LINE_FRACTION,
    )  # fmt: skip
    n_line = math.ceil(n_solids * OF_LINE_FRACTION)
    edges = np.linspace(layout.x_range[0], OF_X_MAX, n_line + 1)
    m = paper.LINE_MARGIN
    for k in range(n_line):
        _place_solid(layout, rng, materials_, (edges[k], edges[k + 1]), (-m, m), OF_X_MAX)
    for _ in range(PLACEMENT_TRIES):
        if len(layout.items) >= n:
            break
        _place_solid(layout, rng, materials_, layout.x_range, (-OF_SPREAD_Y, OF_SPREAD_Y))
    meta = dict(kind="open_field", ground=ground, ring=ring)
    return _world(name, structure, layout.items, OF_BOUNDS, OF_X_MAX, True, seed, meta)


def solid(rng: np.random.Generator, x: float, y: float, material: str) -> Primitive:
    """A simple solid standing on the floor at (x, y): a turned box ("block") or an upright
    cylinder ("pillar"), sizes drawn from OF_SOLID_HALF and OF_PILLAR."""
    if rng.random() < 0.5:
        half = tuple(float(rng.uniform(*r)) for r in OF_SOLID_HALF)
        yaw = float(rng.uniform(-math.pi, math.pi))
        centre = _floats((x, y, paper.FLOOR_Z + half[2]))
        return Primitive("box", centre, half, (0.0, 0.0, yaw), material, "block")
    radius, half_height = (float(rng.uniform(*r)) for r in OF_PILLAR)
    centre = _floats((x, y, paper.FLOOR_Z + half_height))
    return Primitive("cylinder", centre, (radius, half_height), material=material, label="pillar")


def _place_solid(
    layout: Layout,
    rng: np.random.Generator,
    materials_: Sequence[str],
    x_range: tuple[float, float],
    y_range: tuple[float, float],
    x_max: float | None = None,
) -> Placed | None:
    """`place` for a simple solid: drawn until it fits the layout (and, with x_max, comes within
    LINE_MARGIN of the line), or None."""
    for _ in range(PLACEMENT_TRIES):
        mat = str(rng.choice(materials_))
        x, y = float(rng.uniform(*x_range)), float(rng.uniform(*y_range))
        prim = solid(rng, x, y, mat)
        lo, hi = footprint([prim])
        if not layout.fits(lo, hi) or (x_max is not None and not near_line([prim], x_max)):
            continue
        lo_xy, hi_xy = (float(lo[0]), float(lo[1])), (float(hi[0]), float(hi[1]))
        item = Placed(prim.label, x, y, float(prim.rpy[2]), 1.0, mat, (prim,), lo_xy, hi_xy)
        layout.add(item)
        return item
    return None


def _world(
    name: str,
    structure: list[Primitive],
    items: list[Placed],
    bounds,
    x_max: float,
    outdoor: bool,
    seed: int | None,
    meta: dict,
) -> World:
    objects = [it.record(x_max) for it in items]
    meta = dict(
        meta,
        n_structure=len(structure),
        objects=objects,
        n_on_line=sum(o["on_line"] for o in objects),
    )
    prims = tuple(structure) + tuple(p for it in items for p in it.prims)
    return World(name, prims, bounds, x_max, outdoor, seed, meta)
