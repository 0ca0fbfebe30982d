"""A world is plain data: a tuple of primitives plus its bounds and x_max.

Rendering, collision checking, the ground-truth voxel grid of the metrics and the figures are
all derived from this one description, never from a second copy of the scene.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

KINDS = ("box", "cylinder", "sphere")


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
        """3x3 rotation matrix, body to inertial (R = Rz(yaw) Ry(pitch) Rx(roll))."""
        return rpy_to_matrix(*self.rpy)

    def aabb(self) -> tuple[np.ndarray, np.ndarray]:
        """Axis-aligned bounding box (lo, hi) in the inertial frame."""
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


def rpy_to_matrix(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """R = Rz(yaw) @ Ry(pitch) @ Rx(roll), the convention of pybullet's getQuaternionFromEuler."""
    cr, sr = np.cos(roll), np.sin(roll)
    cp, sp = np.cos(pitch), np.sin(pitch)
    cy, sy = np.cos(yaw), np.sin(yaw)
    rz = np.array([[cy, -sy, 0.0], [sy, cy, 0.0], [0.0, 0.0, 1.0]])
    ry = np.array([[cp, 0.0, sp], [0.0, 1.0, 0.0], [-sp, 0.0, cp]])
    rx = np.array([[1.0, 0.0, 0.0], [0.0, cr, -sr], [0.0, sr, cr]])
    return rz @ ry @ rx


def matrix_to_quaternion(r: np.ndarray) -> tuple[float, float, float, float]:
    """Rotation matrix -> quaternion (x, y, z, w), pybullet's order."""
    m = np.asarray(r, dtype=float)
    tr = m[0, 0] + m[1, 1] + m[2, 2]
    if tr > 0:
        s = 2.0 * np.sqrt(tr + 1.0)
        w, x = 0.25 * s, (m[2, 1] - m[1, 2]) / s
        y, z = (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = 2.0 * np.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        w, x = (m[2, 1] - m[1, 2]) / s, 0.25 * s
        y, z = (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s
    elif m[1, 1] > m[2, 2]:
        s = 2.0 * np.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        w, x = (m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s
        y, z = 0.25 * s, (m[1, 2] + m[2, 1]) / s
    else:
        s = 2.0 * np.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        w, x = (m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s
        y, z = (m[1, 2] + m[2, 1]) / s, 0.25 * s
    return (float(x), float(y), float(z), float(w))
