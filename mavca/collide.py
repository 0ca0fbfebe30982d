"""World -> python-fcl objects; is the MAV sphere, swept along its path, touching anything?

The MAV is a sphere of radius `paper.MAV_RADIUS` [R]. Between two samples of its centre it
sweeps a capsule, which is exactly the volume the sphere covers along a straight segment, so a
fast MAV cannot tunnel through a thin object between samples. Every primitive is an
exact fcl shape (box, cylinder, sphere) and fcl's dynamic AABB tree is the broad phase.
"""

from __future__ import annotations

import math

import fcl
import numpy as np

from mavca import paper
from mavca.worlds.primitives import KINDS, Primitive, World

MIN_SEGMENT = 1e-9  # segments shorter than this [m] are tested as a sphere
# A sweep whose bounding box, grown by the radius and this margin [m], meets no primitive's
# bounding box cannot touch anything: it is answered without fcl (same answer, ~15x faster).
BROAD_MARGIN = 1e-3
BROAD_BIN_M = 2.0  # the bounding boxes are indexed by x-bins this long [m] for that test
CONTACT_BISECTIONS = 14  # halvings of a hit segment to locate the first touch (0.7 m -> 43 um)


def primitive_geometry(prim: Primitive) -> fcl.CollisionGeometry:
    """The exact fcl shape of a primitive (centred at its origin, cylinder axis = local z)."""
    if prim.kind == "box":
        hx, hy, hz = prim.size
        return fcl.Box(2.0 * hx, 2.0 * hy, 2.0 * hz)
    if prim.kind == "cylinder":
        radius, half_height = prim.size
        return fcl.Cylinder(radius, 2.0 * half_height)
    return fcl.Sphere(prim.size[0])


def _resize(geom: fcl.CollisionGeometry, prim: Primitive) -> None:
    """Give a recycled fcl shape of the same kind the primitive's dimensions."""
    if prim.kind == "box":
        geom.side = [2.0 * h for h in prim.size]
    elif prim.kind == "cylinder":
        geom.radius, geom.lz = prim.size[0], 2.0 * prim.size[1]
    else:
        geom.radius = prim.size[0]


# python-fcl 0.7 frees a CollisionObject without running its C++ destructor (32 bytes lost per
# object), and training builds a new world of ~700 primitives every episode. So the shapes of
# a Collider that is dropped go back to this pool, and the next Collider resizes and re-poses
# them instead of allocating new ones.
_POOL: dict[str, list[tuple[fcl.CollisionGeometry, fcl.CollisionObject]]] = {
    kind: [] for kind in KINDS
}


def _posed_object(prim: Primitive) -> tuple[fcl.CollisionGeometry, fcl.CollisionObject]:
    """(shape, object) for a primitive, posed in the inertial frame; recycled when possible."""
    pool = _POOL[prim.kind]
    if pool:
        geom, obj = pool.pop()
        _resize(geom, prim)
    else:
        geom = primitive_geometry(prim)
        obj = fcl.CollisionObject(geom, fcl.Transform())
    geom.computeLocalAABB()
    obj.setTransform(fcl.Transform(prim.rotation(), np.asarray(prim.position, dtype=float)))
    return geom, obj


def _x_bins(
    boxes: list[tuple[np.ndarray, np.ndarray]],
) -> tuple[float, list[tuple[np.ndarray, np.ndarray]]]:
    """Bounding boxes indexed by x: (x0, [(lo, hi) of the boxes reaching into each BROAD_BIN_M
    bin from x0 on])."""
    if not boxes:
        return 0.0, []
    lo = np.array([b[0] for b in boxes])
    hi = np.array([b[1] for b in boxes])
    x0 = float(lo[:, 0].min())
    first = np.floor((lo[:, 0] - x0) / BROAD_BIN_M).astype(int)
    last = np.floor((hi[:, 0] - x0) / BROAD_BIN_M).astype(int)
    bins = []
    for k in range(int(last.max()) + 1):
        inside = (first <= k) & (last >= k)
        bins.append((lo[inside], hi[inside]))
    return x0, bins


def _quaternion_z_to(direction: np.ndarray) -> np.ndarray:
    """Quaternion (w, x, y, z), fcl's order, turning local z onto the unit vector `direction`.

    Half-way construction: axis z x d, w = 1 + z.d; plain floats, because this runs for every
    segment of every step (np.cross costs ~20 us).
    """
    dx, dy, dz = (float(c) for c in direction)
    w = 1.0 + dz
    if w < 1e-12:  # direction = -z: half a turn about x
        return np.array([0.0, 1.0, 0.0, 0.0])
    q = np.array([w, -dy, dx, 0.0])
    return q / math.sqrt(w * w + dx * dx + dy * dy)


def _narrow_phase(
    o1: fcl.CollisionObject, o2: fcl.CollisionObject, data: fcl.CollisionData
) -> bool:
    """Broad-phase callback: test one candidate pair; True stops the traversal.

    Without contacts the first hit answers the question; with them every pair is tested.
    """
    fcl.collide(o1, o2, data.request, data.result)
    return data.result.is_collision and not data.request.enable_contact


class Collider:
    """Collision queries of the MAV sphere against the exact geometry of a world.

    >>> c = Collider(world)
    >>> hit, point = c.sweep(np.array([[0, 0, 0], [0.7, 0, 0]]))   # segment start -> end
    """

    def __init__(self, world: World, radius: float = paper.MAV_RADIUS) -> None:
        if not radius > 0.0:
            raise ValueError(f"radius must be positive, got {radius}")
        self.radius = float(radius)
        self.world = world
        self._shapes = [(prim.kind, *_posed_object(prim)) for prim in world.primitives]
        self._objects = [obj for _, _, obj in self._shapes]
        self._bins = _x_bins([prim.aabb() for prim in world.primitives])
        self._manager = fcl.DynamicAABBTreeCollisionManager()
        self._manager.registerObjects(self._objects)
        self._manager.setup()
        # python-fcl 0.7 leaks 32 bytes per CollisionObject it frees, so the probes that every
        # query poses (a sphere, a capsule) are made once and moved, never rebuilt.
        self._sphere_probe = fcl.CollisionObject(fcl.Sphere(self.radius), fcl.Transform())
        self._capsule = fcl.Capsule(self.radius, 1.0)
        self._capsule_probe = fcl.CollisionObject(self._capsule, fcl.Transform())

    def sweep(self, points: np.ndarray) -> tuple[bool, np.ndarray | None]:
        """Test the sphere swept along successive centre positions (N, 3), segment by segment.

        Returns (True, where the sphere first touches along the first segment that hits) or
        (False, None). A single point tests the sphere there.
        """
        pts = np.asarray(points, dtype=float)
        if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) == 0 or not np.all(np.isfinite(pts)):
            raise ValueError(f"points must be a finite (N, 3) array with N >= 1, got {pts.shape}")
        if len(pts) == 1:
            pts = np.repeat(pts, 2, axis=0)
        if not self._may_touch(pts):
            return False, None
        for start, end in zip(pts[:-1], pts[1:], strict=True):
            if self._collide(self._swept_sphere(start, end), enable_contact=False).is_collision:
                return True, self._first_contact(start, end)
        return False, None

    def collides(self, position: np.ndarray) -> bool:
        """Does the MAV sphere centred at `position` touch or overlap any primitive?"""
        return bool(self._collide(self._sphere(position), enable_contact=False).is_collision)

    def distance(self, position: np.ndarray) -> float:
        """Distance from the MAV sphere's surface to the nearest primitive [m]; <= 0 when they
        touch (a negative value is fcl's penetration estimate). +inf in a world with no
        primitives."""
        if not self._objects:
            return float("inf")
        d = self._distance(position, signed=False)  # exact closed forms for sphere-shape pairs
        if d > 0.0:
            return d
        return min(self._distance(position, signed=True), 0.0)  # GJK/EPA penetration estimate

    def __del__(self) -> None:
        """Hand the world's shapes back to the pool (see _POOL)."""
        if _POOL is None:  # interpreter shutdown: module globals are already gone
            return
        for kind, geom, obj in getattr(self, "_shapes", ()):
            _POOL[kind].append((geom, obj))
        self._shapes = []

    # --- internals ----------------------------------------------------------------------------
    def _may_touch(self, pts: np.ndarray) -> bool:
        """Does the bounding box of the spheres at pts (grown by BROAD_MARGIN) meet any
        primitive's bounding box? False means that no sweep along pts can touch anything."""
        reach = self.radius + BROAD_MARGIN
        lo, hi = pts.min(axis=0) - reach, pts.max(axis=0) + reach
        x0, bins = self._bins
        first = max(0, math.floor((lo[0] - x0) / BROAD_BIN_M))
        last = min(len(bins) - 1, math.floor((hi[0] - x0) / BROAD_BIN_M))
        for box_lo, box_hi in bins[first : last + 1]:
            if np.any(np.all((box_lo <= hi) & (box_hi >= lo), axis=1)):
                return True
        return False

    def _sphere(self, position: np.ndarray) -> fcl.CollisionObject:
        """The sphere probe, moved to `position`."""
        self._sphere_probe.setTranslation(np.asarray(position, dtype=float).reshape(3))
        return self._sphere_probe

    def _swept_sphere(self, start: np.ndarray, end: np.ndarray) -> fcl.CollisionObject:
        """The capsule probe, resized and posed to what a sphere sweeps from start to end (fcl
        capsules lie along local z, centred)."""
        axis = end - start
        length = float(np.linalg.norm(axis))
        if length < MIN_SEGMENT:
            return self._sphere(start)
        self._capsule.lz = length
        self._capsule.computeLocalAABB()  # setTransform below bounds the object from it
        self._capsule_probe.setTransform(
            fcl.Transform(_quaternion_z_to(axis / length), (start + end) / 2.0)
        )
        return self._capsule_probe

    def _first_contact(self, start: np.ndarray, end: np.ndarray) -> np.ndarray:
        """Where the sphere first touches along a hit segment: bisect the swept length (the
        capsule from start grows monotonically) and take fcl's contact at the first touch."""
        result = self._collide(self._sphere(start), enable_contact=True)
        if not result.is_collision:
            lo, hi = 0.0, 1.0
            result = self._collide(self._swept_sphere(start, end), enable_contact=True)
            for _ in range(CONTACT_BISECTIONS):
                mid = (lo + hi) / 2.0
                trial = self._collide(self._swept_sphere(start, start + mid * (end - start)), True)
                if trial.is_collision:
                    hi, result = mid, trial
                else:
                    lo = mid
        if not result.contacts:  # fcl found the overlap but gave no contact point
            return np.array(start, dtype=float)
        return np.array(result.contacts[0].pos, dtype=float)

    def _distance(self, position: np.ndarray, signed: bool) -> float:
        request = fcl.DistanceRequest(enable_signed_distance=signed)
        data = fcl.DistanceData(request, fcl.DistanceResult())
        self._manager.distance(self._sphere(position), data, fcl.defaultDistanceCallback)
        return float(data.result.min_distance)

    def _collide(self, obj: fcl.CollisionObject, enable_contact: bool) -> fcl.CollisionResult:
        request = fcl.CollisionRequest(num_max_contacts=1, enable_contact=enable_contact)
        data = fcl.CollisionData(request, fcl.CollisionResult())
        self._manager.collide(obj, data, _narrow_phase)
        return data.result
