"""A world is plain data: a tuple of primitives plus its bounds and x_max.

Rendering, collision checking, the ground-truth voxel grid of the metrics and the figures are
all derived from this one description, never from a second copy of the scene.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass, field

import numpy as np

KINDS = ("box", "cylinder", "sphere")
# labels of a scene's structure (not obstacles placed in it): maps draw it lightly, lanes ignore it
STRUCTURE_LABELS = ("floor", "ceiling", "wall", "ground", "fence")
RPY_CACHE_SIZE = 4096  # orientations whose rotation matrix is kept (a corridor uses ~1000)
FINGERPRINT_DECIMALS = 9  # numpy's vectorised trigonometry may differ in the last bit by CPU


@dataclass(frozen=True)
class Primitive:
    """One solid shape of the scene.

    kind:     "box" | "cylinder" | "sphere"
    position: centre in the inertial frame [m]
    size:     box: half extents (hx, hy, hz); cylinder: (radius, half_height), axis = local z;
              sphere: (radius,)
    rpy:      orientation as roll, pitch, yaw [rad] (fixed-axis x, then y, then z)
    material: name of a material in `mavca.worlds.materials`
    label:    the object the primitive belongs to (e.g. "chair", "wall"); for figures
    """

    kind: str
    position: tuple[float, float, float]
    size: tuple[float, ...]
    rpy: tuple[float, float, float] = (0.0, 0.0, 0.0)
    material: str = "concrete"
    label: str = ""

    def __post_init__(self) -> None:
        n = {"box": 3, "cylinder": 2, "sphere": 1}.get(self.kind)
        if n is None:
            raise ValueError(f"unknown primitive kind {self.kind!r}; valid: {KINDS}")
        if len(self.size) != n or min(self.size) <= 0:
            raise ValueError(f"{self.kind} needs {n} positive size values, got {self.size}")

    def rotation(self) -> np.ndarray:
        """3x3 rotation matrix, body to inertial (R = Rz(yaw) Ry(pitch) Rx(roll)); read-only.

        Computed once per primitive and kept (scene generation asks for it thousands of times
        per corridor); the instance is frozen, so the cache cannot go stale."""
        cached = self.__dict__.get("_rotation")
        if cached is None:
            cached = cached_rotation(*self.rpy)
            self.__dict__["_rotation"] = cached  # frozen, but __dict__ is ours
        return cached

    def aabb(self) -> tuple[np.ndarray, np.ndarray]:
        """Axis-aligned bounding box (lo, hi) in the inertial frame; read-only, kept like
        `rotation`."""
        cached = self.__dict__.get("_aabb")
        if cached is None:
            cached = tuple(_read_only(v) for v in self._bounding_box())
            self.__dict__["_aabb"] = cached
        return cached

    def _bounding_box(self) -> tuple[np.ndarray, np.ndarray]:
        c = np.asarray(self.position, dtype=float)
        if self.kind == "sphere":
            r = self.size[0]
            return c - r, c + r
        if self.kind == "box":
            half = np.asarray(self.size, dtype=float)
        else:  # cylinder: bound the disc-swept box in its own frame
            r, h = self.size
            half = np.array([r, r, h])
        ext = np.abs(self.rotation()) @ half
        return c - ext, c + ext

    def distance(self, points: np.ndarray, signed: bool = False) -> np.ndarray:
        """Exact distance [m] from each point (N, 3) to the solid: 0 inside, or with
        signed=True minus the depth below the surface. The metrics' ground-truth grid and the
        scene generators' clearance tests both measure with it."""
        pts = np.asarray(points, dtype=float).reshape(-1, 3)
        local = (pts - np.asarray(self.position, dtype=float)) @ self.rotation()  # R^T (p - c)
        if self.kind == "sphere":
            d = np.linalg.norm(local, axis=1) - self.size[0]
            return d if signed else np.maximum(d, 0.0)
        if self.kind == "box":
            q = np.abs(local) - np.asarray(self.size, dtype=float)
            outside = np.linalg.norm(np.maximum(q, 0.0), axis=1)
        else:
            radius, half_height = self.size
            q = np.stack(
                [np.hypot(local[:, 0], local[:, 1]) - radius, np.abs(local[:, 2]) - half_height],
                axis=1,
            )
            outside = np.hypot(np.maximum(q[:, 0], 0.0), np.maximum(q[:, 1], 0.0))
        return outside + np.minimum(q.max(axis=1), 0.0) if signed else outside


@dataclass(frozen=True)
class World:
    """A scene: its primitives, the region that bounds it, and the length of its requested line.

    bounds: (lo, hi) corners of the flyable region in the inertial frame [m]; used for the
            ground-truth voxel grid of the metrics and for figures.
    x_max:  end point of the requested trajectory p_max = [x_max, 0, 0] (eq. 7).
    outdoor: open sky (no ceiling): changes the sky colour and nothing else.
    """

    name: str
    primitives: tuple[Primitive, ...]
    bounds: tuple[tuple[float, float, float], tuple[float, float, float]]
    x_max: float
    outdoor: bool = False
    seed: int | None = None
    meta: dict = field(default_factory=dict, compare=False)

    def obstacles(self, label: str | None = None) -> list[Primitive]:
        """Primitives, optionally only those with a given label."""
        return [p for p in self.primitives if label is None or p.label == label]

    def fingerprint(self) -> str:
        """A hash of every primitive (kind, pose, size, material, label), its numbers rounded to
        FINGERPRINT_DECIMALS so that the same world reads the same on every CPU."""
        parts = [
            (p.kind, *(round(v, FINGERPRINT_DECIMALS) + 0.0 for v in p.position + p.size + p.rpy),
             p.material, p.label)
            for p in self.primitives
        ]  # fmt: skip
        return hashlib.sha256(repr(parts).encode()).hexdigest()[:16]


def cached_rotation(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """`rpy_to_matrix`, read-only and kept for repeated angles (an object's parts share their
    yaw: a chair's eight parts need one matrix). Keyed with the signs, as -0.0 == 0.0 but
    their matrices differ in the sign of zero entries."""
    key = (roll, pitch, yaw, *(math.copysign(1.0, v) for v in (roll, pitch, yaw)))
    r = _ROTATIONS.get(key)
    if r is None:
        if len(_ROTATIONS) >= RPY_CACHE_SIZE:
            _ROTATIONS.clear()
        r = _ROTATIONS[key] = _read_only(rpy_to_matrix(roll, pitch, yaw))
    return r


_ROTATIONS: dict[tuple, np.ndarray] = {}


def _read_only(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


def rpy_to_matrix(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """R = Rz(yaw) @ Ry(pitch) @ Rx(roll), the convention of pybullet's getQuaternionFromEuler."""
    cr, sr = np.cos(roll), np.sin(roll)
    cp, sp = np.cos(pitch), np.sin(pitch)
    cy, sy = np.cos(yaw), np.sin(yaw)
    rz = np.array([[cy, -sy, 0.0], [sy, cy, 0.0], [0.0, 0.0, 1.0]])
    ry = np.array([[cp, 0.0, sp], [0.0, 1.0, 0.0], [-sp, 0.0, cp]])
    rx = np.array([[1.0, 0.0, 0.0], [0.0, cr, -sr], [0.0, sr, cr]])
    return rz @ ry @ rx


def rotations(rpy: np.ndarray) -> np.ndarray:
    """`rpy_to_matrix` of many orientations at once: (N, 3) roll, pitch, yaw -> (N, 3, 3)."""
    rpy = np.asarray(rpy, dtype=float).reshape(-1, 3)
    (cr, cp, cy), (sr, sp, sy) = np.cos(rpy).T, np.sin(rpy).T
    return np.stack(
        [
            np.stack([cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr], axis=-1),
            np.stack([sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr], axis=-1),
            np.stack([-sp, cp * sr, cp * cr], axis=-1),
        ],
        axis=1,
    )
