"""The three metrics of Table I (Sec. IV-C): SR, S-DOD (eq. 12) and ACE (eq. 13).

- SR: mean of S_n, with S_n = 0 if trial n collided or left the 25 m tube, else 1.
- S-DOD: (1/N) sum_n S_n d_opt / d_n, where d_n is the mean over the trial's control steps of
  ||p(t_i) - p_r(t_i)|| and d_opt the mean distance to the requested line of the points of the
  optimal path (Dijkstra on the ground-truth voxel grid, obstacles inflated by the MAV radius).
  Both distances are floored at `paper.DOD_FLOOR` (1 cm) and the ratio is capped at
  `paper.DOD_RATIO_MAX` = 1. On a free line d_opt = 0 and eq. 12 is 0 for every trial however
  well it tracks; with the floor a trial exactly on the line scores 1 and any other one
  ~0.01 m / d_n. The floor sits well below the d_opt of every evaluation scenario (0.04-0.2 m
  measured), so there it changes nothing. The cap: a grid-quantised d_opt can sit slightly above
  a real trajectory's d_n, which would push the ratio past the maximum of 1 the paper gives it.
- ACE: Table I's ceiling of exactly 12.00 = 3 j_max^2 is the value of ||u||^2 with all three jerk
  components saturated, so ACE is the mean over trials of the time-average of ||u(t_i)||^2;
  ACE_eq13 is eq. 13 as printed, the mean over trials of sum_i ||u(t_i)|| dt.

The optimal path is computed once per world and cached on disk (see `d_opt`).
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
import pandas as pd
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from mavca import paper
from mavca.atomic import savez_atomic
from mavca.worlds import SCENARIOS, World

GROUP_KEYS = ("method", "scenario", "v_d")
_CACHE_VERSION = 1


# --- Per-trial quantities ----------------------------------------------------------------------
FAILURE_KINDS = ("success", "collision", "stall", "drift")
STALL_LAG = 20.0  # a deviation failure with the MAV this far behind p_r along x is a stall [m]


def failure_kind(trial: Mapping) -> str:
    """How a trial ended: "success", "collision", "stall" (||e_p|| > e_p_max because the MAV
    stopped in a local minimum and the request ran on: it ends over STALL_LAG behind p_r
    along x) or "drift" (any other ||e_p|| > e_p_max). A time-out (i = i_max) is a success.

    `trial` is a results row: collision, deviation_exceeded, steps, x_final, v_d.
    """
    if trial["collision"]:
        return "collision"
    if not trial["deviation_exceeded"]:
        return "success"
    lag = float(trial["v_d"]) * int(trial["steps"]) * paper.DT - float(trial["x_final"])
    return "stall" if lag > STALL_LAG else "drift"


def success(trial: Mapping | pd.DataFrame) -> int | pd.Series:
    """S_n: 0 if the trial collided or exceeded ||e_p|| > e_p_max, else 1.

    The one success rule of the study. `trial` is one trial (a results row, the env's final
    info) or a DataFrame of trials, for which it returns the column of S_n.
    """
    failed = np.asarray(trial["collision"], bool) | np.asarray(trial["deviation_exceeded"], bool)
    s_n = (~failed).astype(int)
    if isinstance(trial, pd.DataFrame):
        return pd.Series(s_n, index=trial.index, name="S_n")
    return int(s_n)


def mean_displacement(p: np.ndarray, p_r: np.ndarray) -> float:
    """d_n: mean over control steps of ||p(t_i) - p_r(t_i)|| (rows are steps)."""
    p, p_r = np.atleast_2d(np.asarray(p, float)), np.atleast_2d(np.asarray(p_r, float))
    if p.shape != p_r.shape or p.shape[-1] != 3 or len(p) == 0:
        raise ValueError(f"p and p_r must both be (N>0, 3), got {p.shape} and {p_r.shape}")
    return float(np.linalg.norm(p - p_r, axis=1).mean())


def ace(jerks: np.ndarray, dt: float = paper.DT) -> float:
    """Time-average of ||u||^2 over a trial (u held over each period): 12.0 when all saturate."""
    del dt  # every period has the same length, so the time-average is the mean over steps
    u = _jerks(jerks)
    return float(np.sum(u * u, axis=1).mean())


def ace_eq13(jerks: np.ndarray, dt: float = paper.DT) -> float:
    """Eq. 13 as printed, for one trial: integral of ||u(t)|| dt with u held over each period."""
    u = _jerks(jerks)
    return float(np.linalg.norm(u, axis=1).sum() * dt)


def _jerks(jerks: np.ndarray) -> np.ndarray:
    u = np.atleast_2d(np.asarray(jerks, float))
    if u.shape[-1] != 3 or len(u) == 0:
        raise ValueError(f"jerks must be (N>0, 3), got {u.shape}")
    return u


def dod_ratio(d_opt: float | np.ndarray, d_n: float | np.ndarray) -> np.ndarray:
    """d_opt / d_n of eq. 12, both floored at DOD_FLOOR and the ratio capped at DOD_RATIO_MAX."""
    floor = paper.DOD_FLOOR
    ratio = np.maximum(d_opt, floor) / np.maximum(d_n, floor)
    return np.minimum(ratio, paper.DOD_RATIO_MAX)


# --- Aggregation -------------------------------------------------------------------------------
def summarize(trials: pd.DataFrame) -> pd.DataFrame:
    """One row per (method, scenario, v_d): SR, S_DOD, ACE, ACE_eq13 and n_trials.

    `trials` needs the columns of `mavca.evaluation.run_trials`: method, scenario, v_d,
    collision, deviation_exceeded, mean_displacement, d_opt, ace, ace_eq13.
    """
    needed = {*GROUP_KEYS, "collision", "deviation_exceeded", "mean_displacement", "d_opt"}
    needed |= {"ace", "ace_eq13"}
    missing = sorted(needed - set(trials.columns))
    if missing:
        raise ValueError(f"trials lack columns {missing}; needed: {sorted(needed)}")
    df = trials.copy()
    df["S_n"] = success(df)
    df["_dod"] = df["S_n"] * dod_ratio(df["d_opt"].to_numpy(float), df["mean_displacement"])
    out = (
        df.groupby(list(GROUP_KEYS), sort=False)
        .agg(
            SR=("S_n", "mean"),
            S_DOD=("_dod", "mean"),
            ACE=("ace", "mean"),
            ACE_eq13=("ace_eq13", "mean"),
            n_trials=("S_n", "size"),
        )
        .reset_index()
    )
    return _table_order(out)


def _table_order(df: pd.DataFrame) -> pd.DataFrame:
    """Sort rows as Table I: by method, speed, then scenario in `mavca.SCENARIOS` order."""
    rank = {name: i for i, name in enumerate(SCENARIOS)}
    key = df["scenario"].map(lambda s: rank.get(s, len(rank)))
    order = np.lexsort((df["scenario"].astype(str), key, df["v_d"], df["method"].astype(str)))
    return df.iloc[order].reset_index(drop=True)


# --- Ground truth geometry ---------------------------------------------------------------------
def world_distance(points: np.ndarray, world: World) -> np.ndarray:
    """Unsigned distance from each point (N, 3) to the nearest primitive of the world."""
    pts = np.asarray(points, float).reshape(-1, 3)
    d = np.full(len(pts), np.inf)
    for prim in world.primitives:
        d = np.minimum(d, prim.distance(pts))
    return d


def dod_grid(world: World, resolution: float = paper.DOD_VOXEL) -> tuple[np.ndarray, ...]:
    """Node coordinates of the S-DOD grid: (xs, ys, zs), each a 1-D array.

    Nodes lie on integer multiples of `resolution`, so the start p_r(t0) = 0 and the requested
    line y = z = 0 are nodes. The grid spans world.bounds, clipped laterally to |y|, |z| <=
    e_p_max (a path further out would end the trial anyway) and in x to the segment's
    neighbourhood.
    """
    lo, hi = np.asarray(world.bounds[0], float), np.asarray(world.bounds[1], float)
    cap = paper.E_P_MAX
    lo = np.maximum(lo, [-cap, -cap, -cap])
    hi = np.minimum(hi, [world.x_max + cap, cap, cap])
    axes = []
    for a in range(3):
        k0, k1 = np.ceil(lo[a] / resolution - 1e-9), np.floor(hi[a] / resolution + 1e-9)
        axes.append(np.arange(k0, k1 + 1) * resolution)
    return tuple(axes)


def blocked_mask(
    world: World,
    axes: Sequence[np.ndarray],
    radius: float = paper.MAV_RADIUS,
) -> np.ndarray:
    """Boolean grid: True where the node is within `radius` of a primitive (the MAV would hit)."""
    xs, ys, zs = axes
    blocked = np.zeros((len(xs), len(ys), len(zs)), dtype=bool)
    for prim in world.primitives:
        lo, hi = prim.aabb()
        idx = [
            np.flatnonzero((ax >= lo[a] - radius) & (ax <= hi[a] + radius))
            for a, ax in enumerate(axes)
        ]
        if any(len(i) == 0 for i in idx):
            continue
        sl = tuple(slice(i[0], i[-1] + 1) for i in idx)
        gx, gy, gz = np.meshgrid(xs[sl[0]], ys[sl[1]], zs[sl[2]], indexing="ij")
        pts = np.stack([gx.ravel(), gy.ravel(), gz.ravel()], axis=1)
        hit = (prim.distance(pts) <= radius).reshape(gx.shape)
        blocked[sl] |= hit
    return blocked


# The 13 "forward" offsets of the 26-neighbourhood; the graph is undirected.
_OFFSETS = np.array([d for d in np.ndindex(3, 3, 3) if (np.array(d) - 1).tolist() > [0, 0, 0]]) - 1


def _grid_graph(free: np.ndarray, e: np.ndarray, resolution: float, lam: float) -> coo_matrix:
    """Sparse 26-connected graph over free nodes; edge cost = length * (1 + lam * mean e)."""
    shape = free.shape
    flat = np.arange(free.size).reshape(shape)
    rows, cols, costs = [], [], []
    for off in _OFFSETS:
        src = tuple(slice(max(0, -o), shape[a] - max(0, o)) for a, o in enumerate(off))
        dst = tuple(slice(max(0, o), shape[a] - max(0, -o)) for a, o in enumerate(off))
        ok = free[src] & free[dst]
        length = resolution * float(np.linalg.norm(off))
        rows.append(flat[src][ok])
        cols.append(flat[dst][ok])
        costs.append(length * (1.0 + lam * 0.5 * (e[src][ok] + e[dst][ok])))
    r, c, w = np.concatenate(rows), np.concatenate(cols), np.concatenate(costs)
    return coo_matrix((w, (r, c)), shape=(free.size, free.size))


def optimal_path(
    world: World,
    resolution: float = paper.DOD_VOXEL,
    lam: float = paper.DOD_LAMBDA,
    radius: float = paper.MAV_RADIUS,
) -> tuple[np.ndarray, float]:
    """The S-DOD optimal path from p_r(t0) = 0 to p_r(T_max) = (x_max, 0, 0) and its d_opt.

    Dijkstra on the ground-truth grid (26-connected, `resolution` m, nodes within `radius` of a
    primitive blocked), edge cost = length * (1 + lam * e), e the mean of the two nodes'
    distances to the line y = z = 0. If the goal node itself is blocked or unreachable, the path
    ends at the cheapest reachable node of the plane x = x_max. d_opt is the mean distance to the
    line over the path's nodes (one per node: with lam = 10 the path advances about one node in
    x per node, so this is close to sampling evenly along x).
    Returns (path (N, 3), d_opt).
    """
    axes = dod_grid(world, resolution)
    xs, ys, zs = axes
    free = ~blocked_mask(world, axes, radius)
    _, gy, gz = np.meshgrid(xs, ys, zs, indexing="ij")
    e = np.hypot(gy, gz)
    start = _node_index(axes, (0.0, 0.0, 0.0))
    if not free[start]:
        raise ValueError(f"world {world.name!r}: the start p_r(t0) = 0 is inside an obstacle")
    graph = _grid_graph(free, e, resolution, lam).tocsr()
    flat_start = np.ravel_multi_index(start, free.shape)
    dist, pred = dijkstra(graph, directed=False, indices=flat_start, return_predecessors=True)
    goal = _goal_node(world, axes, dist.reshape(free.shape))
    nodes = [np.ravel_multi_index(goal, free.shape)]
    while nodes[-1] != flat_start:
        nodes.append(pred[nodes[-1]])
    ix, iy, iz = np.unravel_index(np.array(nodes[::-1]), free.shape)
    path = np.stack([xs[ix], ys[iy], zs[iz]], axis=1)
    return path, float(np.hypot(path[:, 1], path[:, 2]).mean())


def _node_index(axes: Sequence[np.ndarray], point: Sequence[float]) -> tuple[int, int, int]:
    return tuple(int(np.argmin(np.abs(ax - c))) for ax, c in zip(axes, point, strict=True))


def _goal_node(world: World, axes: Sequence[np.ndarray], dist: np.ndarray) -> tuple[int, ...]:
    goal = _node_index(axes, (world.x_max, 0.0, 0.0))
    if np.isfinite(dist[goal]):
        return goal
    plane = dist[goal[0]]
    if not np.isfinite(plane).any():
        raise ValueError(f"world {world.name!r}: no free path reaches the plane x = x_max")
    iy, iz = np.unravel_index(np.argmin(plane), plane.shape)
    return (goal[0], int(iy), int(iz))


# --- Cache -------------------------------------------------------------------------------------
def cache_dir() -> Path:
    """Where d_opt results live: $MAVCA_CACHE/dopt, else ~/.cache/mavca/dopt."""
    root = os.environ.get("MAVCA_CACHE")
    return (Path(root) if root else Path.home() / ".cache" / "mavca") / "dopt"


def world_hash(world: World) -> str:
    """Hash of everything that shapes the optimal path: primitive geometry, bounds, x_max."""
    geometry = [(p.kind, p.position, p.size, p.rpy) for p in world.primitives]
    text = json.dumps([geometry, world.bounds, world.x_max], default=float)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def d_opt(
    world: World,
    scenario_key: str | None = None,
    resolution: float = paper.DOD_VOXEL,
    lam: float = paper.DOD_LAMBDA,
    radius: float = paper.MAV_RADIUS,
) -> float:
    """d_opt of `world`, from the on-disk cache when present (computed and stored otherwise).

    The cache key is the scenario name (default world.name), the resolution, lambda, the MAV
    radius and a hash of the world's geometry, so a changed layout is never served stale.
    """
    return cached_optimal_path(world, scenario_key, resolution, lam, radius)[1]


def cached_optimal_path(
    world: World,
    scenario_key: str | None = None,
    resolution: float = paper.DOD_VOXEL,
    lam: float = paper.DOD_LAMBDA,
    radius: float = paper.MAV_RADIUS,
) -> tuple[np.ndarray, float]:
    """`optimal_path` through the on-disk cache (npz, written atomically)."""
    key = scenario_key or world.name
    name = f"{key}_res{resolution:g}_lam{lam:g}_r{radius:g}_v{_CACHE_VERSION}_{world_hash(world)}"
    path_file = cache_dir() / f"{name}.npz"
    if path_file.exists():
        with np.load(path_file) as z:
            return z["path"], float(z["d_opt"])
    path, value = optimal_path(world, resolution, lam, radius)
    savez_atomic(path_file, path=path, d_opt=np.float64(value))
    return path, value
