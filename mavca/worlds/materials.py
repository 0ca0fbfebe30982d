"""Procedural materials: numpy-generated RGB textures, cached as PNG files.

Every texture is deterministic (seeded by the material name) and periodic, so that the ~5 m
panels the scenes split walls and floors into join without seams. pybullet maps a texture once
onto each box face, so the structure (brick courses, planks, tiles) is sized for a ~5 m panel.

The one exception is ``grass_pitch``: it is the whole football pitch (grass with mowing stripes
and the white line markings of a 105 x 68 m pitch), drawn on a square ground of
``PITCH_GROUND_SIZE`` metres. Its image columns run along the pitch length (world x) and its rows
along the width (world y). The football-pitch scene maps it once onto the top face of one square
ground box.
"""

from __future__ import annotations

import functools
import math
import os
import zlib
from collections.abc import Callable
from pathlib import Path

import numpy as np

from mavca.atomic import atomic_open

TEXTURE_PX = 256  # side of an ordinary texture [px]
PITCH_TEXTURE_PX = 1024  # side of the football-pitch texture [px]
PITCH_GROUND_SIZE = 120.0  # side of the square ground the pitch texture covers [m]
PITCH_LENGTH = 105.0  # FIFA pitch length (along x) [m]
PITCH_WIDTH = 68.0  # FIFA pitch width (along y) [m]
PITCH_LINE_WIDTH = 0.3  # drawn wider than the real 0.12 m so that it survives 0.12 m pixels
TEXTURE_VERSION = 1  # bump when a generator changes, so caches are not reused stale

Image = np.ndarray  # float (n, n, 3) in [0, 1]


# --- Building blocks ---------------------------------------------------------------------


def _noise(rng: np.random.Generator, n: int, beta: float = 2.0, stretch: float = 1.0) -> Image:
    """Periodic fractal noise (n, n), zero mean, unit std: power spectrum ~ 1 / k^beta.

    stretch > 1 elongates the features along the columns (brushed metal, wood grain).
    """
    ky = np.fft.fftfreq(n)[:, None]
    kx = np.fft.fftfreq(n)[None, :]
    k = np.sqrt((kx * stretch) ** 2 + ky**2)
    k[0, 0] = np.inf
    coeffs = rng.normal(size=(n, n)) + 1j * rng.normal(size=(n, n))
    field = np.fft.ifft2(coeffs * k ** (-beta / 2.0)).real
    return (field - field.mean()) / (field.std() + 1e-12)


def _grid(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Row and column index arrays (n, n), as floats."""
    rows, cols = np.mgrid[0:n, 0:n]
    return rows.astype(float), cols.astype(float)


def _colorize(value: np.ndarray, rgb: tuple[float, float, float]) -> Image:
    """Scale a base colour by a brightness field (n, n) -> (n, n, 3)."""
    return value[..., None] * np.asarray(rgb, dtype=float)


def _mix(a: Image, b: Image, t: np.ndarray) -> Image:
    """Per-pixel blend of two images; t in [0, 1] of shape (n, n)."""
    return a * (1.0 - t[..., None]) + b * t[..., None]


def _voronoi(rng: np.random.Generator, n: int, n_cells: int) -> tuple[np.ndarray, np.ndarray]:
    """Periodic Voronoi cells: (index of the nearest seed, F2 - F1 border distance) per pixel."""
    seeds = rng.uniform(0, n, size=(n_cells, 2))
    rows, cols = _grid(n)
    dr = np.abs(rows[..., None] - seeds[:, 0])
    dc = np.abs(cols[..., None] - seeds[:, 1])
    d = np.hypot(np.minimum(dr, n - dr), np.minimum(dc, n - dc))
    nearest = np.argmin(d, axis=-1)
    two = np.partition(d, 1, axis=-1)
    return nearest, two[..., 1] - two[..., 0]


def _solid(rgb: tuple[float, float, float], n: int) -> Image:
    return np.broadcast_to(np.asarray(rgb, dtype=float), (n, n, 3)).copy()


# --- Training materials ------------------------------------------------------------------


def _concrete(rng: np.random.Generator, n: int) -> Image:
    """Grey cast concrete: mottling, fine grain, pores, formwork seams and tie holes."""
    rows, cols = _grid(n)
    v = 1.0 + 0.07 * _noise(rng, n, 2.2) + 0.04 * _noise(rng, n, 0.3)
    v[rng.random((n, n)) < 0.004] *= 0.55
    seam = (rows % (n // 2) < 1) | (cols % (n // 2) < 1)
    v[seam] *= 0.7
    ties = np.hypot((rows % (n // 4)) - n / 8, (cols % (n // 4)) - n / 8) < n / 90
    v[ties] *= 0.45
    return _colorize(v, (0.60, 0.59, 0.56))


def _wood(rng: np.random.Generator, n: int) -> Image:
    """Four horizontal planks with warped grain, per-plank tint, gaps and butt joints."""
    rows, cols = _grid(n)
    plank_h = n // 4
    plank = (rows // plank_h).astype(int)
    warp = 0.8 * _noise(rng, n, 4.0, stretch=3.0)
    grain = 0.5 + 0.5 * np.sin(2 * np.pi * (rows / 7.0 + warp))
    fine = 0.08 * _noise(rng, n, 1.0, stretch=30.0)
    dark, light = (0.40, 0.25, 0.12), (0.68, 0.47, 0.26)
    img = _mix(_solid(dark, n), _solid(light, n), np.clip(grain**1.5 + fine, 0, 1))
    img *= (1.0 + rng.uniform(-0.12, 0.12, size=4))[plank][..., None]
    img[rows % plank_h < 2] *= 0.45
    joints = rng.integers(0, n, size=4)
    img[np.abs(cols - joints[plank]) < 1.5] *= 0.5
    return img


def _metal(rng: np.random.Generator, n: int) -> Image:
    """Brushed steel sheets with seams and rivets."""
    rows, cols = _grid(n)
    v = 1.0 + 0.08 * _noise(rng, n, 1.5, stretch=25.0) + 0.03 * _noise(rng, n, 3.0)
    sheet = n // 2
    v[(rows % sheet < 2) | (cols % sheet < 2)] *= 0.55
    rr, cc = rows % sheet, cols % sheet
    along_edge = (np.minimum(rr, sheet - rr) < 12) | (np.minimum(cc, sheet - cc) < 12)
    rivets = np.hypot((rr + 8) % 16 - 8, (cc + 8) % 16 - 8) < 2.2
    v[rivets & along_edge] *= 1.3
    return _colorize(v, (0.62, 0.64, 0.67))


def _brick(rng: np.random.Generator, n: int) -> Image:
    """Running-bond red brick: 16 courses, per-brick colour, mortar joints."""
    rows, cols = _grid(n)
    course_h, brick_w = n // 16, n // 4
    course = (rows // course_h).astype(int)
    shifted = cols + (course % 2) * (brick_w // 2)
    brick_id = course * 8 + ((shifted % n) // brick_w).astype(int)
    tint = rng.uniform(0.75, 1.15, size=16 * 8)[brick_id]
    hue = rng.uniform(-0.05, 0.05, size=16 * 8)[brick_id]
    base = np.stack([0.62 + hue, 0.28 + 0.3 * hue, 0.20 * np.ones_like(hue)], axis=-1)
    img = base * (tint * (1.0 + 0.08 * _noise(rng, n, 1.0)))[..., None]
    mortar = (rows % course_h < 2) | (shifted % brick_w < 2)
    img[mortar] = np.array([0.74, 0.71, 0.65]) * (1.0 + 0.05 * rng.normal(size=(mortar.sum(), 1)))
    return img


def _plaster(rng: np.random.Generator, n: int) -> Image:
    """Cream plaster with trowel mottling."""
    v = 1.0 + 0.06 * _noise(rng, n, 2.5) + 0.03 * _noise(rng, n, 1.0, stretch=3.0)
    return _colorize(v, (0.86, 0.82, 0.73))


def _stone(rng: np.random.Generator, n: int) -> Image:
    """Irregular stone cobbles (Voronoi cells) with dark joints."""
    cell, border = _voronoi(rng, n, 36)
    tone = rng.uniform(0.65, 1.1, size=36)[cell]
    warm = rng.uniform(-0.04, 0.04, size=36)[cell]
    v = tone * (1.0 + 0.1 * _noise(rng, n, 1.2))
    img = np.stack([v * (0.58 + warm), v * 0.56, v * (0.52 - warm)], axis=-1)
    img[border < 3.0] *= 0.35
    return img


def _cardboard(rng: np.random.Generator, n: int) -> Image:
    """Tan cardboard: faint corrugation, a packing-tape band and a printed edge mark."""
    rows, cols = _grid(n)
    v = 1.0 + 0.05 * np.sin(2 * np.pi * rows / 6.0) + 0.05 * _noise(rng, n, 2.0)
    img = _colorize(v, (0.72, 0.57, 0.38))
    tape = np.abs(rows - n / 2) < n / 14
    img[tape] = img[tape] * 0.6 + np.array([0.36, 0.31, 0.20])
    mark = (np.abs(cols - n / 5) < 3) & (rows > n * 0.65) & (rows < n * 0.9)
    img[mark] *= 0.35
    return img


def _linoleum(rng: np.random.Generator, n: int) -> Image:
    """Grey-green linoleum with coloured flecks and sheet seams."""
    rows, cols = _grid(n)
    v = 1.0 + 0.05 * _noise(rng, n, 2.0)
    img = _colorize(v, (0.45, 0.54, 0.47))
    flecks = rng.random((n, n)) < 0.03
    img[flecks] = rng.choice(
        np.array([[0.85, 0.85, 0.8], [0.2, 0.25, 0.2], [0.6, 0.5, 0.3]]), size=flecks.sum()
    )
    img[(rows % (n // 2) < 1) | (cols % (n // 2) < 1)] *= 0.6
    return img


def _rust(rng: np.random.Generator, n: int) -> Image:
    """Steel plate eaten by rust blotches, with pitting."""
    blotch = np.clip((_noise(rng, n, 2.5) + 0.3) * 1.5, 0, 1)
    steel = _colorize(1.0 + 0.05 * _noise(rng, n, 1.0, stretch=10.0), (0.55, 0.56, 0.58))
    rust = _colorize(1.0 + 0.15 * _noise(rng, n, 0.8), (0.55, 0.28, 0.12))
    img = _mix(steel, rust, blotch)
    img[rng.random((n, n)) < 0.01] *= 0.5
    return img


def _fabric(rng: np.random.Generator, n: int) -> Image:
    """Woven blue plaid: thread weave at pixel scale, crossing stripes every quarter."""
    rows, cols = _grid(n)
    weave = 1.0 + 0.12 * np.sign(np.sin(np.pi * rows / 2 + 0.5) * np.sin(np.pi * cols / 2 + 0.5))
    v = weave * (1.0 + 0.04 * _noise(rng, n, 1.5))
    img = _colorize(v, (0.22, 0.30, 0.52))
    stripe_r = (rows % (n // 4)) < n // 16
    stripe_c = (cols % (n // 4)) < n // 16
    img[stripe_r] = img[stripe_r] * 0.5 + np.array([0.35, 0.30, 0.15])
    img[stripe_c] = img[stripe_c] * 0.6 + np.array([0.30, 0.08, 0.08])
    return img


# --- Held-out materials (TU only) --------------------------------------------------------


def _carpet(rng: np.random.Generator, n: int) -> Image:
    """Deep red carpet pile with a repeating gold diamond motif."""
    rows, cols = _grid(n)
    pile = 1.0 + 0.12 * rng.normal(size=(n, n)) + 0.05 * _noise(rng, n, 2.0)
    img = _colorize(pile, (0.52, 0.10, 0.14))
    cell = n // 4
    d = np.abs(rows % cell - cell / 2) + np.abs(cols % cell - cell / 2)
    motif = (d > cell * 0.28) & (d < cell * 0.36)
    img[motif] = _colorize(pile, (0.78, 0.62, 0.25))[motif]
    img[d < cell * 0.08] = _colorize(pile, (0.15, 0.18, 0.35))[d < cell * 0.08]
    return img


def _tiles(rng: np.random.Generator, n: int) -> Image:
    """White and blue-grey ceramic tiles in a checkerboard, grey grout."""
    rows, cols = _grid(n)
    t = n // 8
    tile = (rows // t).astype(int) * 8 + (cols // t).astype(int)
    checker = ((rows // t + cols // t) % 2).astype(bool)
    tint = rng.uniform(0.95, 1.03, size=64)[tile]
    img = np.where(checker[..., None], np.array([0.45, 0.55, 0.66]), np.array([0.93, 0.93, 0.9]))
    img = img * (tint * (1.0 + 0.015 * _noise(rng, n, 1.0)))[..., None]
    grout = (rows % t < 2) | (cols % t < 2)
    img[grout] = np.array([0.55, 0.55, 0.52])
    return img


def _painted(rng: np.random.Generator, n: int) -> Image:
    """Two-tone painted wall: teal above, cream below, a dark rail between; roller stipple."""
    rows, _ = _grid(n)
    v = 1.0 + 0.03 * _noise(rng, n, 1.0) + 0.02 * _noise(rng, n, 2.5, stretch=0.2)
    img = np.where(
        (rows < n * 0.55)[..., None],
        _colorize(v, (0.18, 0.52, 0.56)),
        _colorize(v, (0.90, 0.85, 0.70)),
    )
    img[np.abs(rows - n * 0.55) < n / 40] = np.array([0.25, 0.15, 0.10])
    return img


def _marble(rng: np.random.Generator, n: int) -> Image:
    """White marble slabs with turbulent grey veins."""
    rows, cols = _grid(n)
    phase = 2 * np.pi * (2 * (rows + cols) / n + 0.6 * _noise(rng, n, 4.0))
    vein = np.exp(-((np.sin(phase) / 0.15) ** 2))
    v = 1.0 + 0.02 * _noise(rng, n, 1.5)
    img = _colorize(v, (0.93, 0.92, 0.89)) * (1.0 - 0.55 * vein)[..., None]
    img[(rows % (n // 2) < 1) | (cols % (n // 2) < 1)] *= 0.75
    return img


def _parquet(rng: np.random.Generator, n: int) -> Image:
    """Basket-weave parquet: blocks of four strips, alternately horizontal and vertical."""
    rows, cols = _grid(n)
    block = n // 4
    br, bc = (rows // block).astype(int), (cols // block).astype(int)
    vertical = (br + bc) % 2 == 1
    strip_w = block / 4
    along = np.where(vertical, cols % block, rows % block)
    strip = (along // strip_w).astype(int) + 4 * (br * 4 + bc)
    tint = rng.uniform(0.8, 1.15, size=16 * 4)[strip]
    grain_coord = np.where(vertical, cols, rows)
    grain = 0.5 + 0.5 * np.sin(2 * np.pi * grain_coord / 3.5 + 2 * _noise(rng, n, 3.0))
    img = _mix(_solid((0.50, 0.30, 0.14), n), _solid((0.74, 0.52, 0.30), n), grain * 0.7)
    img *= tint[..., None]
    img[(along % strip_w) < 1] *= 0.55
    img[(rows % block < 1) | (cols % block < 1)] *= 0.5
    return img


def _mosaic(rng: np.random.Generator, n: int) -> Image:
    """Small glass tiles in a blue/white/gold palette, light grout."""
    rows, cols = _grid(n)
    t = n // 16
    tile = (rows // t).astype(int) * 16 + (cols // t).astype(int)
    palette = np.array(
        [
            [0.10, 0.25, 0.60],
            [0.20, 0.45, 0.75],
            [0.90, 0.90, 0.92],
            [0.85, 0.65, 0.20],
            [0.05, 0.12, 0.35],
        ]
    )
    img = palette[rng.integers(0, len(palette), size=256)][tile]
    img = img * (1.0 + 0.04 * _noise(rng, n, 1.0))[..., None]
    img[(rows % t < 2) | (cols % t < 2)] = np.array([0.80, 0.78, 0.72])
    return img


# --- Outdoor materials -------------------------------------------------------------------


def _grass_field(rng: np.random.Generator, n: int, stripe_px: float | None) -> Image:
    """Grass: patchy green, blade-scale noise, optional mowing stripes along the rows."""
    _, cols = _grid(n)
    v = 1.0 + 0.08 * _noise(rng, n, 2.2) + 0.10 * rng.normal(size=(n, n)) * 0.5
    if stripe_px is not None:
        v *= 1.0 + 0.07 * np.sign(np.sin(np.pi * cols / stripe_px))
    return _colorize(v, (0.24, 0.48, 0.19))


def _grass(rng: np.random.Generator, n: int) -> Image:
    return _grass_field(rng, n, stripe_px=n / 2)


def _pitch_lines(n: int) -> np.ndarray:
    """Boolean mask (n, n) of the white markings of a pitch centred in the texture."""
    m_per_px = PITCH_GROUND_SIZE / n
    rows, cols = _grid(n)
    x = (cols + 0.5) * m_per_px - PITCH_GROUND_SIZE / 2  # along the pitch length
    y = (rows + 0.5) * m_per_px - PITCH_GROUND_SIZE / 2
    w = PITCH_LINE_WIDTH / 2
    hl, hw = PITCH_LENGTH / 2, PITCH_WIDTH / 2

    def rect(x0: float, x1: float, y0: float, y1: float) -> np.ndarray:
        inside = (x > x0 - w) & (x < x1 + w) & (y > y0 - w) & (y < y1 + w)
        on_edge = (np.abs(x - x0) < w) | (np.abs(x - x1) < w) | (np.abs(y - y0) < w)
        return inside & (on_edge | (np.abs(y - y1) < w))

    def ring(cx: float, cy: float, r: float) -> np.ndarray:
        return np.abs(np.hypot(x - cx, y - cy) - r) < w

    def spot(cx: float, cy: float) -> np.ndarray:
        return np.hypot(x - cx, y - cy) < 0.25

    lines = rect(-hl, hl, -hw, hw) | (np.abs(x) < w) & (np.abs(y) < hw + w)
    lines |= ring(0, 0, 9.15) | spot(0, 0)
    for side in (-1.0, 1.0):
        goal_x = side * hl
        lines |= rect(
            min(goal_x, goal_x - side * 16.5), max(goal_x, goal_x - side * 16.5), -20.16, 20.16
        )
        lines |= rect(
            min(goal_x, goal_x - side * 5.5), max(goal_x, goal_x - side * 5.5), -9.16, 9.16
        )
        pen_x = goal_x - side * 11.0
        lines |= spot(pen_x, 0)
        lines |= ring(pen_x, 0, 9.15) & (side * (x - (goal_x - side * 16.5)) < 0)
        for corner_y in (-hw, hw):
            lines |= ring(goal_x, corner_y, 1.0) & (np.abs(x) < hl) & (np.abs(y) < hw)
    return lines


def _grass_pitch(rng: np.random.Generator, n: int) -> Image:
    """The whole football pitch: striped grass inside the lines, plain grass around, markings."""
    m_per_px = PITCH_GROUND_SIZE / n
    rows, cols = _grid(n)
    x = (cols + 0.5) * m_per_px - PITCH_GROUND_SIZE / 2
    y = (rows + 0.5) * m_per_px - PITCH_GROUND_SIZE / 2
    on_pitch = (np.abs(x) < PITCH_LENGTH / 2 + 2) & (np.abs(y) < PITCH_WIDTH / 2 + 2)
    v = 1.0 + 0.07 * _noise(rng, n, 2.2) + 0.06 * rng.normal(size=(n, n))
    stripes = 1.0 + 0.08 * np.sign(np.sin(np.pi * x / (PITCH_LENGTH / 14)))
    v = np.where(on_pitch, v * stripes, v * 0.85)
    img = _colorize(v, (0.24, 0.50, 0.19))
    img[_pitch_lines(n)] = np.array([0.95, 0.95, 0.93])
    return img


def _rubber(rng: np.random.Generator, n: int) -> Image:
    """Playground EPDM rubber: red granules with black and green specks."""
    coarse = rng.random((n // 2, n // 2))
    granule = np.kron(coarse, np.ones((2, 2)))
    img = np.where(
        (granule < 0.12)[..., None], np.array([0.08, 0.08, 0.08]), np.array([0.66, 0.20, 0.15])
    )
    img = np.where(((granule > 0.12) & (granule < 0.2))[..., None], np.array([0.2, 0.45, 0.2]), img)
    return img * (1.0 + 0.06 * _noise(rng, n, 2.0))[..., None]


def _sand(rng: np.random.Generator, n: int) -> Image:
    rows, _ = _grid(n)
    v = (
        1.0
        + 0.08 * rng.normal(size=(n, n))
        + 0.05 * np.sin(2 * np.pi * rows / 20 + 2 * _noise(rng, n, 3.0))
    )
    return _colorize(v, (0.84, 0.74, 0.54))


def _foliage(rng: np.random.Generator, n: int) -> Image:
    """Leaves: Voronoi blobs of mixed greens with dark gaps."""
    cell, border = _voronoi(rng, n, 120)
    tone = rng.uniform(0.7, 1.2, size=120)[cell]
    img = _colorize(tone * (1.0 + 0.08 * _noise(rng, n, 1.0)), (0.20, 0.42, 0.14))
    img[border < 1.5] *= 0.4
    return img


def _bark(rng: np.random.Generator, n: int) -> Image:
    """Brown bark with vertical fissures."""
    _, cols = _grid(n)
    fissure = np.abs(np.sin(np.pi * cols / 12 + 1.5 * _noise(rng, n, 3.0, stretch=0.1)))
    v = (0.6 + 0.4 * fissure) * (1.0 + 0.1 * _noise(rng, n, 1.0))
    return _colorize(v, (0.40, 0.28, 0.18))


def _painted_metal(rgb: tuple[float, float, float]) -> Callable[[np.random.Generator, int], Image]:
    """Factory: glossy painted metal of one colour, with scuffs and a darker weld seam."""

    def make(rng: np.random.Generator, n: int) -> Image:
        rows, _ = _grid(n)
        v = 1.0 + 0.03 * _noise(rng, n, 2.0) + 0.02 * _noise(rng, n, 1.0, stretch=8.0)
        img = _colorize(v, rgb)
        scuff = _noise(rng, n, 0.5, stretch=20.0) > 2.6
        img[scuff] = img[scuff] * 0.6 + 0.35
        img[np.abs(rows - n / 2) < 1.5] *= 0.7
        return img

    return make


_GENERATORS: dict[str, Callable[[np.random.Generator, int], Image]] = {
    "concrete": _concrete,
    "wood": _wood,
    "metal": _metal,
    "brick": _brick,
    "plaster": _plaster,
    "stone": _stone,
    "cardboard": _cardboard,
    "linoleum": _linoleum,
    "rust": _rust,
    "fabric": _fabric,
    "carpet": _carpet,
    "tiles": _tiles,
    "painted": _painted,
    "marble": _marble,
    "parquet": _parquet,
    "mosaic": _mosaic,
    "grass_pitch": _grass_pitch,
    "grass": _grass,
    "rubber": _rubber,
    "sand": _sand,
    "foliage": _foliage,
    "bark": _bark,
    "painted_red": _painted_metal((0.78, 0.16, 0.12)),
    "painted_blue": _painted_metal((0.14, 0.32, 0.72)),
    "painted_yellow": _painted_metal((0.92, 0.76, 0.12)),
    "painted_green": _painted_metal((0.16, 0.55, 0.25)),
    "painted_white": _painted_metal((0.93, 0.93, 0.92)),
}

TRAIN_MATERIALS = (
    "concrete",
    "wood",
    "metal",
    "brick",
    "plaster",
    "stone",
    "cardboard",
    "linoleum",
    "rust",
    "fabric",
)
HELDOUT_MATERIALS = ("carpet", "tiles", "painted", "marble", "parquet", "mosaic")
OUTDOOR_MATERIALS = (
    "grass_pitch",
    "grass",
    "rubber",
    "sand",
    "foliage",
    "bark",
    "painted_red",
    "painted_blue",
    "painted_yellow",
    "painted_green",
    "painted_white",
    "concrete",
    "wood",
)
ALL_MATERIALS = tuple(_GENERATORS)


def check_material(name: str) -> str:
    """Return name if it is a known material, else raise ValueError naming the valid ones."""
    if name not in _GENERATORS:
        raise ValueError(f"unknown material {name!r}; valid: {ALL_MATERIALS}")
    return name


def texture_size(name: str) -> int:
    """Side of the square texture of a material [px]."""
    return PITCH_TEXTURE_PX if check_material(name) == "grass_pitch" else TEXTURE_PX


@functools.cache
def texture_rgb(name: str) -> np.ndarray:
    """The texture as uint8 (n, n, 3); deterministic, seeded by the material name."""
    check_material(name)
    rng = np.random.default_rng(zlib.crc32(name.encode()))
    img = _GENERATORS[name](rng, texture_size(name))
    out = (np.clip(img, 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8)
    out.setflags(write=False)
    return out


# --- Randomized textures (domain randomization of the encoder's frames) --------------------

RANDOM_PATTERNS = ("noise", "stripes", "checker", "cells", "blobs")
_RGB_TO_YIQ = np.array([[0.299, 0.587, 0.114], [0.596, -0.274, -0.322], [0.211, -0.523, 0.312]])
_YIQ_TO_RGB = np.linalg.inv(_RGB_TO_YIQ)


def recolored(rgb: np.ndarray, hue_turns: float, saturation: float, value: float) -> np.ndarray:
    """An image (..., 3) in [0, 1] with its hue rotated by hue_turns (a full turn is 1), its
    saturation and brightness scaled (in YIQ, where all three are linear), clipped to [0, 1]."""
    c, s = math.cos(2 * math.pi * hue_turns), math.sin(2 * math.pi * hue_turns)
    yiq = np.diag([value, saturation * value, saturation * value]) @ np.array(
        [[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]]
    )
    return np.clip(np.asarray(rgb, float) @ (_YIQ_TO_RGB @ yiq @ _RGB_TO_YIQ).T, 0.0, 1.0)


def random_texture(rng: np.random.Generator, n: int = TEXTURE_PX) -> np.ndarray:
    """A periodic procedural texture of random colours (n, n, 3) in [0, 1], one of
    RANDOM_PATTERNS, with fine grain on top: noise fields, stripes, checkers, Voronoi cells or
    thresholded blobs, none modelled on a held-out material."""
    pattern = str(rng.choice(RANDOM_PATTERNS))
    a, b = rng.uniform(0.03, 0.97, size=(2, 3))
    rows, cols = _grid(n)
    if pattern == "noise":
        field = _noise(rng, n, rng.uniform(0.5, 3.5), stretch=rng.choice([1.0, rng.uniform(2, 30)]))
        t = 1.0 / (1.0 + np.exp(-rng.uniform(0.5, 3.0) * field))
        img = _mix(_solid(tuple(a), n), _solid(tuple(b), n), t)
    elif pattern == "stripes":
        k = int(rng.integers(2, 33))  # periods across the texture
        i, j = (int(v) for v in rng.choice([(1, 0), (0, 1), (1, 1), (1, -1)]))
        phase = ((i * rows + j * cols) * k / n) % 1.0
        t = (phase < rng.uniform(0.2, 0.8)).astype(float)
        img = _mix(_solid(tuple(a), n), _solid(tuple(b), n), t)
    elif pattern == "checker":
        k = int(rng.choice([2, 4, 8, 16]))
        cell = n // k
        t = ((rows // cell + cols // cell) % 2).astype(float)
        img = _mix(_solid(tuple(a), n), _solid(tuple(b), n), t)
        if rng.random() < 0.5:
            img[(rows % cell < 2) | (cols % cell < 2)] = rng.uniform(0.1, 0.9, size=3)
    elif pattern == "cells":
        n_cells = int(rng.integers(8, 100))
        cell, border = _voronoi(rng, n, n_cells)
        mix = rng.uniform(0.0, 1.0, size=n_cells)[cell]
        img = _mix(_solid(tuple(a), n), _solid(tuple(b), n), mix)
        img[border < rng.uniform(0.0, 3.0)] *= rng.uniform(0.3, 1.0)
    else:
        field = _noise(rng, n, rng.uniform(2.0, 4.0))
        t = (field > rng.uniform(-0.8, 0.8)).astype(float)
        img = _mix(_solid(tuple(a), n), _solid(tuple(b), n), t)
    grain = 1.0 + rng.uniform(0.0, 0.15) * _noise(rng, n, rng.uniform(0.0, 2.0))
    return np.clip(img * grain[..., None], 0.0, 1.0)


def cache_dir() -> Path:
    """Texture cache: $MAVCA_CACHE/textures, else ~/.cache/mavca/textures."""
    root = os.environ.get("MAVCA_CACHE") or os.path.join(os.path.expanduser("~"), ".cache", "mavca")
    return Path(root) / "textures"


def texture_path(name: str) -> str:
    """Path of the material's PNG texture, generated and written atomically on first use."""
    check_material(name)
    path = cache_dir() / f"{name}_v{TEXTURE_VERSION}.png"
    if path.is_file():
        return str(path)
    from PIL import Image as PILImage  # pillow ships with matplotlib

    with atomic_open(path, "wb") as f:
        PILImage.fromarray(texture_rgb(name), mode="RGB").save(f, format="PNG")
    return str(path)


@functools.cache
def mean_color(name: str) -> tuple[float, float, float]:
    """Average RGB of the material's texture in [0, 1] (for figures)."""
    mean = texture_rgb(name).reshape(-1, 3).mean(axis=0) / 255.0
    return (float(mean[0]), float(mean[1]), float(mean[2]))
