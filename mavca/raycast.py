"""Exact z-depth of the MAV camera by ray casting against a world's primitives, many cameras at
once, in numpy: the depth-only observation of `mavca/TeleopGrid-v0` (no renderer).

One ray per pixel of a small image (default 36 x 64, the cpu profile's camera), through the
pixel centre as `mavca.camera` defines it, so that a thin lamp pole shows up in exactly the
pixels the renderer would draw it in. A ray's parameter t is the z-depth itself: rays are
f + a l + b u with the camera's forward f, left l and up u, so (p - eye).f = t.

Cost is kept to what is in view: a primitive is tested only by cameras whose frustum, cut at
`depth_max` (beyond it the proximity grid is 0 anyway), its bounding box reaches, and only along
the rays of the pixel rectangle that box projects to. Axis-aligned boxes that tile a larger box
(the corridor's 5 m panels of floor, ceiling and walls) are merged first: the union is the same
solid, so depth is unchanged and a camera tests a few slabs instead of dozens of panels.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mavca import paper
from mavca.camera import camera_intrinsics, vertical_fov_deg
from mavca.worlds.primitives import World, rotations

BOX, CYLINDER, SPHERE = 0, 1, 2  # kind codes of `Scene.kind`
KIND_CODES = {"box": BOX, "cylinder": CYLINDER, "sphere": SPHERE}
MERGE_DECIMALS = 9  # box faces closer than 1e-9 m count as the same plane when merging
RECT_MARGIN = 1e-6  # pixels: a ray grazing a projected box edge is still tested
CHUNK_TESTS = 16384  # ray-primitive tests per numpy pass: the temporaries stay in cache
TINY_DIRECTION = 1e-30  # a zero axial ray component becomes this (cylinder caps, no 0 / 0)
_CORNERS = np.array([[i >> 2 & 1, i >> 1 & 1, i & 1] for i in range(8)], dtype=bool)
_EDGES = np.array([(a, b) for a in range(8) for b in range(a + 1, 8) if bin(a ^ b).count("1") == 1])


@dataclass(frozen=True)
class Scene:
    """A world's primitives as arrays: kind (P,), centre (P, 3), rotation (P, 3, 3) body ->
    inertial, size (P, 3) (box: half extents; cylinder: radius, radius, half height; sphere:
    radius thrice) and the bounding boxes lo, hi (P, 3)."""

    kind: np.ndarray
    centre: np.ndarray
    rotation: np.ndarray
    size: np.ndarray
    lo: np.ndarray
    hi: np.ndarray

    @classmethod
    def from_world(cls, world: World) -> Scene:
        prims = world.primitives
        kind = np.array([KIND_CODES[p.kind] for p in prims], dtype=np.int64)
        centre = np.array([p.position for p in prims], dtype=float).reshape(-1, 3)
        rot = rotations(np.array([p.rpy for p in prims], dtype=float).reshape(-1, 3))
        size = np.zeros((len(prims), 3))
        for i, p in enumerate(prims):
            size[i] = p.size if p.kind == "box" else (p.size[0], p.size[0], p.size[-1])
        aligned = (kind == BOX) & np.all(np.array([p.rpy for p in prims]).reshape(-1, 3) == 0, 1)
        lo, hi = merge_boxes(centre[aligned] - size[aligned], centre[aligned] + size[aligned])
        keep = ~aligned
        n = len(lo)
        kind = np.concatenate([np.full(n, BOX), kind[keep]])
        centre = np.concatenate([(lo + hi) / 2.0, centre[keep]])
        rot = np.concatenate([np.broadcast_to(np.eye(3), (n, 3, 3)), rot[keep]])
        size = np.concatenate([(hi - lo) / 2.0, size[keep]])
        ext = np.einsum("pij,pj->pi", np.abs(rot), size)  # bounding half extents
        return cls(kind, centre, rot, size, centre - ext, centre + ext)


def merge_boxes(lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Merge axis-aligned boxes (M, 3) whose union is a box: equal on two axes, touching or
    overlapping on the third. Repeated over the axes until nothing merges; exact."""
    lo, hi = np.round(lo, MERGE_DECIMALS), np.round(hi, MERGE_DECIMALS)
    boxes = [tuple(b) for b in np.concatenate([lo, hi], axis=1)]
    merged = True
    while merged:
        merged = False
        for axis in range(3):
            others = [a for a in range(3) if a != axis]
            groups: dict[tuple, list[tuple]] = {}
            for b in boxes:
                key = tuple(b[a] for a in others) + tuple(b[3 + a] for a in others)
                groups.setdefault(key, []).append(b)
            out = []
            for group in groups.values():
                group.sort(key=lambda b: b[axis])
                run = list(group[0])
                for b in group[1:]:
                    if b[axis] <= run[3 + axis]:  # touches or overlaps: extend the run
                        run[3 + axis] = max(run[3 + axis], b[3 + axis])
                        merged = True
                    else:
                        out.append(tuple(run))
                        run = list(b)
                out.append(tuple(run))
            boxes = out
    arr = np.array(boxes, dtype=float).reshape(-1, 6)
    return arr[:, :3], arr[:, 3:]


@dataclass(frozen=True)
class Camera:
    """The pixel rays of an (H, W) image: ray of pixel k = f + a[k] l + b[k] u."""

    image_size: tuple[int, int]
    fov_deg: float
    a: np.ndarray  # (H W,) left component per pixel
    b: np.ndarray  # (H W,) up component per pixel
    fx: float
    fy: float
    cx: float
    cy: float
    tan_h: float  # tangent of half the horizontal FoV
    tan_v: float  # tangent of half the vertical FoV
    a32: np.ndarray  # a and b as float32, for the ray tests
    b32: np.ndarray

    @classmethod
    def make(cls, image_size: tuple[int, int], fov_deg: float = paper.FOV_DEG) -> Camera:
        fx, fy, cx, cy = camera_intrinsics(image_size, fov_deg)
        h, w = image_size
        rows, cols = np.mgrid[0:h, 0:w]
        a = (-(cols + 0.5 - cx) / fx).ravel()
        b = (-(rows + 0.5 - cy) / fy).ravel()
        tan_h = math.tan(math.radians(fov_deg) / 2.0)
        tan_v = math.tan(math.radians(vertical_fov_deg(image_size, fov_deg)) / 2.0)
        a32, b32 = a.astype(np.float32), b.astype(np.float32)
        return cls((h, w), float(fov_deg), a, b, fx, fy, cx, cy, tan_h, tan_v, a32, b32)


def camera_axes(rotations_: np.ndarray, body_fixed: bool = True) -> tuple[np.ndarray, ...]:
    """Forward, left, up (N, 3) of cameras on MAVs with attitudes R (N, 3, 3), as
    `mavca.camera.camera_frame` (left = up x forward)."""
    r = np.asarray(rotations_, dtype=float).reshape(-1, 3, 3)
    if body_fixed:
        forward, up = r[:, :, 0], r[:, :, 2]
    else:
        yaw = np.arctan2(r[:, 1, 0], r[:, 0, 0])
        forward = np.stack([np.cos(yaw), np.sin(yaw), np.zeros_like(yaw)], axis=1)
        up = np.broadcast_to([0.0, 0.0, 1.0], forward.shape)
    forward = forward / np.linalg.norm(forward, axis=1, keepdims=True)
    up = up / np.linalg.norm(up, axis=1, keepdims=True)
    return forward, np.cross(up, forward), up


def cast_cells(
    scene: Scene,
    camera: Camera,
    eyes: np.ndarray,
    rotations_: np.ndarray,
    grid: tuple[int, int],
    depth_max: float,
    near: float = paper.CAMERA_NEAR,
    body_fixed: bool = True,
) -> np.ndarray:
    """Per cell of a (rows, cols) grid over the image, the minimum z-depth [m] over the cell's
    pixel rays, for N cameras at eyes (N, 3) on MAVs with attitudes (N, 3, 3): the nearest
    surface at or beyond `near`, `depth_max` where none is nearer. (N, rows, cols) float32;
    grid = the image size gives the depth image itself."""
    eyes = np.asarray(eyes, dtype=float).reshape(-1, 3)
    n, (h, w), (rows, cols) = len(eyes), camera.image_size, grid
    ch, cw = h // rows, w // cols
    out = np.full(n * rows * cols, depth_max, np.float32)
    f, l, u = camera_axes(rotations_, body_fixed)
    env, prim = _visible(scene, camera, eyes, f, l, u, near, depth_max)
    if len(env) == 0:
        return out.reshape(n, rows, cols)
    order = np.argsort(scene.kind[prim], kind="stable")  # tests of a kind lie together
    env, prim = env[order], prim[order]
    u0, u1, v0, v1 = _pixel_rects(
        scene.lo[prim], scene.hi[prim], camera, eyes[env], f[env], l[env], u[env], near, depth_max
    )
    c0, c1, r0, r1 = u0 // cw, u1 // cw, v0 // ch, v1 // ch  # the rectangles in cells
    ncols = np.where(u1 >= u0, c1 - c0 + 1, 0)
    counts = ncols * np.where(v1 >= v0, r1 - r0 + 1, 0)
    # Per pair, in its primitive's own frame: the eye o and the camera axes F, L, U, so that
    # the ray of pixel k there is F + a[k] L + b[k] U. One row per component, float32.
    # (Primitives lie in their boxes, so a ray that misses the box misses the primitive.)
    rot_t = scene.rotation[prim].transpose(0, 2, 1)
    per_pair = [np.einsum("mij,mj->im", rot_t, eyes[env] - scene.centre[prim])]
    per_pair += [np.einsum("mij,mj->im", rot_t, v[env]) for v in (f, l, u)]
    per_pair.append(scene.size[prim].T)
    per_pair = np.concatenate(per_pair)  # (15, M): o, F, L, U, size
    boxes = scene.kind[prim] == BOX  # their slab test takes -size - o and size - o instead
    o, size = per_pair[0:3, boxes], per_pair[12:15, boxes]
    per_pair[0:3, boxes], per_pair[12:15, boxes] = -size - o, size - o
    per_pair = per_pair.astype(np.float32)
    cell_a = camera.a32.reshape(rows, ch, cols, cw).transpose(0, 2, 1, 3).reshape(rows * cols, -1)
    cell_b = camera.b32.reshape(rows, ch, cols, cw).transpose(0, 2, 1, 3).reshape(rows * cols, -1)
    kinds, base = scene.kind[prim], env * (rows * cols) + r0 * cols + c0
    ends = np.cumsum(counts)
    per_chunk = max(1, CHUNK_TESTS // (ch * cw))
    start = 0
    while start < len(env):  # chunks of about CHUNK_TESTS tests stay in the CPU cache
        stop = max(int(np.searchsorted(ends, ends[start] - counts[start] + per_chunk)), start + 1)
        s = slice(start, stop)
        _cast_pairs(out, cell_a, cell_b, cols, per_pair[:, s], kinds[s], base[s], ncols[s],
                    counts[s], near, depth_max)  # fmt: skip
        start = stop
    return out.reshape(n, rows, cols)


def cast_depth(
    scene: Scene,
    camera: Camera,
    eyes: np.ndarray,
    rotations_: np.ndarray,
    depth_max: float,
    near: float = paper.CAMERA_NEAR,
    body_fixed: bool = True,
) -> np.ndarray:
    """z-depth images (N, H, W) [m], `depth_max` where nothing is nearer: `cast_cells` with
    one cell per pixel."""
    return cast_cells(scene, camera, eyes, rotations_, camera.image_size, depth_max, near,
                      body_fixed)  # fmt: skip


def _cast_pairs(
    out: np.ndarray,
    cell_a: np.ndarray,
    cell_b: np.ndarray,
    cols: int,
    per_pair: np.ndarray,
    kinds: np.ndarray,
    base: np.ndarray,
    width: np.ndarray,
    counts: np.ndarray,
    near: float,
    far: float,
) -> None:
    """Test every pixel ray of each pair's rectangle of cells (first cell `base` in `out`,
    `width` cells wide, `counts` cells) against its primitive; keep each cell's nearest hit."""
    total = int(counts.sum())
    if total == 0:
        return
    pair = np.repeat(np.arange(len(kinds)), counts)
    row, col = np.divmod(
        np.arange(total) - np.repeat(np.cumsum(counts) - counts, counts), width[pair]
    )
    slot = base[pair] + row * cols + col  # index into out
    cell = slot % len(cell_a)
    a, b = cell_a[cell], cell_b[cell]  # (B, rays per cell)
    values = per_pair[:, pair, None]  # (15, B, 1)
    o = values[0:3]
    d = values[3:6] + a * values[6:9] + b * values[9:12]  # (3, B, rays per cell)
    size = values[12:15]
    t = np.empty(a.shape, np.float32)
    kinds = kinds[pair]
    for code, hit in ((BOX, _box_hits), (CYLINDER, _cylinder_hits), (SPHERE, _sphere_hits)):
        lo, hi = np.searchsorted(kinds, code, "left"), np.searchsorted(kinds, code, "right")
        if hi > lo:
            t[lo:hi] = hit(o[:, lo:hi], d[:, lo:hi], size[:, lo:hi], near)
    t = t.min(axis=1)
    hit = t < far
    np.minimum.at(out, slot[hit], t[hit])


def _visible(
    scene: Scene,
    camera: Camera,
    eyes: np.ndarray,
    f: np.ndarray,
    l: np.ndarray,
    u: np.ndarray,
    near: float,
    far: float,
) -> tuple[np.ndarray, np.ndarray]:
    """(camera, primitive) pairs whose bounding box may reach into the frustum [near, far]
    (`mavca.render.boxes_in_frustum`'s conservative test, one camera per row)."""
    normals = np.stack(
        [
            f * camera.tan_h - l,
            f * camera.tan_h + l,
            f * camera.tan_v - u,
            f * camera.tan_v + u,
            f,
            -f,
        ],
        axis=1,
    )  # (N, 6, 3), inside: n.(x - eye) + offset >= 0
    offsets = -np.einsum("nkj,nj->nk", normals, eyes)
    offsets[:, 4] -= near
    offsets[:, 5] += far
    centre, half = (scene.lo + scene.hi) / 2.0, (scene.hi - scene.lo) / 2.0
    flat = normals.reshape(-1, 3)
    reach = centre @ flat.T + half @ np.abs(flat).T + offsets.reshape(-1)  # (P, N * 6)
    inside = np.all(reach.reshape(len(centre), len(eyes), 6) >= 0.0, axis=2)
    prim, env = np.nonzero(inside)
    return env, prim


def _pixel_rects(
    lo: np.ndarray,
    hi: np.ndarray,
    camera: Camera,
    eyes: np.ndarray,
    f: np.ndarray,
    l: np.ndarray,
    u: np.ndarray,
    near: float,
    far: float,
) -> tuple[np.ndarray, ...]:
    """Inclusive pixel ranges (u0, u1, v0, v1) (M,) of the rays that may meet each bounding box
    (M, 3) between near and far: the projection of the box cut by those two planes, whose
    vertices are the box corners between them and the crossings of its edges with them."""
    rel, ext = lo - eyes, hi - lo
    bits = _CORNERS.T.astype(float)  # (3, 8)
    x, y, z = (
        np.einsum("mj,mj->m", rel, axis)[:, None] + (ext * axis) @ bits for axis in (f, l, u)
    )
    cols, rows = _project(camera, x, y, z, (x >= near) & (x <= far))
    cut = np.flatnonzero(((x < near) | (x > far)).any(axis=1))  # boxes a plane cuts
    if len(cut):
        x, y, z = x[cut], y[cut], z[cut]
        xa, xb = x[:, _EDGES[:, 0]], x[:, _EDGES[:, 1]]
        ya, yb = y[:, _EDGES[:, 0]], y[:, _EDGES[:, 1]]
        za, zb = z[:, _EDGES[:, 0]], z[:, _EDGES[:, 1]]
        for plane in (near, far):
            with np.errstate(invalid="ignore", divide="ignore"):  # only crossings are kept
                s = (plane - xa) / (xb - xa)
                c, r = _project(camera, np.full_like(xa, plane), ya + s * (yb - ya),
                                za + s * (zb - za), (xa - plane) * (xb - plane) < 0.0)  # fmt: skip
            for mine, theirs in ((cols, c), (rows, r)):
                mine[0][cut] = np.minimum(mine[0][cut], theirs[0])
                mine[1][cut] = np.maximum(mine[1][cut], theirs[1])
    h, w = camera.image_size
    out = []
    for (first, last), size in ((cols, w), (rows, h)):
        first, last = first - RECT_MARGIN, last + RECT_MARGIN
        out.append(np.maximum(np.ceil(np.clip(first, -1.0, size)), 0).astype(np.int64))
        out.append(np.minimum(np.floor(np.clip(last, -1.0, size)), size - 1).astype(np.int64))
    return tuple(out)


def _project(
    camera: Camera, x: np.ndarray, y: np.ndarray, z: np.ndarray, ok: np.ndarray
) -> tuple[tuple[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]:
    """Per row, (min, max) of the pixel column and of the pixel row (measured from pixel
    centres) of the camera-frame points (x forward, y left, z up) where ok; +-inf if none."""
    with np.errstate(invalid="ignore", divide="ignore"):
        cols = camera.cx - camera.fx * y / x - 0.5
        rows = camera.cy - camera.fy * z / x - 0.5
    return tuple(
        (np.where(ok, c, np.inf).min(axis=1), np.where(ok, c, -np.inf).max(axis=1))
        for c in (cols, rows)
    )


def _box_hits(lower: np.ndarray, d: np.ndarray, upper: np.ndarray, near: float) -> np.ndarray:
    """Entry parameter of rays o + t d into boxes [-half, half] (slab test), given per box
    lower = -half - o and upper = half - o; inf if missed or entered before near. A zero ray
    component gives +-inf, or NaN on a face plane, which fmin/fmax pass over."""
    t_in, t_out = None, None
    with np.errstate(divide="ignore", invalid="ignore"):
        for lo, dc, hi in zip(lower, d, upper, strict=True):
            inv = 1.0 / dc
            t1, t2 = lo * inv, hi * inv
            enter, leave = np.fmin(t1, t2), np.fmax(t1, t2)
            t_in = enter if t_in is None else np.fmax(t_in, enter)
            t_out = leave if t_out is None else np.fmin(t_out, leave)
    return np.where((t_in <= t_out) & (t_in >= near), t_in, np.inf)


def _cylinder_hits(o: list, d: list, size: list, near: float) -> np.ndarray:
    """Entry parameter of rays into cylinders along local z (radius size[0], half height
    size[2]): the side or the cap facing the ray; inf if missed or entered before near."""
    (ox, oy, oz), (dx, dy, dz), (r, _, hh) = o, d, size
    qa = dx * dx + dy * dy
    qb = ox * dx + oy * dy
    qc = ox * ox + oy * oy - r * r
    disc = qb * qb - qa * qc
    with np.errstate(invalid="ignore", divide="ignore"):
        t_side = (-qb - np.sqrt(disc)) / qa
        side_ok = (disc >= 0.0) & (qa > 0.0) & (np.abs(oz + t_side * dz) <= hh)
        t_side = np.where(side_ok & (t_side >= near), t_side, np.inf)
        dz = np.where(dz == 0.0, TINY_DIRECTION, dz)
        t_cap = (-np.copysign(hh, dz) - oz) / dz
    px, py = ox + t_cap * dx, oy + t_cap * dy
    cap_ok = (px * px + py * py <= r * r) & (t_cap >= near)
    return np.minimum(t_side, np.where(cap_ok, t_cap, np.inf))


def _sphere_hits(o: list, d: list, size: list, near: float) -> np.ndarray:
    """Entry parameter of rays into spheres of radius size[0]; inf if missed or entered before
    near."""
    (ox, oy, oz), (dx, dy, dz), r = o, d, size[0]
    qa = dx * dx + dy * dy + dz * dz
    qb = ox * dx + oy * dy + oz * dz
    qc = ox * ox + oy * oy + oz * oz - r * r
    disc = qb * qb - qa * qc
    with np.errstate(invalid="ignore"):
        t = (-qb - np.sqrt(disc)) / qa
    return np.where((disc >= 0.0) & (t >= near), t, np.inf)


def proximity_grid(depth: np.ndarray, grid: tuple[int, int], depth_max: float) -> np.ndarray:
    """`mavca.pretrain.depth_targets` of depth images (N, H, W): per cell, 1 - min(d, depth_max)
    / depth_max, float32."""
    n, h, w = depth.shape
    rows, cols = grid
    d = depth[:, : h - h % rows, : w - w % cols]
    cells = d.reshape(n, rows, d.shape[1] // rows, cols, d.shape[2] // cols).min(axis=(2, 4))
    return (1.0 - np.minimum(cells, depth_max) / depth_max).astype(np.float32)
