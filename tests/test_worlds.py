"""Worlds: geometry helpers, catalog, materials, scene rules (Sec. IV-A) and the scenarios."""

from __future__ import annotations

import math

import matplotlib
import numpy as np
import pytest
from scipy import ndimage

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from PIL import Image  # noqa: E402

from mavca import metrics, paper  # noqa: E402
from mavca.plotting import draw_world_side, draw_world_topdown, outline  # noqa: E402
from mavca.worlds import barriers, catalog, materials, scenarios, scenes  # noqa: E402
from mavca.worlds.primitives import Primitive, World  # noqa: E402
from mavca.worlds.scenarios import ALL_SCENARIOS, SCENARIOS, check_world_scenario, make_world  # noqa: E402

CORRIDORS = ("TL1", "TL2", "TL3", "TL4", "TU1", "TU2", "TU3", "TU4")
HARD_SUITE = ("HB1", "HB2", "HB3", "HB4")
TRAIN_SEEDS = (0, 1, 2)


def objects_of(world: World) -> list[tuple[dict, tuple[Primitive, ...]]]:
    """(record, primitives) of every object of a world, from the order the scenes keep."""
    i, out = world.meta["n_structure"], []
    for rec in world.meta["objects"]:
        out.append((rec, world.primitives[i : i + rec["n_parts"]]))
        i += rec["n_parts"]
    assert i == len(world.primitives)
    return out


def near_line(prims, x_max: float, margin: float) -> bool:
    """Some point (x, 0, 0), 0 <= x <= x_max, lies within margin of the object's geometry."""
    xs = np.arange(0.0, x_max + 1e-9, 0.05)
    pts = np.stack([xs, 0 * xs, 0 * xs], axis=1)
    return any(p.distance(pts, signed=True).min() <= margin for p in prims)


def train_world(seed: int) -> World:
    return make_world("train", np.random.default_rng(seed))


# --- Geometry ------------------------------------------------------------------------------


def test_signed_distance_known_answers():
    # a 2 x 1 x 0.5 half-extent box turned 90 deg: its long axis now runs along world y
    b = Primitive("box", (1.0, 2.0, 3.0), (2.0, 1.0, 0.5), rpy=(0.0, 0.0, math.pi / 2))
    pts = [
        (1.0, 2.0 + 2.0 + 1.5, 3.0),
        (1.0 + 1.0 + 0.25, 2.0, 3.0),
        (1.0, 2.0, 3.0),
        (1.0 + 1.0 + 3.0, 2.0 + 2.0 + 4.0, 3.0),
    ]
    np.testing.assert_allclose(b.distance(pts, signed=True), [1.5, 0.25, -0.5, 5.0], atol=1e-12)
    c = Primitive("cylinder", (0.0, 0.0, 0.0), (1.0, 2.0), rpy=(math.pi / 2, 0.0, 0.0))  # axis y
    np.testing.assert_allclose(
        c.distance(
            [(3.0, 0.0, 0.0), (0.0, 5.0, 0.0), (0.0, 0.0, 0.0), (4.0, 6.0, 0.0)], signed=True
        ),
        [2.0, 3.0, -1.0, 5.0],
        atol=1e-12,
    )
    s = Primitive("sphere", (1.0, 1.0, 1.0), (0.5,))
    np.testing.assert_allclose(s.distance([(1.0, 1.0, 3.0)], signed=True), [1.5])
    # it spans x in [0, 2], y in [0, 4], z in [2.5, 3.5]: the line passes 2.5 m below its edge
    assert scenes.line_distance([b], x_max=10.0) == pytest.approx(2.5, abs=1e-9)
    assert scenes.line_distance([b], x_max=-1.0) == math.inf


def test_slab_splits_into_panels_that_tile_it():
    prims = scenes.slab((0.0, -3.0, -1.0), (20.0, 3.0, 0.0), "concrete", "floor")
    assert len(prims) == 4 * 1
    assert sum(np.prod(2 * np.asarray(p.size)) for p in prims) == pytest.approx(20 * 6 * 1)
    assert max(2 * p.size[0] for p in prims) <= paper.PANEL_SIZE + 1e-9


# --- Catalog -------------------------------------------------------------------------------


def test_catalog_sizes_and_disjointness():
    assert len(catalog.TRAIN_TYPES) >= 8 and len(catalog.HELDOUT_TYPES) >= 4
    assert not set(catalog.TRAIN_TYPES) & set(catalog.HELDOUT_TYPES)
    assert {"slide", "swing", "climbing_frame", "bench", "concrete_box"} <= set(
        catalog.OUTDOOR_TYPES
    )


@pytest.mark.parametrize("type_name", catalog.ALL_TYPES)
def test_every_type_builds_standing_or_hanging(type_name):
    floor, ceiling = paper.FLOOR_Z, paper.FLOOR_Z + paper.CORRIDOR_HEIGHT
    prims = catalog.build_object(type_name, 10.0, -2.0, 0.7, 1.0, "wood", floor, ceiling)
    assert len(prims) >= 1 and all(p.label == type_name for p in prims)
    lo = min(p.aabb()[0][2] for p in prims)
    hi = max(p.aabb()[1][2] for p in prims)
    if type_name == "hanging_sign":
        assert hi == pytest.approx(ceiling) and lo > floor + 1.0
    else:  # on the floor; slanted legs and rods may sink by their radius into it
        assert floor - 0.03 <= lo <= floor + 1e-9
    assert hi <= ceiling + 1e-9
    if type_name in catalog.TRAIN_TYPES + catalog.HELDOUT_TYPES:  # one material per object
        assert {p.material for p in prims} == {"wood"}
    assert {p.material for p in prims} <= set(materials.ALL_MATERIALS)
    min_parts = {"concrete_box": 1, "box_stack": 2}.get(type_name, 3)
    assert len(prims) >= min_parts


def test_build_object_translates_and_turns():
    a = catalog.build_object("chair", 0.0, 0.0, 0.0, 1.0, "wood")
    b = catalog.build_object("chair", 3.0, -1.0, math.pi / 2, 1.0, "wood")
    for p, q in zip(a, b, strict=True):
        x, y, z = p.position
        np.testing.assert_allclose(q.position, (3.0 - y, -1.0 + x, z), atol=1e-12)
        np.testing.assert_allclose(
            q.rotation(), catalog.rpy_to_matrix(0, 0, math.pi / 2) @ p.rotation(), atol=1e-12
        )


def test_a_good_share_of_types_blocks_the_line_even_small():
    """At the smallest scale, most indoor types still reach the MAV flying on the line."""
    for types in (catalog.TRAIN_TYPES, catalog.HELDOUT_TYPES):
        tall = 0
        for t in types:
            prims = catalog.build_object(t, 0.0, 0.0, 0.0, paper.OBJECT_SCALE[0], "wood")
            tall += max(p.aabb()[1][2] for p in prims) >= -paper.MAV_RADIUS
        assert tall >= len(types) / 2


def test_unknown_type_raises_naming_the_valid_ones():
    with pytest.raises(ValueError, match="chair"):
        catalog.build_object("spaceship", 0, 0, 0, 1, "wood")
    with pytest.raises(ValueError):
        catalog.build_object("chair", 0, 0, 0, 0.0, "wood")


# --- Materials -----------------------------------------------------------------------------


def test_material_sets():
    assert len(materials.TRAIN_MATERIALS) >= 8 and len(materials.HELDOUT_MATERIALS) >= 4
    assert not set(materials.TRAIN_MATERIALS) & set(materials.HELDOUT_MATERIALS)
    assert "grass_pitch" in materials.OUTDOOR_MATERIALS


@pytest.mark.slow
def test_textures_are_pngs_of_the_right_shape(tmp_path, monkeypatch):
    monkeypatch.setenv("MAVCA_CACHE", str(tmp_path))
    for name in materials.ALL_MATERIALS:
        path = materials.texture_path(name)
        assert path.startswith(str(tmp_path)) and path.endswith(".png")
        img = np.asarray(Image.open(path))
        n = materials.texture_size(name)
        assert img.shape == (n, n, 3) and img.dtype == np.uint8
        np.testing.assert_array_equal(img, materials.texture_rgb(name))
        assert img.std() > 3.0  # visible structure, not a flat colour
        c = materials.mean_color(name)
        assert len(c) == 3 and all(0.0 <= v <= 1.0 for v in c)
        assert materials.texture_path(name) == path  # reused from the cache
    assert not list(tmp_path.rglob(".*.png"))  # no temporary files left behind


def test_textures_are_deterministic():
    first = materials.texture_rgb("brick").copy()
    materials.texture_rgb.cache_clear()
    np.testing.assert_array_equal(materials.texture_rgb("brick"), first)
    assert not np.array_equal(materials.texture_rgb("wood"), materials.texture_rgb("metal"))


def test_unknown_material_raises():
    for fn in (materials.texture_path, materials.mean_color, materials.texture_rgb):
        with pytest.raises(ValueError, match="concrete"):
            fn("unobtanium")


# --- Corridors -----------------------------------------------------------------------------


@pytest.mark.slow
@pytest.mark.parametrize("name", CORRIDORS + HARD_SUITE + tuple(f"train{s}" for s in TRAIN_SEEDS))
def test_corridor_rules(name):
    w = train_world(int(name[5:])) if name.startswith("train") else make_world(name)
    assert w.bounds == ((-10.0, -8.0, -2.0), (190.0, 8.0, 8.0))
    assert w.x_max == paper.X_MAX_CORRIDOR and not w.outdoor
    style = scenes.STYLES[w.meta["style"]]
    assert style is (scenes.BARRIERS if name.startswith("HB") else scenes.FURNISHED)
    objs = objects_of(w)
    assert style.n_objects[0] <= len(objs) <= style.n_objects[1]
    hits = sum(near_line(prims, w.x_max, paper.LINE_MARGIN) for _, prims in objs)
    assert hits >= math.ceil(len(objs) * style.line_fraction) - 1e-9
    assert hits == w.meta["n_on_line"]
    for _, prims in objs:
        lo = np.min([p.aabb()[0] for p in prims], axis=0)
        hi = np.max([p.aabb()[1] for p in prims], axis=0)
        assert lo[0] >= paper.START_CLEAR_X and hi[0] <= paper.CORRIDOR_OBJECTS_X_END
        assert lo[1] >= -8.0 and hi[1] <= 8.0
        assert lo[2] >= -2.0 - 1e-9 and hi[2] <= 8.0 + 1e-9


@pytest.mark.parametrize("name", ("TL1", "TU3", "train0"))
def test_corridor_leaves_a_2m_gap_at_every_x(name):
    """Catalog objects keep a 2 m gap in y at every x (top-down). Barriers span the width on
    purpose and leave their opening above, below or beside (tests/test_lanes.py: 3-D)."""
    w = train_world(0) if name == "train0" else make_world(name)
    boxes = [
        scenes.footprint(prims)
        for rec, prims in objects_of(w)
        if rec["type"] not in barriers.ALL_KINDS
    ]
    for x in np.arange(0.0, 190.0, 0.1):
        spans = sorted((lo[1], hi[1]) for lo, hi in boxes if lo[0] <= x <= hi[0])
        widest, cursor = 0.0, -8.0
        for a, b in spans:
            widest, cursor = max(widest, a - cursor), max(cursor, b)
        assert max(widest, 8.0 - cursor) >= paper.PASSAGE_MIN, f"closed at x = {x:.1f}"


def test_the_passage_check_agrees_with_labelling_the_grid():
    """Layout._passable joins marked rectangles instead of labelling the free cells: for random
    layouts and candidates, the answer of labelling the grid with the candidate added (after
    the same shortcut: a candidate touching no blocked cell passes)."""

    def labelled(layout, lo, hi):
        si, sj = layout._cells(lo, hi)
        ring = (slice(max(0, si.start - 1), si.stop + 1), slice(max(0, sj.start - 1), sj.stop + 1))
        if not layout._blocked[ring].any():
            return True
        grid = layout._blocked.copy()
        grid[si, sj] = True
        labels, _ = ndimage.label(~grid)
        first, last = labels[0][labels[0] > 0], labels[-1][labels[-1] > 0]
        return bool(np.intersect1d(first, last).size)

    rng = np.random.default_rng(0)
    cuts = 0
    for _ in range(20):
        layout = scenes.Layout((0.0, 60.0), (-8.0, 8.0))
        for _ in range(40):
            c = rng.uniform([0.0, -8.0], [60.0, 8.0])
            lo, hi = (
                c - rng.uniform([0.1, 0.3], [2.0, 6.0]),
                c + rng.uniform([0.1, 0.3], [2.0, 6.0]),
            )
            passable = labelled(layout, lo, hi)
            assert layout._passable(lo, hi) == passable
            cuts += not passable
            if passable or rng.random() < 0.3:  # now and then a layout already cut in two
                layout.add(scenes.Placed("box", *c, 0.0, 1.0, "wood", (), tuple(lo), tuple(hi)))
    assert cuts > 50


def test_corridor_shell_encloses_the_flight_volume():
    w = make_world("empty")
    assert w.meta["objects"] == [] and len(w.primitives) == w.meta["n_structure"]
    floor, ceiling = w.obstacles("floor"), w.obstacles("ceiling")
    assert max(p.aabb()[1][2] for p in floor) == pytest.approx(-2.0)
    assert min(p.aabb()[0][2] for p in ceiling) == pytest.approx(8.0)
    walls = w.obstacles("wall")
    assert min(abs(p.position[1]) for p in walls if abs(p.position[1]) > 7) >= 8.0
    for p in floor + ceiling + walls:  # panels: ~5 m, so textures are not stretched
        assert sorted(2 * np.asarray(p.size))[1] <= 1.2 * paper.PANEL_SIZE
    # every point of the flight volume is free, every point just outside is inside the shell
    inside = np.array([[0.0, 0.0, 0.0], [189.9, 7.9, 7.9], [-9.9, -7.9, -1.9]])
    outside = np.array(
        [[50.0, 0.0, -2.1], [50.0, 8.1, 0.0], [50.0, 0.0, 8.1], [-10.1, 0, 0], [190.1, 0.0, 0.0]]
    )
    d_in = np.min([p.distance(inside, signed=True) for p in w.primitives], axis=0)
    d_out = np.min([p.distance(outside, signed=True) for p in w.primitives], axis=0)
    assert (d_in > 0).all() and (d_out < 0).all()


@pytest.mark.parametrize("name", CORRIDORS + ("FP", "PG"))
def test_start_zone_is_clear(name):
    """Starts (0, y_n, 0) up to 3 sigma off the line are at least 5 m from every object."""
    w = make_world(name)
    ys = np.linspace(-3 * paper.START_Y_STD, 3 * paper.START_Y_STD, 41)
    starts = np.stack([0 * ys, ys, 0 * ys], axis=1)
    for _, prims in objects_of(w):
        for p in prims:
            assert p.distance(starts, signed=True).min() > 5.0


def test_training_like_and_unlike_use_their_own_catalogs():
    for name in CORRIDORS:
        w = make_world(name)
        types = {rec["type"] for rec, _ in objects_of(w)}
        mats = {p.material for p in w.primitives}
        if name.startswith("TL"):
            assert types <= set(catalog.TRAIN_TYPES) | set(barriers.TRAIN_KINDS.values())
            assert mats <= set(materials.TRAIN_MATERIALS)
        else:
            assert types <= set(catalog.HELDOUT_TYPES) | set(barriers.HELDOUT_KINDS.values())
            assert mats <= set(materials.HELDOUT_MATERIALS)
    train = train_world(5)
    assert {p.material for p in train.primitives} <= set(materials.TRAIN_MATERIALS)


# --- Outdoor -------------------------------------------------------------------------------


def test_football_pitch():
    w = make_world("FP")
    assert w.outdoor and w.x_max == paper.X_MAX_FP
    assert not w.obstacles("ceiling") and not w.obstacles("wall")
    ground = w.obstacles("ground")
    assert max(p.aabb()[1][2] for p in ground) == pytest.approx(-2.0)
    assert [p.material for p in ground].count("grass_pitch") == 1
    objs = objects_of(w)
    assert {rec["type"] for rec, _ in objs} <= set(catalog.FP_TYPES)
    assert {p.material for _, prims in objs for p in prims} == {"concrete"}
    singles = [prims[0] for rec, prims in objs if rec["type"] == "concrete_box"]
    assert singles and all(1.0 <= 2 * p.size[0] <= 2.2 for p in singles)
    assert any(max(p.aabb()[1][2] for p in prims) >= 0.0 for _, prims in objs)  # stacks
    assert sum(near_line(prims, w.x_max, 1.0) for _, prims in objs) >= len(objs) / 3
    assert all(6.0 <= rec["x"] <= 90.0 for rec, _ in objs)


def test_playground():
    w = make_world("PG")
    assert w.outdoor and w.x_max == paper.X_MAX_PG and not w.obstacles("ceiling")
    objs = objects_of(w)
    types = {rec["type"] for rec, _ in objs}
    assert {"slide", "swing", "climbing_frame", "bench"} <= types <= set(catalog.PG_TYPES)
    assert sum(near_line(prims, w.x_max, 1.0) for _, prims in objs) >= len(objs) / 3
    assert max(p.aabb()[1][2] for p in w.obstacles("ground")) == pytest.approx(-2.0)


# --- Scenario catalog ----------------------------------------------------------------------


def test_scenario_names():
    assert SCENARIOS == ("TL1", "TL2", "TL3", "TL4", "TU1", "TU2", "TU3", "TU4", "FP", "PG")
    assert scenarios.HARD_SUITE == HARD_SUITE
    assert ALL_SCENARIOS == ("train", "empty") + SCENARIOS + HARD_SUITE
    assert set(scenarios.SCENARIO_SEEDS) == set(SCENARIOS + HARD_SUITE)
    assert check_world_scenario("TL1") == "TL1"
    for bad in ("tl1", "TL5", "HB5", ""):
        with pytest.raises(ValueError, match="TU4.*HB4"):
            check_world_scenario(bad)
        with pytest.raises(ValueError):
            make_world(bad)


def test_fixed_scenarios_are_deterministic():
    assert make_world("TL1") is make_world("TL1")
    rebuilt = scenes.corridor(
        scenarios.SCENARIO_SEEDS["TL1"], catalog.TRAIN_TYPES, materials.TRAIN_MATERIALS, "TL1"
    )
    assert rebuilt == make_world("TL1")
    assert scenes.football_pitch(scenarios.SCENARIO_SEEDS["FP"]) == make_world("FP")
    assert scenes.playground(scenarios.SCENARIO_SEEDS["PG"]) == make_world("PG")
    assert len({make_world(n).primitives for n in CORRIDORS}) == len(CORRIDORS)
    for p in make_world("FP").primitives + make_world("TU1").primitives:  # no numpy scalars
        assert all(type(v) is float for v in p.position + p.size + p.rpy)


# Each fixed scenario, identified by a hash of its primitives (geometry, material, label): a
# change to a generator that moves any of them changes Table I's worlds and must show here.
# HB1-HB4 are the layouts TL1, TL2, TU1 and TU2 had before the calibration of 2026-12-20.
SCENARIO_HASHES = {
    "TL1": "4a3260c04fe8aab7",
    "TL2": "f817b8567155fa7c",
    "TL3": "fc530a161acd4818",
    "TL4": "9732863f04d45f22",
    "TU1": "32e43a728eaa0e13",
    "TU2": "694172ae40d9df77",
    "TU3": "475757e69feb955c",
    "TU4": "022027ea7b698850",
    "FP": "f5e57a4469c4d8cb",
    "PG": "bd3143aafe2f69a5",
    "HB1": "66960fb9a4b1364b",
    "HB2": "a2550767b2967d1f",
    "HB3": "d7d12ea511a61668",
    "HB4": "10fbd2b0bba89b57",
    "empty": "e07b22080c6a526d",
}


@pytest.mark.parametrize("name", sorted(SCENARIO_HASHES))
def test_each_fixed_scenario_is_the_world_its_hash_names(name):
    assert make_world(name).fingerprint() == SCENARIO_HASHES[name]


def test_the_hard_suite_keeps_the_barrier_corridors_geometry():
    old_world_hashes = {"HB1": "180cbab11a4dc9ce", "HB2": "c92fb37ca4dc04f7"}  # former TL1, TL2
    for name, digest in old_world_hashes.items():
        assert metrics.world_hash(make_world(name)) == digest


@pytest.mark.slow
def test_train_worlds_follow_the_generator():
    assert train_world(7) == train_world(7)
    assert train_world(7) != train_world(8)
    rng = np.random.default_rng(7)
    assert make_world("train", rng) != make_world("train", rng)  # a new corridor every call
    assert train_world(7).seed >= 2**32 > max(scenarios.SCENARIO_SEEDS.values())


def test_corridor_rejects_unknown_names():
    with pytest.raises(ValueError, match="chair"):
        scenes.corridor(0, ("chair", "spaceship"), materials.TRAIN_MATERIALS, "x")
    with pytest.raises(ValueError, match="concrete"):
        scenes.corridor(0, catalog.TRAIN_TYPES, ("unobtanium",), "x")


# --- Plotting ------------------------------------------------------------------------------


def test_outline_of_a_turned_box_and_a_sphere():
    b = Primitive("box", (1.0, 2.0, 0.0), (2.0, 1.0, 0.5), rpy=(0.0, 0.0, math.pi / 2))
    poly = outline(b, (0, 1))
    np.testing.assert_allclose(poly.min(axis=0), (0.0, 0.0), atol=1e-9)
    np.testing.assert_allclose(poly.max(axis=0), (2.0, 4.0), atol=1e-9)
    assert len(poly) == 4
    s = outline(Primitive("sphere", (0.0, 0.0, 3.0), (2.0,)), (0, 2))
    np.testing.assert_allclose(np.hypot(s[:, 0], s[:, 1] - 3.0), 2.0)


def test_draw_world_views():
    fig, (a, b, c) = plt.subplots(3, 1)
    w = make_world("TU1")
    draw_world_topdown(w, a)
    draw_world_topdown(w, b, z_slice=0.0)
    draw_world_side(w, c)
    n_all = sum(len(col.get_paths()) for col in a.collections)
    n_slice = sum(len(col.get_paths()) for col in b.collections)
    assert 0 < n_slice < n_all
    assert a.get_xlim() == (-10.0, 190.0)
    plt.close(fig)
