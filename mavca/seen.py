"""The expert's plan on what the camera has seen: a teacher the student can imitate.

The privileged expert (`mavca.expert`) plans on the whole world, so its labels depend on what
no single frame shows (an opening behind the obstacle ahead, a wall beyond the view). This
plan is the same cost-to-go on the same 0.5 m grid, but a cell is blocked only where a depth
pixel of the MAV's own camera (`image_size`, ray cast exactly, `mavca.raycast`) has hit within
`depth_max` of it (MAV radius + EXPERT_MARGIN, as the privileged plan's cells). Unseen cells
count as free. With `memory` the blocked cells of every frame so far are kept (a map of the
observation history, the issue's "teacher that plans on what the camera has seen"); without,
only the current frame's (a teacher that knows no more than the student's one frame, at the
camera's full resolution rather than the 9 x 16 grid).

The dynamic programme is redone every step, but only over the slices between the MAV and the
last seen cell (+ SEEN_PAD): beyond them nothing is seen, so the cost-to-go there is the one of
the empty grid, computed once per world, and it closes the window. The grid's extent (the
world's bounds, capped at e_p,max) is known; what is inside it is not.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
from scipy import ndimage

from mavca import metrics, paper, raycast
from mavca.camera import backproject
from mavca.expert import (
    EXPERT_CLEARANCE,
    EXPERT_LAMBDA,
    EXPERT_MARGIN,
    EXPERT_SIDE_BIAS,
    EXPERT_STRIDE,
    EXPERT_VOXEL,
    Expert,
    Plan,
    _dynamic_programme,
    backward,
)
from mavca.worlds.primitives import World

SEEN_IMAGE_SIZE = (36, 64)  # the student's camera (the cpu profile's), one ray per pixel
SEEN_DEPTH_MAX = 20.0  # [m] hits beyond this are not mapped: the student's grid's depth_max
SEEN_PAD = 4  # slices (2 m) beyond the last seen cell and behind the MAV inside the window
SIGHTS = ("world", "seen", "frame")  # what a plan knows: all, the history of frames, one frame


class SeenPlan(Plan):
    """`Plan`'s interface (cost_at, blocked_at, room_at, path, ahead) on the cells seen so far.

    Call `observe(position, rotation)` each step before the plan is used: it casts the camera's
    depth at that pose, maps its hits and replans the window ahead of the MAV."""

    def __init__(
        self,
        world: World,
        clearance_gain: float,
        memory: bool = True,
        image_size: tuple[int, int] = SEEN_IMAGE_SIZE,
        depth_max: float = SEEN_DEPTH_MAX,
        body_fixed: bool = paper.CAMERA_BODY_FIXED,
    ) -> None:
        self.world, self.resolution = world, EXPERT_VOXEL
        self.clearance_gain, self.memory = float(clearance_gain), bool(memory)
        self.depth_max, self.body_fixed = float(depth_max), bool(body_fixed)
        self.axes = metrics.dod_grid(world, self.resolution)
        xs, ys, zs = self.axes
        self._scene = raycast.Scene.from_world(world)
        self._camera = raycast.Camera.make(image_size)
        self._inflate = paper.MAV_RADIUS + EXPERT_MARGIN
        # node offsets that can lie within the inflation of a point whose nearest node is 0
        reach = int(np.ceil(self._inflate / self.resolution)) + 1
        grid = np.stack(np.meshgrid(*[np.arange(-reach, reach + 1)] * 3, indexing="ij"), -1)
        grid = grid.reshape(-1, 3)
        bound = self._inflate + self.resolution * np.sqrt(3) / 2
        self._offsets = grid[np.linalg.norm(grid * self.resolution, axis=1) <= bound]
        shape = (len(xs), len(ys), len(zs))
        _, gy, gz = np.meshgrid(xs, ys, zs, indexing="ij")
        base = 1.0 + EXPERT_LAMBDA * np.hypot(gy, gz)
        self._base = base + EXPERT_SIDE_BIAS * (np.tanh(-gy) + np.tanh(-gz))
        self.seen = np.zeros(shape, dtype=bool)  # blocked cells the camera has shown
        self.free = np.ones(shape, dtype=bool)
        self.clearance = np.full(shape, np.inf)
        self.room = self.clearance
        self.cost_to_go, self.move = _dynamic_programme(
            self.free, self._base, xs, world.x_max, self.resolution, EXPERT_STRIDE
        )
        self._empty_cost = self.cost_to_go.copy()  # the cost-to-go where nothing is seen
        self._goal = int(np.argmin(np.abs(xs - world.x_max)))
        self._worst = float(self._empty_cost[np.isfinite(self._empty_cost)].max()) + 1.0

    def observe(self, position: np.ndarray, rotation: np.ndarray) -> None:
        """Map the depth hits of the camera at this pose, then replan ahead of the MAV."""
        p = np.asarray(position, float)
        depth = raycast.cast_depth(
            self._scene, self._camera, p[None], np.asarray(rotation, float)[None],
            self.depth_max, paper.CAMERA_NEAR, self.body_fixed,
        )[0]  # fmt: skip
        points = backproject(depth, p, rotation, paper.FOV_DEG, self.body_fixed, self.depth_max)
        if not self.memory:
            self.seen[:] = False
        self._mark(points)
        self._replan(self.index(p)[0])

    def _mark(self, points: np.ndarray) -> None:
        """Block every cell whose node lies within MAV radius + margin of a point."""
        if len(points) == 0:
            return
        lo = np.array([ax[0] for ax in self.axes])
        n = np.array([len(ax) for ax in self.axes])
        nearest = np.rint((points - lo) / self.resolution).astype(int)
        nodes = (nearest[:, None, :] + self._offsets[None]) * self.resolution + lo
        near = np.einsum("nok,nok->no", nodes - points[:, None], nodes - points[:, None])
        cells = (nearest[:, None, :] + self._offsets[None])[near <= self._inflate**2]
        cells = cells[np.all((cells >= 0) & (cells < n), axis=1)]
        self.seen[cells[:, 0], cells[:, 1], cells[:, 2]] = True

    def _replan(self, i_mav: int) -> None:
        """Redo the clearance and the dynamic programme from the MAV's slice to the first
        slice past SEEN_PAD beyond the last seen cell (the empty grid's cost-to-go there)."""
        i0 = max(0, i_mav - 1)
        seen_x = np.flatnonzero(self.seen[i0:].any(axis=(1, 2)))
        last = i0 + (int(seen_x[-1]) if len(seen_x) else 0)
        end = min(last + SEEN_PAD, self._goal)  # the slice whose cost-to-go closes the window
        self.free[i0:] = ~self.seen[i0:]
        lo = max(0, i0 - SEEN_PAD)
        block = self.free[lo : end + 1]
        room = ndimage.distance_transform_edt(block) * self.resolution if not block.all() else (
            np.full(block.shape, np.inf))  # fmt: skip
        self.clearance[i0 : end + 1] = room[i0 - lo :]
        self.clearance[end + 1 :] = np.inf
        penalty = np.maximum(0.0, 1.0 - self.clearance[i0 : end + 1] / EXPERT_CLEARANCE)
        cell = self._base[i0 : end + 1] + self.clearance_gain * penalty
        cost = self.cost_to_go[i0 : end + 1]
        if end == self._goal:
            cost[-1] = np.where(self.free[end], 0.0, np.inf)
        else:
            cost[-1] = np.where(self.free[end], self._empty_cost[end], np.inf)
        backward(self.free[i0 : end + 1], cell, cost, self.move[i0 : end + 1], i0,
                 self.resolution, EXPERT_STRIDE)  # fmt: skip
        self.cost_to_go[end + 1 : self._goal] = self._empty_cost[end + 1 : self._goal]
        self.cost_to_go[self._goal :] = np.where(self.free[self._goal :], 0.0, np.inf)
        finite = cost[np.isfinite(cost)]
        self._worst = max(self._worst, float(finite.max(initial=0.0)) + 1.0)


def check_sight(sight: str) -> str:
    """`sight` or ValueError naming the valid ones."""
    if sight not in SIGHTS:
        raise ValueError(f"sight must be one of {SIGHTS}, got {sight!r}")
    return sight


class SeenExpert(Expert):
    """`Expert` on a `SeenPlan`: every episode starts with nothing seen, every step maps the
    camera's view at the pose of `info` before the candidates are scored."""

    def __init__(self, memory: bool = True, **settings) -> None:  # noqa: ANN003
        super().__init__(**settings)
        self.memory = bool(memory)

    def plan(self, world: World) -> SeenPlan:
        if id(world) not in self._plans:
            self._plans = {id(world): SeenPlan(world, self.clearance_gain, memory=self.memory)}
        self.world = world
        return self._plans[id(world)]

    def reset(self, world: World) -> None:
        self._plans.pop(id(world), None)
        self.plan(world)

    def look(self, plan: SeenPlan, info: Mapping) -> None:
        plan.observe(np.asarray(info["position"], float), np.asarray(info["rotation"], float))


def make_expert(sight: str = "world", **settings) -> Expert:  # noqa: ANN003
    """The expert of `Expert`'s settings that knows what `sight` allows: "world" the privileged
    `Expert`, "seen" and "frame" a `SeenExpert` with and without memory."""
    if check_sight(sight) == "world":
        return Expert(**settings)
    return SeenExpert(memory=sight == "seen", **settings)
