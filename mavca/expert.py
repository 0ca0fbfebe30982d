"""A privileged expert: plans on the ground-truth grid, flies by sampled jerk rollouts.

It sees what the policy never does (the world's primitives), so it is a teacher, not a method:
its demonstrations warm-start the policy (`mavca.imitation`), and it labels the states the
policy visits (DAgger). The plan is a cost-to-go over a 0.5 m grid, computed once per world by
dynamic programming along x (every move advances one cell in x and at most one cell in y and
z, and moves sideways only every EXPERT_STRIDE-th cell, so the plan never asks for more than
atan(1 / EXPERT_STRIDE) off the flight direction, which the jerk-limited MAV can follow):

    edge cost = length * (1 + EXPERT_LAMBDA * e + EXPERT_CLEARANCE_GAIN * max(0, 1 - c / C))

with e the distance of the cell to the requested line (the S-DOD cost of eq. 12) and c its
clearance to the nearest obstacle (distance transform of the free grid, C = EXPERT_CLEARANCE):
the plan hugs the line where nothing is in the way and passes obstacles with room to spare.
Cells within MAV radius + EXPERT_MARGIN of a primitive are blocked.

Each step the controller rolls out candidate lateral/vertical jerk sequences with the exact
triple integrator, penalises those that enter a blocked cell, scores the rest by the cost-to-go
where they end, and applies the softmin-weighted first move (a smooth label to imitate). The
candidates hold one of EXPERT_LEVELS for the first EXPERT_PHASE steps, then -1/0/1, over
EXPERT_HORIZON steps (2.4 s); a level held for longer leaves the corridor, so the look-ahead
stays short (docs/experiments.md: a longer "brake" family and a path-tracking one did worse).
Two options shape the expert further: `path_gain` adds that weight [1/m^2] times the
rollouts' squared distance to the plan's path to their score (the cost-to-go then decides where
to go, the path term keeps them from drifting up the shallow cost-to-go where nothing is near),
counted only at rollout points with at least `path_room` of room (a restoring pull in open
space that leaves the choices near obstacles to the cost-to-go); `structure_clearance=False`
measures the plan's room from the placed obstacles only (the floor, walls and ceiling still
block, but no longer push the plan up).
The forward axis tracks v_d plus a correction of the lag behind p_r through the baseline's
velocity and acceleration layers (eq. 10, 11). The cost-to-go is defined in every cell, so the
expert can label any state the policy visits.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
from scipy import ndimage

from mavca import dynamics, metrics, paper
from mavca.baseline import cascade
from mavca.worlds.primitives import STRUCTURE_LABELS, World

EXPERT_VOXEL = 0.5  # grid of the plan [m] (the S-DOD grid)
EXPERT_MARGIN = 0.3  # blocked within MAV radius + this of an obstacle [m]
EXPERT_STRIDE = 3  # a sideways move at most every 3rd cell in x (slope 1/3)
EXPERT_LAMBDA = 1.0  # weight of the distance to the line in the edge cost [1/m]
EXPERT_SIDE_BIAS = 0.3  # a consistent side where passing either way costs about the same
EXPERT_CLEARANCE = 1.5  # clearance below which the edge cost grows [m]
EXPERT_CLEARANCE_GAIN = 4.0  # weight of the clearance penalty
EXPERT_HORIZON = 12  # rollout steps of each candidate (2.4 s)
EXPERT_PHASE = 3  # steps of the first jerk level of a candidate
EXPERT_LEVELS = (-1.0, -0.5, 0.0, 0.5, 1.0)  # first-phase jerk levels per axis (action units)
EXPERT_COLLISION_COST = 1e4  # a rollout point in a blocked cell (earlier costs more)
EXPERT_ACCEL_COST = 0.5  # terminal lateral/vertical acceleration, for a calm arrival
EXPERT_TEMPERATURE = 2.0  # default softmin temperature over candidate scores (0: the best one)
EXPERT_K_X = 0.5  # forward velocity correction per metre of lag behind p_r [1/s]
EXPERT_K_V, EXPERT_K_A = 1.0, 3.0  # velocity and acceleration layers (eq. 10, 11)
EXPERT_V_MAX_FACTOR = 1.5  # |v_ref| <= this * |v_d|, as APF-CATF


class Plan:
    """Cost-to-go of one world on the expert grid, and the greedy move out of every cell."""

    def __init__(
        self,
        world: World,
        resolution: float = EXPERT_VOXEL,
        clearance_gain: float = EXPERT_CLEARANCE_GAIN,
        structure_clearance: bool = True,
    ) -> None:
        self.world, self.resolution = world, resolution
        self.axes = metrics.dod_grid(world, resolution)
        xs, ys, zs = self.axes
        inflate = paper.MAV_RADIUS + EXPERT_MARGIN
        free = ~metrics.blocked_mask(world, self.axes, inflate)
        clearance = _distance_to_blocked(free, resolution)
        if structure_clearance:
            room = clearance
        else:  # room from placed obstacles only: the floor, walls and ceiling only block
            placed = metrics.blocked_mask(obstacles(world), self.axes, inflate)
            room = _distance_to_blocked(~placed, resolution)
        _, gy, gz = np.meshgrid(xs, ys, zs, indexing="ij")
        penalty = np.maximum(0.0, 1.0 - room / EXPERT_CLEARANCE)
        cell = 1.0 + EXPERT_LAMBDA * np.hypot(gy, gz) + clearance_gain * penalty
        cell += EXPERT_SIDE_BIAS * (np.tanh(-gy) + np.tanh(-gz))  # near-ties: pass left, above
        self.free, self.clearance = free, clearance  # clearance: to the nearest blocked cell [m]
        self.room = room  # what the clearance penalty measures (obstacles only, if so chosen)
        self.cost_to_go, self.move = _dynamic_programme(
            free, cell, xs, world.x_max, resolution, EXPERT_STRIDE
        )
        finite = self.cost_to_go[np.isfinite(self.cost_to_go)]
        self._worst = float(finite.max(initial=0.0)) + 1.0

    def index(self, p: np.ndarray) -> tuple[int, int, int]:
        """The grid cell nearest to p (clipped into the grid)."""
        return tuple(
            int(np.clip(np.rint((c - ax[0]) / self.resolution), 0, len(ax) - 1))
            for c, ax in zip(p, self.axes, strict=True)
        )

    def _indices(self, pts: np.ndarray) -> tuple[np.ndarray, ...]:
        return tuple(
            np.clip(np.rint((pts[:, a] - ax[0]) / self.resolution).astype(int), 0, len(ax) - 1)
            for a, ax in enumerate(self.axes)
        )

    def blocked_at(self, pts: np.ndarray) -> np.ndarray:
        """True for points (N, 3) in a blocked cell or outside the grid laterally."""
        idx = self._indices(pts)
        out = np.zeros(len(pts), dtype=bool)
        for a, ax in enumerate(self.axes[1:], start=1):
            out |= (pts[:, a] < ax[0]) | (pts[:, a] > ax[-1])
        return out | ~self.free[idx]

    def clearance_at(self, pts: np.ndarray) -> np.ndarray:
        """Distance [m] from the cells of points (N, 3) to the nearest blocked cell (0 inside
        one): the room left beyond MAV radius + EXPERT_MARGIN."""
        return self.clearance[self._indices(pts)]

    def room_at(self, pts: np.ndarray) -> np.ndarray:
        """The room [m] the plan's clearance penalty sees at points (N, 3): `clearance_at`, or
        with structure_clearance=False the distance to the nearest placed obstacle's cells."""
        return self.room[self._indices(pts)]

    def cost_at(self, pts: np.ndarray) -> np.ndarray:
        """Cost-to-go of the cells of points (N, 3); blocked cells: the worst finite cost + 1."""
        c = self.cost_to_go[self._indices(pts)]
        return np.where(np.isfinite(c), c, self._worst)

    def point(self, idx: tuple[int, int, int]) -> np.ndarray:
        return np.array([ax[i] for ax, i in zip(self.axes, idx, strict=True)])

    def ahead(self, p: np.ndarray, distance: float) -> np.ndarray:
        """The plan point `distance` ahead in x of the cell nearest to p (the cheapest free
        neighbour cell is the start when p's own cell is blocked)."""
        i, j, k = self._start(p)
        steps = max(1, int(round(distance / self.resolution)))
        nx = len(self.axes[0])
        for _ in range(steps):
            if i >= nx - 1:
                break
            dj, dk = self.move[i, j, k]
            i, j, k = i + 1, j + int(dj), k + int(dk)
        return self.point((i, j, k))

    def path(self, p: np.ndarray, cells: int) -> np.ndarray:
        """The plan's path (cells + 1, 3) out of the cell nearest to p (as `ahead`), one point
        per cell in x, ending early at the grid's last slice."""
        i, j, k = self._start(p)
        points = [self.point((i, j, k))]
        for _ in range(min(cells, len(self.axes[0]) - 1 - i)):
            dj, dk = self.move[i, j, k]
            i, j, k = i + 1, j + int(dj), k + int(dk)
            points.append(self.point((i, j, k)))
        return np.array(points)

    def _start(self, p: np.ndarray) -> tuple[int, int, int]:
        i, j, k = self.index(p)
        if np.isfinite(self.cost_to_go[i, j, k]):
            return i, j, k
        ny, nz = self.free.shape[1:]
        best, arg = np.inf, (i, j, k)
        for dj in range(-3, 4):
            for dk in range(-3, 4):
                jj, kk = j + dj, k + dk
                if 0 <= jj < ny and 0 <= kk < nz and self.cost_to_go[i, jj, kk] < best:
                    best, arg = self.cost_to_go[i, jj, kk], (i, jj, kk)
        return arg


def _distance_to_blocked(free: np.ndarray, resolution: float) -> np.ndarray:
    """Distance [m] from every cell to the nearest blocked one (inf where none is blocked: the
    distance transform is undefined without a background)."""
    if free.all():
        return np.full(free.shape, np.inf)
    return ndimage.distance_transform_edt(free) * resolution


def _dynamic_programme(
    free: np.ndarray,
    cell: np.ndarray,
    xs: np.ndarray,
    x_max: float,
    resolution: float,
    stride: int,
) -> tuple[np.ndarray, np.ndarray]:
    """Backward DP over x slices: cost-to-go (inf where blocked or stuck) and the best (dy, dz)
    move of every cell. The goal is every free cell of the slice nearest to x_max."""
    nx, ny, nz = free.shape
    goal = int(np.argmin(np.abs(xs - x_max)))
    cost = np.full(free.shape, np.inf)
    move = np.zeros((nx, ny, nz, 2), dtype=np.int8)
    cost[goal:][free[goal:]] = 0.0
    moves = [(dj, dk) for dj in (-1, 0, 1) for dk in (-1, 0, 1)]
    lengths = {m: resolution * np.sqrt(1.0 + m[0] ** 2 + m[1] ** 2) for m in moves}
    for i in range(goal - 1, -1, -1):
        best = np.full((ny, nz), np.inf)
        arg = np.zeros((ny, nz, 2), dtype=np.int8)
        for dj, dk in moves if i % stride == 0 else [(0, 0)]:
            nxt = np.full((ny, nz), np.inf)
            src_j = slice(max(0, -dj), ny - max(0, dj))
            src_k = slice(max(0, -dk), nz - max(0, dk))
            dst_j = slice(max(0, dj), ny - max(0, -dj))
            dst_k = slice(max(0, dk), nz - max(0, -dk))
            nxt[src_j, src_k] = cost[i + 1, dst_j, dst_k]
            ahead = np.roll(np.roll(cell[i + 1], -dj, 0), -dk, 1)
            c = nxt + lengths[(dj, dk)] * 0.5 * (cell[i] + ahead)
            better = c < best
            best[better] = c[better]
            arg[better] = (dj, dk)
        best[~free[i]] = np.inf
        cost[i], move[i] = best, arg
    return cost, move


class Expert:
    """The privileged controller: `act(obs, info)` -> action in [-1, 1]^3, as APFCATF.

    Needs `info["world"]` at the first step of each world (TeleopEnv's reset info carries it);
    plans are cached per world.
    """

    def __init__(
        self,
        temperature: float = EXPERT_TEMPERATURE,
        clearance_gain: float = EXPERT_CLEARANCE_GAIN,
        path_gain: float = 0.0,
        structure_clearance: bool = True,
        path_room: float = 0.0,
    ) -> None:
        if not temperature >= 0.0:
            raise ValueError(f"temperature must be >= 0 (0: the best candidate), got {temperature}")
        check_clearance_gain(clearance_gain)
        check_path_gain(path_gain)
        check_path_room(path_room)
        self.temperature = float(temperature)
        self.clearance_gain, self.path_gain = float(clearance_gain), float(path_gain)
        self.structure_clearance, self.path_room = bool(structure_clearance), float(path_room)
        self._plans: dict[int, Plan] = {}
        self.world: World | None = None

    def plan(self, world: World) -> Plan:
        """The plan of a world (cached: a plan costs a dynamic programme over the corridor)."""
        key = id(world)
        if key not in self._plans:
            if len(self._plans) > 8:
                self._plans.clear()
            self._plans[key] = Plan(
                world,
                clearance_gain=self.clearance_gain,
                structure_clearance=self.structure_clearance,
            )
        self.world = world
        return self._plans[key]

    def reset(self, world: World) -> None:
        self.plan(world)

    def act(self, obs: Mapping[str, np.ndarray], info: Mapping) -> np.ndarray:
        """The expert's action (`expert_action`) in the world of `info` (or the last one)."""
        del obs  # privileged: the expert reads the world, not the camera
        world = info.get("world", self.world)
        if world is None:
            raise ValueError("Expert needs the world: call reset(world) or pass info['world']")
        return expert_action(
            self.plan(world), info, self.temperature, self.path_gain, self.path_room
        )


def obstacles(world: World) -> World:
    """`world` without its structure (floor, walls, ceiling, ground, fence): what is placed in
    it."""
    placed = tuple(p for p in world.primitives if p.label not in STRUCTURE_LABELS)
    return World(world.name, placed, world.bounds, world.x_max, outdoor=world.outdoor)


def check_clearance_gain(gain: float, name: str = "clearance_gain") -> None:
    """ValueError unless the plan's clearance gain is >= 0."""
    if not gain >= 0.0:
        raise ValueError(f"{name} must be >= 0, got {gain}")


def check_path_room(room: float, name: str = "path_room") -> None:
    """ValueError unless the room above which the path term acts is >= 0 [m]."""
    if not room >= 0.0:
        raise ValueError(f"{name} must be >= 0 [m] (0: everywhere), got {room}")


def check_path_gain(gain: float, name: str = "path_gain") -> None:
    """ValueError unless the weight of the distance to the plan's path is >= 0."""
    if not gain >= 0.0:
        raise ValueError(f"{name} must be >= 0 [1/m^2], got {gain}")


def _candidates() -> np.ndarray:
    """Lateral/vertical jerk sequences (K, H, 2) in action units: one level for the first
    EXPERT_PHASE steps, another for the rest of the horizon."""
    levels = np.array(EXPERT_LEVELS)
    first = np.array([(a, b) for a in levels for b in levels])
    second = np.array([(a, b) for a in (-1.0, 0.0, 1.0) for b in (-1.0, 0.0, 1.0)])
    seqs = []
    for f in first:
        for g in second:
            seqs.append([f] * EXPERT_PHASE + [g] * (EXPERT_HORIZON - EXPERT_PHASE))
    return np.array(seqs)


_CANDIDATES = _candidates()


def expert_action(
    plan: Plan,
    info: Mapping,
    temperature: float = EXPERT_TEMPERATURE,
    path_gain: float = 0.0,
    path_room: float = 0.0,
) -> np.ndarray:
    """One expert step: the forward axis tracks v_d (and the lag behind p_r) through the
    cascade; the lateral and vertical jerk is the softmin (at `temperature`) of the candidates'
    first moves, scored by whether their rollouts (exact triple integrator) stay clear and by
    the cost-to-go where they end; temperature 0 takes the best one. `path_gain` adds that
    weight [1/m^2] times the squared distance of the rollouts to the plan's path to the score,
    counted only at rollout points with at least `path_room` metres of the plan's room (0:
    everywhere)."""
    p = np.asarray(info["position"], float)
    v, a = np.asarray(info["velocity"], float), np.asarray(info["acceleration"], float)
    v_d = np.asarray(info["v_d"], float)
    speed = float(np.linalg.norm(v_d))
    lag = float(np.asarray(info["reference"], float)[0] - p[0])
    v_ref_x = min(speed + EXPERT_K_X * lag, EXPERT_V_MAX_FACTOR * speed)
    u_x = float(cascade(np.array([v_ref_x, 0, 0]), v, a, k_v=EXPERT_K_V, k_a=EXPERT_K_A)[0])
    u_x /= paper.J_MAX

    first_moves, horizon = _CANDIDATES[:, 0], EXPERT_HORIZON
    k, dt = len(first_moves), paper.DT
    pos = np.tile(p, (k, 1))
    vel = np.tile(v, (k, 1))
    acc = np.tile(a, (k, 1))
    penalty = np.zeros(k)
    if path_gain > 0.0:  # the path as far as a rollout can get in x, plus two cells
        farthest = EXPERT_V_MAX_FACTOR * max(speed, abs(float(v[0]))) * horizon * dt
        path = plan.path(p, int(np.ceil(farthest / plan.resolution)) + 2)
    for step in range(horizon):
        u = np.empty((k, 3))
        u[:, 0] = u_x * paper.J_MAX if step == 0 else 0.0
        u[:, 1:] = _CANDIDATES[:, step] * paper.J_MAX
        halfway = dynamics.integrate_jerk(pos, vel, acc, u, dt / 2)[0]
        pos, vel, acc = dynamics.integrate_jerk(pos, vel, acc, u, dt)
        for q in (halfway, pos):
            penalty += np.where(plan.blocked_at(q), EXPERT_COLLISION_COST / (1 + step), 0.0)
            if path_gain > 0.0:
                off_y = q[:, 1] - np.interp(q[:, 0], path[:, 0], path[:, 1])
                off_z = q[:, 2] - np.interp(q[:, 0], path[:, 0], path[:, 2])
                where = plan.room_at(q) >= path_room if path_room > 0.0 else 1.0
                penalty += path_gain * where * (off_y**2 + off_z**2)
    score = penalty + EXPERT_ACCEL_COST * np.sum(acc[:, 1:] ** 2, axis=1) + plan.cost_at(pos)
    if temperature <= 0.0:
        first = first_moves[int(np.argmin(score))]
    else:  # softmin over the candidates' first moves (MPPI): a smooth label to imitate
        log_w = -(score - score.min()) / temperature
        w = np.exp(log_w - log_w.max())
        first = (w[:, None] * first_moves).sum(axis=0) / w.sum()
    return np.array([u_x, *first], dtype=np.float32)
