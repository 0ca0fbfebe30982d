"""Free lanes (known answers), corridors with none, barriers, probes and the 3-D passage."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import ndimage

from mavca import metrics, paper
from mavca.worlds import barriers, make_world, scenes
from mavca.worlds.lanes import LANE_SPACING, LaneMap, blocked_by, free_lanes, lane_grid
from mavca.worlds.primitives import STRUCTURE_LABELS, Primitive, World
from mavca.worlds.probes import PROBES, probe_world

CORRIDORS = ("TL1", "TL2", "TL3", "TL4", "TU1", "TU2", "TU3", "TU4")
HARD_SUITE = ("HB1", "HB2", "HB3", "HB4")
R = paper.MAV_RADIUS


def _corridor_with(*prims: Primitive) -> World:
    shell = scenes.corridor_shell(*scenes.EMPTY_MATERIALS)
    return World("t", tuple(shell) + prims, scenes.CORRIDOR_BOUNDS, paper.X_MAX_CORRIDOR)


def test_lane_grid_spans_the_cross_section_minus_the_radius():
    ys, zs = lane_grid(make_world("empty"))
    assert len(ys) == math.floor((paper.CORRIDOR_WIDTH - 2 * R) / LANE_SPACING) + 1 == 39
    assert len(zs) == math.floor((paper.CORRIDOR_HEIGHT - 2 * R) / LANE_SPACING) + 1 == 24
    assert ys.min() >= -paper.CORRIDOR_WIDTH / 2 + R and zs.max() <= scenes.CEILING_Z - R
    assert np.allclose(np.diff(ys), LANE_SPACING) and np.isclose(ys.mean(), 0.0)


def test_empty_corridor_has_every_lane_free():
    _, _, free = free_lanes(make_world("empty"))
    assert free.all()  # walls, floor and ceiling are structure, and the radius keeps lanes off


def test_a_wall_with_a_gap_leaves_exactly_the_lanes_through_the_gap():
    wall = [
        Primitive("box", (50.0, -4.5, 3.0), (0.1, 3.5, 5.0)),  # y in [-8, -1]
        Primitive("box", (50.0, 5.0, 3.0), (0.1, 3.0, 5.0)),  # y in [2, 8]
    ]
    ys, zs, free = free_lanes(_corridor_with(*wall))
    expected = (ys > -1.0 + R) & (ys < 2.0 - R)
    assert np.array_equal(free, np.repeat(expected[:, None], len(zs), axis=1))


def test_a_sphere_blocks_a_disk_and_a_rolled_box_its_true_shadow():
    ys, zs, free = free_lanes(_corridor_with(Primitive("sphere", (30.0, 0.0, 0.0), (1.0,))))
    gy, gz = np.meshgrid(ys, zs, indexing="ij")
    assert np.array_equal(~free, np.hypot(gy, gz) <= 1.0 + R)
    # a thin plate rolled 45 deg about x: its yz shadow is a diamond-like band, not its AABB
    plate = Primitive("box", (30.0, 0.0, 2.0), (0.1, 3.0, 0.05), (math.pi / 4, 0.0, 0.0))
    ys, zs, free = free_lanes(_corridor_with(plate))
    lo, hi = plate.aabb()
    corner = (np.argmin(np.abs(ys - (hi[1] - 0.1))), np.argmin(np.abs(zs - (lo[2] + 0.1))))
    assert free[corner]  # inside the bounding box, off the plate
    centre = (np.argmin(np.abs(ys)), np.argmin(np.abs(zs - 2.0)))
    assert not free[centre]


def test_objects_beyond_x_max_block_nothing():
    _, _, free = free_lanes(_corridor_with(Primitive("box", (186.0, 0.0, 3.0), (1.0, 8.0, 5.0))))
    assert free.all()


@pytest.mark.parametrize("name", ("TU3", "PG"))
def test_lane_map_adds_all_at_once_what_blocked_by_gives_one_by_one(name):
    """LaneMap.add measures rectangle and disk shadows in one go: the same lanes and first_x
    as `blocked_by` primitive by primitive (TU3 and PG hold all three shadow kinds)."""
    world = make_world(name)
    prims = [p for p in world.primitives if p.label not in STRUCTURE_LABELS]
    for part in (prims[:5], prims[: len(prims) // 3], prims):
        lanes = LaneMap(world)
        lanes.add(part)
        blocked, first_x = np.zeros_like(lanes.blocked), np.full(lanes.blocked.shape, np.inf)
        for prim in part:
            lo, hi = prim.aabb()
            hit = None if hi[0] < 0 or lo[0] > world.x_max else blocked_by(prim, lanes.ys, lanes.zs)
            if hit is not None:
                rows, cols, mask = hit
                blocked[rows, cols] |= mask
                window = first_x[rows, cols]
                window[mask] = np.minimum(window[mask], max(0.0, float(lo[0])))
        assert np.array_equal(lanes.blocked, blocked)
        assert np.array_equal(lanes.first_x, first_x)


@pytest.mark.parametrize("name", CORRIDORS + HARD_SUITE)
def test_evaluation_corridors_have_no_free_lane(name):
    _, _, free = free_lanes(make_world(name))
    assert not free.any()


@pytest.mark.slow
def test_at_most_a_tenth_of_training_corridors_has_a_free_lane():
    rng = np.random.default_rng(0)
    with_free = sum(free_lanes(make_world("train", rng))[2].any() for _ in range(100))
    assert with_free <= 10


def test_line_blocks_counts_separate_obstacles_on_the_line():
    on = Primitive("box", (20.0, 0.2, 0.0), (0.5, 0.3, 0.5))  # across the line
    touching = Primitive("box", (20.8, -0.3, 0.0), (0.5, 0.2, 0.5))  # overlaps it in x: one block
    beside = Primitive("box", (40.0, 0.75, 0.0), (0.5, 0.2, 0.5))  # 0.55 m off: the MAV passes
    grazing = Primitive("box", (60.0, 0.45, 0.0), (0.5, 0.2, 0.5))  # 0.25 m off: within R
    w = _corridor_with(on, touching, beside, grazing)
    assert scenes.line_blocks(w.primitives, w.x_max) == 2
    assert scenes.line_blocks(w.primitives, 30.0) == 1  # beyond x_max nothing counts
    assert scenes.line_blocks(_corridor_with().primitives, w.x_max) == 0  # walls are no block


@pytest.mark.parametrize("name", CORRIDORS + HARD_SUITE)
def test_the_line_is_blocked_at_least_five_times(name):
    w = make_world(name)
    assert scenes.line_blocks(w.primitives, w.x_max) >= 5


@pytest.mark.slow
def test_training_corridors_block_the_line_at_least_five_times():
    rng = np.random.default_rng(2)
    for _ in range(10):
        w = make_world("train", rng)
        assert scenes.line_blocks(w.primitives, w.x_max) >= scenes.FURNISHED.line_blocks == 5


def _passable(world: World) -> bool:
    """3-D: the start connects to the plane x = x_max through cells the MAV fits in."""
    axes = metrics.dod_grid(world)
    labels, _ = ndimage.label(~metrics.blocked_mask(world, axes))
    start = metrics._node_index(axes, (0.0, 0.0, 0.0))
    goal_plane = labels[np.argmin(np.abs(axes[0] - world.x_max))]
    return labels[start] > 0 and labels[start] in goal_plane


@pytest.mark.parametrize("name", CORRIDORS + HARD_SUITE)
def test_evaluation_corridors_stay_passable_in_3d(name):
    assert _passable(make_world(name))


def test_training_corridors_stay_passable_in_3d():
    rng = np.random.default_rng(1)
    assert all(_passable(make_world("train", rng)) for _ in range(5))


def test_barriers_close_most_of_the_section_and_leave_an_opening():
    rng = np.random.default_rng(3)
    walls = (barriers.TRAIN_KINDS["wall"], barriers.HELDOUT_KINDS["wall"])
    for kind in barriers.ALL_KINDS:
        prims = barriers.build_barrier(kind, 50.0, rng, "concrete")
        ys, zs, free = free_lanes(_corridor_with(*prims))
        assert 0.02 < free.mean() < 0.95, kind  # blocks a lot, not everything
        _, n = ndimage.label(free)
        assert n == 1 if kind in walls else n >= 1, kind  # a wall leaves exactly one gap
    with pytest.raises(ValueError, match="partition_wall"):
        barriers.build_barrier("drawbridge", 50.0, rng, "concrete")


def test_corridors_hold_barriers_of_their_catalog():
    train_kinds, held_out = set(barriers.TRAIN_KINDS.values()), set(barriers.HELDOUT_KINDS.values())
    for name in CORRIDORS + HARD_SUITE:
        kinds = set(make_world(name).meta["barriers"])
        training_like = name.startswith("TL") or name in ("HB1", "HB2")
        assert kinds <= (train_kinds if training_like else held_out)
    for name in HARD_SUITE:
        assert 5 <= len(make_world(name).meta["barriers"]) <= 7
    assert make_world("HB1").meta["barriers"].count("partition_wall") >= 2
    assert make_world("HB3").meta["barriers"].count("glass_screen") >= 2


@pytest.mark.slow
@pytest.mark.parametrize("name", PROBES)
def test_probes_are_passable_and_block_the_line(name):
    world = probe_world(name)
    assert _passable(world)
    _, d_opt = metrics.optimal_path(world)
    assert d_opt > 0.05  # the requested line itself is blocked somewhere
    with pytest.raises(ValueError, match="slalom"):
        probe_world("maze")
