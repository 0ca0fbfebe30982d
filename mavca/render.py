"""World -> pybullet scene; camera pose -> RGB frame (+ ground-truth depth), on the CPU.

Each `Renderer` owns one pybullet DIRECT client and draws with TinyRenderer (no GPU, no
shadows). The scene is built from `World.primitives` only: every primitive becomes a small
textured triangle mesh, merged into one mesh per material and `CHUNK_M` cell, each mesh one
link of a multibody (up to `MAX_BODY_SHAPES` a body); meshes outside the view frustum are
hidden before each frame (TinyRenderer itself transforms every triangle).

Why in-memory meshes, and how they are handed to pybullet (3.2.7):
- GEOM_BOX maps a texture once onto each face whatever its size, so a 200 m wall and a 0.4 m
  chair leg would show the same pattern; our meshes carry UVs in metres (`TEXTURE_TILE_M`).
- `createVisualShape(vertices=..., indices=..., normals=..., uvs=...)` keeps two references to
  every list it reads (the four lists and each row of them) and never drops them: fresh lists
  would leak ~0.6 kB per vertex, 24 MB per 1600-box world (measured). `_MeshLists` hands it
  the same list objects every time, refilled in place, so the leak is only a count on objects
  that live anyway; one set serves every renderer of the process, so that making and closing
  envs (the warm start makes one per episode) does not leak a set each time.
- Values are rounded as the OBJ files of earlier versions stored them (vertices and UVs to
  1e-5, normals to 1e-4), so that frames stay bit-identical to theirs.
- `removeBody` does not free a body's visual shape (~0.1 kB per vertex stays in the server) and
  only `resetSimulation` does, which also drops textures. So each world's bodies are removed,
  textures are loaded once and reused, and the client is reset (textures reloaded) only when
  the shapes left behind exceed `MAX_RETIRED_VERTICES`, once every ~25 training corridors.

Camera conventions: the camera sits at the MAV centre and looks along body x with
body z up, so it tilts with roll and pitch; `body_fixed=False` keeps only the yaw (a level
gimbal). `fov_deg` is the horizontal field of view; pixels are square. Depth is metres along
the optical axis (z-depth), `far` where a ray hits nothing.
"""

from __future__ import annotations

import atexit
import functools
import math
import weakref
from collections.abc import Mapping
from typing import NamedTuple

import numpy as np

from mavca import paper
from mavca.camera import (  # noqa: F401  (re-exported: the renderer's camera conventions)
    backproject,
    camera_frame,
    camera_intrinsics,
    check_image_size,
    frustum_planes,
    vertical_fov_deg,
)
from mavca.quiet import quiet_c_output
from mavca.worlds.primitives import Primitive, World, rotations

with quiet_c_output():  # pybullet prints its build time, from C, on import
    import pybullet
    from pybullet_utils import bullet_client

TEXTURE_TILE_M = 5.0  # one texture repeat covers 5 m: materials are drawn for a ~5 m panel
# Facets around cylinders and spheres: about FACET_M wide at 256 px image width, wider for
# smaller images (their pixels are coarser, and render cost grows with triangles), within bounds.
FACET_M = 0.25  # [m]
MIN_FACETS, MAX_FACETS = 6, 24
CHUNK_M = 10.0  # primitives are merged into meshes per material and 10 m x 10 m cell (culling)
MAX_RETIRED_VERTICES = 500_000  # reset the client when removed worlds hold this many (~50 MB)
MAX_BODY_SHAPES = 128  # pybullet's limit of visual shapes per multibody (it drops the rest)
MAX_MESH_VERTICES, MAX_MESH_INDICES = 131_072, 524_288  # pybullet's limits per visual shape
# Lambert light from behind, above and left of a MAV flying +x (unit vector towards the light):
# tops, faces towards the camera, left- and right-facing sides get distinct shades.
LIGHT_DIRECTION = tuple(np.array([-0.45, 0.25, 1.0]) / np.linalg.norm([-0.45, 0.25, 1.0]))
LIGHT_AMBIENT, LIGHT_DIFFUSE, LIGHT_SPECULAR = 0.45, 0.55, 0.02
LIGHT_RGB = (1.0, 1.0, 1.0)
SKY_RGB = (160, 200, 240)  # outdoor background (open sky)
INDOOR_BACKGROUND_RGB = (50, 50, 55)  # indoor background: what lies beyond the far plane
VIEW_NEAR, VIEW_FAR = 0.1, 1000.0  # clipping planes of third-person views [m]
FALLBACK_RGB = (0.6, 0.6, 0.6)  # flat colour when the materials module is unavailable


class Lighting(NamedTuple):
    """TinyRenderer's light: a unit vector towards it, its colour and the Lambert/Phong weights.
    The default is the one every frame of the env is drawn with; `mavca.randomization` draws
    others for the encoder's training frames."""

    direction: tuple[float, float, float] = LIGHT_DIRECTION
    color: tuple[float, float, float] = LIGHT_RGB
    ambient: float = LIGHT_AMBIENT
    diffuse: float = LIGHT_DIFFUSE
    specular: float = LIGHT_SPECULAR


DEFAULT_LIGHTING = Lighting()


def projection_matrix(
    image_size: tuple[int, int], fov_deg: float, near: float, far: float
) -> list[float]:
    """OpenGL projection (column-major, pybullet's layout) for an (H, W) image, horizontal FoV.

    TinyRenderer samples pixel (row v, column u) at (u, v + 1) instead of the pixel centre
    (u + 0.5, v + 0.5); shifting the image by half a pixel left and down makes every pixel see
    along the ray of its centre, the convention of `camera_intrinsics` and `backproject`.
    """
    h, w = image_size
    m = list(
        pybullet.computeProjectionMatrixFOV(vertical_fov_deg(image_size, fov_deg), w / h, near, far)
    )
    m[8] += 1.0 / w  # x_ndc -= 1 / W  (entry row 0, column 2)
    m[9] += 1.0 / h  # y_ndc -= 1 / H  (entry row 1, column 2)
    return m


def linearise_depth(buffer: np.ndarray, near: float, far: float) -> np.ndarray:
    """OpenGL depth buffer values in [0, 1] -> z-depth in metres (1 -> far)."""
    b = np.asarray(buffer, dtype=np.float64)
    return (far * near / (far - (far - near) * b)).astype(np.float32)


# --- Meshes: one primitive -> vertices, normals, UVs (texture repeats), triangles -------------


def _repeats(length: float | np.ndarray, tile: float) -> np.ndarray:
    """Texture repeats over a face edge: true scale below one tile, else a whole number so that
    the periodic texture joins seamlessly across neighbouring panels."""
    n = np.asarray(length, dtype=float) / tile
    return np.where(n < 1.0, n, np.round(n))


def facet_width(image_width: int) -> float:
    """Target facet width [m] for a camera image this wide: FACET_M at 256 px, at most 2x."""
    return FACET_M * min(2.0, max(1.0, 256.0 / image_width))


def _facets(radius: float, facet_m: float) -> int:
    """Facets around a circle of this radius: about facet_m wide, within the bounds."""
    return int(np.clip(math.ceil(2.0 * math.pi * radius / facet_m), MIN_FACETS, MAX_FACETS))


def _unit_box() -> tuple[np.ndarray, ...]:
    """Template of a box mesh: 4 vertices per face as corner signs (24, 3), normals (24, 3),
    the axes that u and v run along (24, 2), u and v as 0/1 fractions (24, 2), triangles (12, 3)
    wound counter-clockwise seen from outside."""
    signs, normals, axes, fracs, tris = [], [], [], [], []
    for axis in range(3):
        b, c = (axis + 1) % 3, (axis + 2) % 3  # tangents; for the z faces (x, y)
        for sign in (-1.0, 1.0):
            base = len(signs)
            for sb, sc in ((-1, -1), (1, -1), (1, 1), (-1, 1)):
                q = np.zeros(3)
                q[axis], q[b], q[c] = sign, sb, sc
                signs.append(q)
                normals.append(np.eye(3)[axis] * sign)
                axes.append((b, c))
                fracs.append(((sb + 1) / 2, (sc + 1) / 2))
            quad = [(base, base + 1, base + 2), (base, base + 2, base + 3)]
            tris += quad if sign > 0 else [t[::-1] for t in quad]  # e_b x e_c = +e_axis
    return np.array(signs), np.array(normals), np.array(axes), np.array(fracs), np.array(tris)


_BOX = _unit_box()


def _boxes_mesh(
    half: np.ndarray, rot: np.ndarray, centre: np.ndarray, tile: float | np.ndarray
) -> tuple[np.ndarray, ...]:
    """Inertial meshes of B boxes at once: half extents (B, 3), rotations (B, 3, 3), centres,
    texture tile (a float, or (B, 1) for one per box)."""
    signs, normals, axes, fracs, tris = _BOX
    b = len(half)
    verts = np.einsum("bij,bvj->bvi", rot, signs[None] * half[:, None, :]) + centre[:, None, :]
    norms = np.einsum("bij,vj->bvi", rot, normals)
    uvs = fracs[None] * _repeats(2.0 * half, tile)[:, axes]  # (B, 24, 2)
    faces = tris[None] + 24 * np.arange(b)[:, None, None]
    return verts.reshape(-1, 3), norms.reshape(-1, 3), uvs.reshape(-1, 2), faces.reshape(-1, 3)


def _cylinder_mesh(
    radius: float, half_height: float, tile: float, facet_m: float
) -> tuple[np.ndarray, ...]:
    n = _facets(radius, facet_m)
    theta = np.linspace(0.0, 2.0 * np.pi, n + 1)
    ring = np.stack([np.cos(theta), np.sin(theta), np.zeros(n + 1)], axis=1)
    ru, rv = _repeats(2 * np.pi * radius, tile), _repeats(2 * half_height, tile)
    k = np.arange(n)
    # side: bottom ring 0..n, top ring n+1..2n+1
    side_v = np.concatenate(
        [ring * radius - [0, 0, half_height], ring * radius + [0, 0, half_height]]
    )
    side_n = np.concatenate([ring, ring])
    u = theta / (2 * np.pi) * ru
    side_uv = np.concatenate(
        [np.stack([u, np.zeros(n + 1)], 1), np.stack([u, np.full(n + 1, rv)], 1)]
    )
    top = k + n + 1
    side_t = np.concatenate([np.stack([k, k + 1, top + 1], 1), np.stack([k, top + 1, top], 1)])
    parts = [(side_v, side_n, side_uv, side_t)]
    rd = _repeats(2 * radius, tile)
    for sign in (-1.0, 1.0):  # caps: a fan around the centre
        cap_v = np.concatenate([[[0.0, 0.0, sign * half_height]], ring[:n] * radius])
        cap_v[1:, 2] = sign * half_height
        cap_n = np.tile([0.0, 0.0, sign], (n + 1, 1))
        cap_uv = (cap_v[:, :2] / radius + 1.0) / 2.0 * rd
        cap_t = np.stack([np.zeros(n, int), 1 + k, 1 + (k + 1) % n], 1)
        parts.append((cap_v, cap_n, cap_uv, cap_t))
    return _concat(parts)


def _sphere_mesh(radius: float, tile: float, facet_m: float) -> tuple[np.ndarray, ...]:
    n = _facets(radius, facet_m)
    m = n // 2
    phi = np.linspace(0.0, np.pi, m + 1)[:, None]  # polar angle from +z
    theta = np.linspace(0.0, 2.0 * np.pi, n + 1)[None, :]
    unit = np.stack(np.broadcast_arrays(np.sin(phi) * np.cos(theta), np.sin(phi) * np.sin(theta),
                                        np.cos(phi)), axis=-1).reshape(-1, 3)  # fmt: skip
    uv = np.stack(np.broadcast_arrays(theta / (2 * np.pi) * _repeats(2 * np.pi * radius, tile),
                                      (1 - phi / np.pi) * _repeats(np.pi * radius, tile)),
                  axis=-1).reshape(-1, 2)  # fmt: skip
    i, j = np.mgrid[0:m, 0:n]
    a, b = (i * (n + 1) + j).ravel(), ((i + 1) * (n + 1) + j).ravel()
    tris = np.concatenate([np.stack([a, b, b + 1], 1), np.stack([a, b + 1, a + 1], 1)])
    return unit * radius, unit, uv, tris


def _concat(parts: list[tuple[np.ndarray, ...]]) -> tuple[np.ndarray, ...]:
    offsets = np.cumsum([0] + [len(p[0]) for p in parts[:-1]])
    return (
        np.concatenate([p[0] for p in parts]),
        np.concatenate([p[1] for p in parts]),
        np.concatenate([p[2] for p in parts]),
        np.concatenate([p[3] + o for p, o in zip(parts, offsets, strict=True)]),
    )


def primitive_mesh(
    prim: Primitive, tile: float = TEXTURE_TILE_M, facet_m: float = FACET_M
) -> tuple[np.ndarray, ...]:
    """Inertial-frame mesh of a primitive: vertices (V,3), normals (V,3), uvs (V,2), tris (T,3).

    Triangles are wound counter-clockwise seen from outside (TinyRenderer culls back faces);
    UVs count texture repeats, always >= 0 (TinyRenderer wraps them with the fractional part).
    """
    if prim.kind == "box":
        return chunk_mesh([prim], tile, facet_m)
    if prim.kind == "cylinder":
        v, n, uv, t = _cylinder_mesh(prim.size[0], prim.size[1], tile, facet_m)
    else:
        v, n, uv, t = _sphere_mesh(prim.size[0], tile, facet_m)
    r = prim.rotation()
    v, n = v @ r.T + np.asarray(prim.position, dtype=float), n @ r.T
    return v, n, uv, _orient_outward(v, n, t)


def chunk_mesh(
    prims: list[Primitive], tile: float = TEXTURE_TILE_M, facet_m: float = FACET_M
) -> tuple[np.ndarray, ...]:
    """One mesh for many primitives (boxes vectorised, the round shapes one by one)."""
    boxes = [q for q in prims if q.kind == "box"]
    parts = [primitive_mesh(q, tile, facet_m) for q in prims if q.kind != "box"]
    if boxes:
        half = np.array([q.size for q in boxes], dtype=float)
        rot = np.array([q.rotation() for q in boxes])
        centre = np.array([q.position for q in boxes], dtype=float)
        parts.append(_boxes_mesh(half, rot, centre, tile))
    return _concat(parts)


@functools.lru_cache(maxsize=4096)
def _sphere_local(radius: float, tile: float, facet_m: float) -> tuple[np.ndarray, ...]:
    """A sphere mesh in its own frame, outward-wound (cached: sizes repeat across worlds)."""
    v, n, uv, t = _sphere_mesh(radius, tile, facet_m)
    return v, n, uv, _orient_outward(v, n, t)


def _cylinders_local(
    radius: np.ndarray, half_height: np.ndarray, tile: np.ndarray, n: int
) -> tuple[np.ndarray, ...]:
    """B cylinders of n facets in their own frames, as `_cylinder_mesh` builds them, at once:
    vertices (B, V, 3), normals (V, 3), uvs (B, V, 2) and the triangles they share (T, 3),
    outward-wound (or None if the winding differs between them)."""
    theta = np.linspace(0.0, 2.0 * np.pi, n + 1)
    ring = np.stack([np.cos(theta), np.sin(theta), np.zeros(n + 1)], axis=1)
    r, h = radius[:, None, None], half_height[:, None, None]
    ru, rv = _repeats(2 * np.pi * radius, tile), _repeats(2 * half_height, tile)
    rd = _repeats(2 * radius, tile)
    b, k = len(radius), np.arange(n)
    up = np.array([0.0, 0.0, 1.0])
    side_v = np.concatenate([ring * r - up * h, ring * r + up * h], axis=1)
    u = theta / (2 * np.pi) * ru[:, None]
    side_uv = np.concatenate(
        [
            np.stack([u, np.zeros((b, n + 1))], -1),
            np.stack([u, np.repeat(rv[:, None], n + 1, 1)], -1),
        ],
        axis=1,
    )
    top = k + n + 1
    tris = [np.concatenate([np.stack([k, k + 1, top + 1], 1), np.stack([k, top + 1, top], 1)])]
    verts, normals, uvs = [side_v], [np.concatenate([ring, ring])], [side_uv]
    offset = 2 * n + 2
    for sign in (-1.0, 1.0):  # caps: a fan around the centre
        cap_v = np.concatenate([np.zeros((b, 1, 3)), ring[None, :n] * r], axis=1)
        cap_v[:, :, 2] = sign * h[:, :, 0]
        verts.append(cap_v)
        normals.append(np.tile([0.0, 0.0, sign], (n + 1, 1)))
        uvs.append((cap_v[:, :, :2] / r + 1.0) / 2.0 * rd[:, None, None])
        tris.append(np.stack([np.zeros(n, int), 1 + k, 1 + (k + 1) % n], 1) + offset)
        offset += n + 1
    v, nrm, uv = np.concatenate(verts, 1), np.concatenate(normals), np.concatenate(uvs, 1)
    return v, nrm, uv, _orient_outward_shared(v, nrm, np.concatenate(tris))


def _orient_outward_shared(v: np.ndarray, n: np.ndarray, tris: np.ndarray) -> np.ndarray | None:
    """`_orient_outward` of B meshes (B, V, 3) that share normals and triangles: their common
    result, or None when it differs between them."""
    a, b, c = v[:, tris[:, 0]], v[:, tris[:, 1]], v[:, tris[:, 2]]
    face = np.cross(b - a, c - a)
    area2 = np.linalg.norm(face, axis=2)
    keep = area2 > 1e-12 * np.maximum(1.0, area2.max(axis=1, initial=0.0))[:, None]
    agree = np.einsum("btj,tj->bt", face, n[tris].sum(axis=1)) >= 0.0
    if (keep != keep[0]).any() or (agree != agree[0]).any():
        return None
    out = tris.copy()
    out[~agree[0]] = out[~agree[0]][:, [0, 2, 1]]
    return out[keep[0]]


class Chunk(NamedTuple):
    """One mesh of the scene: a material, its vertices [start, stop) in the WorldMesh arrays,
    its triangles (indices from start) and the AABB of its primitives."""

    material: str
    start: int
    stop: int
    tris: np.ndarray
    lo: np.ndarray
    hi: np.ndarray


class WorldMesh(NamedTuple):
    """Every chunk mesh of a world, vertices of all chunks in chunk order."""

    verts: np.ndarray
    normals: np.ndarray
    uvs: np.ndarray
    chunks: list[Chunk]

    def chunk_mesh(self, i: int) -> tuple[np.ndarray, ...]:
        c = self.chunks[i]
        sl = slice(c.start, c.stop)
        return self.verts[sl], self.normals[sl], self.uvs[sl], c.tris


def world_mesh(prims: tuple[Primitive, ...], facet_m: float, chunk_m: float = CHUNK_M) -> WorldMesh:
    """The meshes of a world, one per (material, chunk_m cell), in sorted (material, cell)
    order, each the same mesh as `chunk_mesh` of the cell's primitives (round shapes first,
    then boxes), built for all primitives at once."""
    if not prims:
        return WorldMesh(np.empty((0, 3)), np.empty((0, 3)), np.empty((0, 2)), [])
    kinds = [q.kind for q in prims]
    pos = np.array([q.position for q in prims], dtype=float)
    rot = rotations(np.array([q.rpy for q in prims], dtype=float))
    tiles = {m: _texture_tile(m) for m in {q.material for q in prims}}
    tile = np.array([tiles[q.material] for q in prims])
    half = np.array([(q.size * 3)[:3] if q.kind == "sphere" else
                     (q.size[0], q.size[0], q.size[1]) if q.kind == "cylinder" else q.size
                     for q in prims], dtype=float)  # fmt: skip
    ext = np.einsum("nij,nj->ni", np.abs(rot), half)
    spheres = np.array([k == "sphere" for k in kinds])
    ext[spheres] = half[spheres]
    lo, hi = pos - ext, pos + ext

    meshes: dict[int, tuple[np.ndarray, ...]] = {}  # round primitive -> its inertial mesh
    for i in np.flatnonzero(spheres):
        v, n, uv, t = _sphere_local(prims[i].size[0], tile[i], facet_m)
        meshes[i] = (v @ rot[i].T + pos[i], n @ rot[i].T, uv, t)
    cylinders = np.flatnonzero([k == "cylinder" for k in kinds])
    facets = np.array([_facets(half[i, 0], facet_m) for i in cylinders], dtype=int)
    for n_facets in np.unique(facets):
        group = cylinders[facets == n_facets]
        v, n, uv, t = _cylinders_local(half[group, 0], half[group, 2], tile[group], n_facets)
        v = np.einsum("bij,bvj->bvi", rot[group], v) + pos[group][:, None]
        n = np.einsum("bij,vj->bvi", rot[group], n)
        for j, i in enumerate(group):
            if t is None:  # windings differ between the group's cylinders: one by one
                meshes[i] = primitive_mesh(prims[i], tile[i], facet_m)
            else:
                meshes[i] = (v[j], n[j], uv[j], t)

    boxes = np.flatnonzero([k == "box" for k in kinds])
    box_at = np.full(len(prims), -1)
    box_at[boxes] = np.arange(len(boxes))
    if len(boxes):
        bv, bn, buv, _ = _boxes_mesh(half[boxes], rot[boxes], pos[boxes], tile[boxes, None])
        bv, bn, buv = bv.reshape(-1, 24, 3), bn.reshape(-1, 24, 3), buv.reshape(-1, 24, 2)
    box_tris = _BOX[4]

    cells = np.floor(pos[:, :2] / chunk_m).astype(int)
    members: dict[tuple[str, int, int], list[int]] = {}
    for i, q in enumerate(prims):
        members.setdefault((q.material, int(cells[i, 0]), int(cells[i, 1])), []).append(i)
    parts_v, parts_n, parts_uv, chunks = [], [], [], []
    start = 0
    for (material, _, _), idx in sorted(members.items()):
        tris, size = [], 0
        for i in idx:
            if i in meshes:
                v, n, uv, t = meshes[i]
                parts_v.append(v)
                parts_n.append(n)
                parts_uv.append(uv)
                tris.append(t + size)
                size += len(v)
        in_chunk = box_at[[i for i in idx if box_at[i] >= 0]]
        if len(in_chunk):
            parts_v.append(bv[in_chunk].reshape(-1, 3))
            parts_n.append(bn[in_chunk].reshape(-1, 3))
            parts_uv.append(buv[in_chunk].reshape(-1, 2))
            faces = box_tris[None] + 24 * np.arange(len(in_chunk))[:, None, None] + size
            tris.append(faces.reshape(-1, 3))
            size += 24 * len(in_chunk)
        chunk_tris = np.concatenate(tris)
        chunks.append(
            Chunk(
                material, start, start + size, chunk_tris, lo[idx].min(axis=0), hi[idx].max(axis=0)
            )
        )
        start += size
    return WorldMesh(
        np.concatenate(parts_v), np.concatenate(parts_n), np.concatenate(parts_uv), chunks
    )


def _orient_outward(v: np.ndarray, n: np.ndarray, tris: np.ndarray) -> np.ndarray:
    """Drop degenerate triangles and flip those whose winding disagrees with their normals."""
    a, b, c = v[tris[:, 0]], v[tris[:, 1]], v[tris[:, 2]]
    face = np.cross(b - a, c - a)
    area2 = np.linalg.norm(face, axis=1)
    keep = area2 > 1e-12 * max(1.0, float(area2.max(initial=0.0)))
    agree = np.einsum("ij,ij->i", face, n[tris].sum(axis=1)) >= 0.0
    out = tris.copy()
    out[~agree] = out[~agree][:, [0, 2, 1]]
    return out[keep]


def obj_rounded(values: np.ndarray, decimals: int) -> np.ndarray:
    """values as printf's "%.{decimals}f" (the OBJ text of earlier versions) gives them back.

    np.round agrees with printf except within rounding error of a halfway case; those few are
    formatted as text."""
    values = np.asarray(values, dtype=float)
    out = np.round(values, decimals)
    scaled = values * 10.0**decimals
    tie = np.abs(scaled - np.floor(scaled) - 0.5) < 1e-6
    if tie.any():
        out[tie] = [float(f"{x:.{decimals}f}") for x in values[tie]]
    return out


class _MeshLists:
    """The lists handed to `createVisualShape`, one set per renderer, refilled for every world.

    pybullet 3.2.7 never releases its references to them (see the module docstring); reusing
    the same list objects (rows and outer lists) keeps that from leaking memory.
    """

    def __init__(self) -> None:
        self._rows: dict[str, list[list[float]]] = {"v": [], "n": [], "uv": []}
        self._outer: dict[str, list] = {"v": [], "n": [], "uv": [], "i": []}

    def load(self, mesh: WorldMesh) -> None:
        """Fill the rows with a world's vertices, normals and UVs (rounded as the OBJ was)."""
        for key, values, decimals in (
            ("v", mesh.verts, 5),
            ("n", mesh.normals, 4),
            ("uv", mesh.uvs, 5),
        ):
            rows = self._rows[key]
            while len(rows) < len(values):
                rows.append([0.0] * values.shape[1])
            columns = obj_rounded(values, decimals).T.tolist()  # element stores: ~2x faster
            if len(columns) == 3:
                for row, x, y, z in zip(rows, *columns, strict=False):
                    row[0], row[1], row[2] = x, y, z
            else:
                for row, x, y in zip(rows, *columns, strict=False):
                    row[0], row[1] = x, y

    def kwargs(self, chunk: Chunk) -> dict[str, list]:
        """createVisualShape's keyword arguments for one chunk of the loaded world."""
        if chunk.stop - chunk.start > MAX_MESH_VERTICES or chunk.tris.size > MAX_MESH_INDICES:
            raise ValueError(
                f"a mesh of {chunk.stop - chunk.start} vertices / {chunk.tris.size} indices "
                f"exceeds pybullet's {MAX_MESH_VERTICES} / {MAX_MESH_INDICES}; lower CHUNK_M"
            )
        out = {}
        for key, name in (("v", "vertices"), ("n", "normals"), ("uv", "uvs")):
            self._outer[key][:] = self._rows[key][chunk.start : chunk.stop]
            out[name] = self._outer[key]
        self._outer["i"][:] = chunk.tris.ravel().tolist()
        out["indices"] = self._outer["i"]
        return out


# Every renderer of the process hands pybullet these same lists: a set per renderer would leak
# its rows (~8 MB for a training corridor) each time an env is made and closed. Loading is
# sequential, and pybullet copies the values when `createVisualShape` is called.
_SHARED_LISTS = _MeshLists()


def _texture_tile(material: str) -> float:
    """Metres covered by one repeat of a material's texture."""
    if material == "grass_pitch":  # the whole pitch drawn once on its square ground
        from mavca.worlds.materials import PITCH_GROUND_SIZE

        return PITCH_GROUND_SIZE
    return TEXTURE_TILE_M


def _texture_file(material: str) -> str | None:
    """Cached PNG of a material, or None when the materials module is unavailable."""
    try:
        from mavca.worlds.materials import texture_path
    except ImportError:
        return None
    return texture_path(material)


# --- The renderer ---------------------------------------------------------------------------


def boxes_in_frustum(
    lo: np.ndarray, hi: np.ndarray, planes: tuple[np.ndarray, np.ndarray]
) -> np.ndarray:
    """Conservative test of AABBs (M, 3) against a frustum: False only if surely outside."""
    normals, offsets = planes
    centre, half = (lo + hi) / 2.0, (hi - lo) / 2.0
    reach = centre @ normals.T + half @ np.abs(normals).T + offsets  # max of n.x + d over a box
    return np.all(reach >= 0.0, axis=1)


class Renderer:
    """One pybullet DIRECT client holding one world; renders the MAV camera and figure views.

    Primitives are merged into one textured mesh per (material, CHUNK_M cell), each a link of a
    multibody. TinyRenderer transforms every triangle of every visible link, so before each
    frame the links whose bounding box lies outside the view frustum are hidden (alpha 0, which
    TinyRenderer skips); the image is the same, the cost falls with what the camera cannot see.

    >>> r = Renderer((36, 64)); r.load_world(world)
    >>> rgb, depth = r.render(position, rotation, depth=True)   # (36, 64, 3) uint8, (36, 64) m
    """

    def __init__(
        self,
        image_size: tuple[int, int] = paper.IMAGE_SIZE,
        fov_deg: float = paper.FOV_DEG,
        near: float = paper.CAMERA_NEAR,
        far: float = paper.CAMERA_FAR,
        body_fixed: bool = paper.CAMERA_BODY_FIXED,
    ) -> None:
        self.image_size = check_image_size(image_size)
        camera_intrinsics(self.image_size, fov_deg)  # validates fov_deg
        if not 0.0 < near < far:
            raise ValueError(f"need 0 < near < far, got near={near}, far={far}")
        self.fov_deg, self.near, self.far = float(fov_deg), float(near), float(far)
        self.body_fixed = bool(body_fixed)
        self.world: World | None = None
        with quiet_c_output():  # "argv[0]=", from C, on every connect
            self._p = bullet_client.BulletClient(connection_mode=pybullet.DIRECT)
        _OPEN.add(self)
        self._projection = projection_matrix(self.image_size, self.fov_deg, self.near, self.far)
        self._lists = _SHARED_LISTS  # one set per process: pybullet never frees them
        self._textures: dict[str, int | None] = {}  # material or PNG -> texture id in the client
        self._texture_files: dict[str, str] = {}  # material -> PNG, overrides of the loaded world
        self._retired_vertices = 0  # vertices of removed bodies, still held by the server
        self._vertices = 0  # vertices of the loaded world
        self._clear_scene()

    def _clear_scene(self) -> None:
        self._bodies: list[tuple[int, int]] = []  # (body, link) of each chunk
        self._colors: list[list[float]] = []
        self._link_textures: list[int | None] = []  # texture id of each link (None: flat colour)
        self._untextured = np.zeros(0, dtype=bool)  # links whose texture is still to be set
        self._lo, self._hi = np.empty((0, 3)), np.empty((0, 3))
        self._shown = np.zeros(0, dtype=bool)
        self._background = np.array(INDOOR_BACKGROUND_RGB, dtype=np.uint8)

    def _remove_world(self) -> None:
        """Remove the loaded world's bodies; reset the client once removed shapes pile up."""
        self._retired_vertices += self._vertices
        if self._retired_vertices > MAX_RETIRED_VERTICES:
            self._p.resetSimulation()  # frees every shape, and the textures with them
            self._textures.clear()
            self._retired_vertices = 0
        else:
            for body in {body for body, _ in self._bodies}:
                self._p.removeBody(body)
        self._vertices = 0
        self._clear_scene()
        self.world = None

    def load_world(self, world: World, textures: Mapping[str, str] | None = None) -> None:
        """(Re)build the scene from world.primitives. A no-op if this world is already loaded
        with the same textures. `textures` maps materials to PNG files drawn instead of their
        own texture (domain randomization of the encoder's frames; default: none)."""
        textures = dict(textures or {})
        if world is self.world and textures == self._texture_files:
            return
        self._remove_world()
        self._texture_files = textures
        mesh = world_mesh(world.primitives, facet_width(self.image_size[1]))
        self._lists.load(mesh)
        textures = [self._texture(chunk.material) for chunk in mesh.chunks]
        self._colors = [
            [1.0, 1.0, 1.0, 1.0] if t is not None else [*FALLBACK_RGB, 1.0] for t in textures
        ]
        shapes = [
            self._p.createVisualShape(
                pybullet.GEOM_MESH, rgbaColor=color, **self._lists.kwargs(chunk)
            )
            for chunk, color in zip(mesh.chunks, self._colors, strict=True)
        ]
        self._bodies = self._create_bodies(shapes)
        self._link_textures = textures
        self._untextured = np.array([t is not None for t in textures], dtype=bool)
        self._vertices = len(mesh.verts)
        lo = [c.lo for c in mesh.chunks]
        hi = [c.hi for c in mesh.chunks]
        if self._bodies:
            self._lo, self._hi = np.array(lo), np.array(hi)
        self._shown = np.ones(len(self._bodies), dtype=bool)
        self._background = np.array(SKY_RGB if world.outdoor else INDOOR_BACKGROUND_RGB, np.uint8)
        self.world = world

    def _create_bodies(self, shapes: list[int]) -> list[tuple[int, int]]:
        """Multibodies holding the visual shapes, up to MAX_BODY_SHAPES each: the base, then
        fixed links at the origin. The (body, link) of each shape, in order (link -1: base).

        One body per shape cost ~0.14 ms of createMultiBody each (~20 ms a corridor); a link
        costs a fraction of that, and TinyRenderer draws each link as it drew each body."""
        parts = []
        for first in range(0, len(shapes), MAX_BODY_SHAPES):
            base, *links = shapes[first : first + MAX_BODY_SHAPES]
            n = len(links)
            body = self._p.createMultiBody(
                baseMass=0,
                baseVisualShapeIndex=base,
                linkMasses=[0.0] * n,
                linkCollisionShapeIndices=[-1] * n,
                linkVisualShapeIndices=links,
                linkPositions=[(0.0, 0.0, 0.0)] * n,
                linkOrientations=[(0.0, 0.0, 0.0, 1.0)] * n,
                linkInertialFramePositions=[(0.0, 0.0, 0.0)] * n,
                linkInertialFrameOrientations=[(0.0, 0.0, 0.0, 1.0)] * n,
                linkParentIndices=[0] * n,
                linkJointTypes=[pybullet.JOINT_FIXED] * n,
                linkJointAxis=[(0.0, 0.0, 1.0)] * n,
            )
            parts += [(body, link) for link in range(-1, n)]
        return parts

    def _texture(self, material: str) -> int | None:
        """The texture id of a material in this client (its override if the world has one),
        loaded on first use."""
        key = self._texture_files.get(material, material)  # an override's key is its file
        if key not in self._textures:
            png = self._texture_files.get(material) or _texture_file(material)
            self._textures[key] = None if png is None else self._p.loadTexture(png)
        return self._textures[key]

    def render(
        self,
        position: np.ndarray,
        rotation: np.ndarray,
        depth: bool = False,
        lighting: Lighting = DEFAULT_LIGHTING,
        background: tuple[int, int, int] | None = None,
    ) -> tuple[np.ndarray, np.ndarray | None]:
        """The MAV camera at (position, R body->inertial): RGB (H, W, 3) uint8 and, if asked,
        z-depth (H, W) float32 metres from the same render (far where nothing is hit).
        `lighting` and `background` (RGB where nothing is hit; default: sky outdoors, else
        the indoor grey) change the image only, never the depth."""
        eye, forward, up = camera_frame(position, rotation, self.body_fixed)
        view = self._p.computeViewMatrix(eye, eye + forward, up)
        self._cull(
            frustum_planes(eye, forward, up, self.image_size, self.fov_deg, self.near, self.far)
        )
        rgb, buffer = self._draw(self.image_size, view, self._projection, lighting, background)
        if not depth:
            return rgb, None
        z = linearise_depth(buffer, self.near, self.far)
        z[buffer >= 1.0] = self.far
        return rgb, z

    def render_view(
        self,
        eye: np.ndarray,
        target: np.ndarray,
        up: tuple[float, float, float] = (0.0, 0.0, 1.0),
        image_size: tuple[int, int] = (360, 640),
        fov_deg: float = 60.0,
    ) -> np.ndarray:
        """A third-person RGB view (H, W, 3) from eye to target (horizontal FoV), for figures."""
        size = check_image_size(image_size)
        eye, target = np.asarray(eye, float), np.asarray(target, float)
        forward = (target - eye) / np.linalg.norm(target - eye)
        left = np.cross(np.asarray(up, float), forward)
        cam_up = np.cross(forward, left / np.linalg.norm(left))
        self._cull(frustum_planes(eye, forward, cam_up, size, fov_deg, VIEW_NEAR, VIEW_FAR))
        projection = projection_matrix(size, fov_deg, VIEW_NEAR, VIEW_FAR)
        view = self._p.computeViewMatrix(eye, target, np.asarray(up, float))
        return self._draw(size, view, projection)[0]

    def _cull(self, planes: tuple[np.ndarray, np.ndarray]) -> None:
        """Show the links that may be in the frustum, hide the others."""
        self._show(boxes_in_frustum(self._lo, self._hi, planes))

    def _show(self, show: np.ndarray) -> None:
        """Make the links where `show` is True visible and the others not (only the changes).

        A link gets its texture the first time it is shown: pybullet copies the whole texture
        into each link (~0.1 ms), and of a training corridor's ~150 links about a third is in
        view at the start and many are never seen before the episode ends."""
        for i in np.flatnonzero(show & self._untextured):
            body, link = self._bodies[i]
            self._p.changeVisualShape(body, link, textureUniqueId=self._link_textures[i])
        self._untextured &= ~show
        for i in np.flatnonzero(show != self._shown):
            rgba = self._colors[i][:3] + [1.0 if show[i] else 0.0]
            body, link = self._bodies[i]
            self._p.changeVisualShape(body, link, rgbaColor=rgba)
        self._shown = show

    def _draw(
        self,
        size: tuple[int, int],
        view: list[float],
        projection: list[float],
        lighting: Lighting = DEFAULT_LIGHTING,
        background: tuple[int, int, int] | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        h, w = size
        _, _, rgba, buffer, _ = self._p.getCameraImage(
            w,
            h,
            view,
            projection,
            renderer=pybullet.ER_TINY_RENDERER,
            flags=pybullet.ER_NO_SEGMENTATION_MASK,
            shadow=0,
            lightDirection=lighting.direction,
            lightColor=lighting.color,
            lightAmbientCoeff=lighting.ambient,
            lightDiffuseCoeff=lighting.diffuse,
            lightSpecularCoeff=lighting.specular,
        )
        rgba = np.reshape(rgba, (h, w, 4))
        buffer = np.reshape(buffer, (h, w))
        rgb = np.ascontiguousarray(rgba[:, :, :3])
        rgb[buffer >= 1.0] = self._background if background is None else background
        return rgb, buffer

    def close(self) -> None:
        """Disconnect the pybullet client; safe to call twice."""
        p, self._p = getattr(self, "_p", None), None
        if p is not None:
            try:
                p.disconnect()
            except Exception:  # already gone; at interpreter exit even `pybullet` may be None
                pass

    def __del__(self) -> None:
        self.close()


# Renderers still open at exit are closed before the interpreter tears modules down (then
# pybullet's own clean-up would fail and print "Exception ignored").
_OPEN: weakref.WeakSet[Renderer] = weakref.WeakSet()


@atexit.register
def _close_open_renderers() -> None:
    for renderer in list(_OPEN):
        renderer.close()
