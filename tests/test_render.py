"""Renderer: camera geometry against closed forms, depth, back-projection, textures, lifecycle."""

import gc
import hashlib
import itertools
import math
from pathlib import Path

import numpy as np
import pytest

from mavca import paper, render
from mavca.camera import backproject, camera_frame, camera_intrinsics
from mavca.render import INDOOR_BACKGROUND_RGB, SKY_RGB, Renderer, primitive_mesh
from mavca.worlds.primitives import Primitive, World, rpy_to_matrix

SIZE = (144, 256)


def world_of(*prims: Primitive, outdoor: bool = False) -> World:
    return World("test", tuple(prims), ((-50, -50, -50), (50, 50, 50)), 10.0, outdoor=outdoor)


def wall_at(x: float, material: str = "concrete") -> Primitive:
    """A big wall whose near face is the plane x = x."""
    return Primitive("box", (x + 0.5, 0.0, 0.0), (0.5, 40.0, 40.0), material=material)


@pytest.fixture(scope="module")
def renderer():
    r = Renderer(SIZE)
    yield r
    r.close()


def test_renderer_validates_its_camera():
    with pytest.raises(ValueError, match="fov_deg"):
        Renderer((36, 64), fov_deg=180.0)
    with pytest.raises(ValueError, match="image_size"):
        Renderer((0, 64))
    with pytest.raises(ValueError, match="image_size"):
        Renderer((36.5, 64))


def test_wall_5m_ahead_reads_5m_everywhere(renderer):
    renderer.load_world(world_of(wall_at(5.0)))
    rgb, depth = renderer.render([0.0, 0.0, 0.0], np.eye(3), depth=True)
    assert rgb.shape == (*SIZE, 3) and rgb.dtype == np.uint8
    assert depth.shape == SIZE and depth.dtype == np.float32
    np.testing.assert_allclose(depth, 5.0, rtol=0.01)  # z-depth: flat across the image
    assert abs(float(depth[72, 128]) - 5.0) < 1e-3
    assert renderer.render([0.0, 0.0, 0.0], np.eye(3))[1] is None


@pytest.mark.parametrize("y, z", [(0.0, 0.0), (3.0, 1.0), (-5.0, -2.0), (8.0, 4.5)])
def test_a_point_at_a_known_bearing_lands_on_the_predicted_pixel(renderer, y, z):
    """A small square plate 10 m ahead facing the camera covers exactly the pixels whose
    centres the pinhole model puts inside its projection, at z-depth 10 m - half thickness."""
    half, x_face = 0.2, 10.0 - 0.005
    renderer.load_world(world_of(Primitive("box", (10.0, y, z), (0.005, half, half))))
    _, depth = renderer.render([0.0, 0.0, 0.0], np.eye(3), depth=True)
    fx, fy, cx, cy = camera_intrinsics(SIZE, paper.FOV_DEG)
    u_lo, u_hi = cx - fx * (y + half) / x_face, cx - fx * (y - half) / x_face
    v_lo, v_hi = cy - fy * (z + half) / x_face, cy - fy * (z - half) / x_face
    u = np.arange(SIZE[1]) + 0.5
    v = np.arange(SIZE[0]) + 0.5
    predicted = ((v_lo < v) & (v < v_hi))[:, None] & ((u_lo < u) & (u < u_hi))[None, :]
    assert predicted.sum() >= 16
    clear_u = np.minimum(np.abs(u - u_lo), np.abs(u - u_hi)) > 0.05  # pixel centres not on an edge
    clear_v = np.minimum(np.abs(v - v_lo), np.abs(v - v_hi)) > 0.05
    clear = clear_v[:, None] & clear_u[None, :]
    hit = depth < renderer.far
    np.testing.assert_array_equal(hit[clear], predicted[clear])
    np.testing.assert_allclose(depth[hit], x_face, rtol=1e-3)


def test_camera_tilts_with_the_body_or_stays_level_with_the_gimbal():
    ball = world_of(Primitive("sphere", (10.0, 0.0, 0.0), (0.2,)))
    fx, fy, cx, cy = camera_intrinsics(SIZE, paper.FOV_DEG)
    pitch = math.radians(10.0)  # nose down: body x tips below the horizon
    yaw = math.radians(20.0)
    rot = rpy_to_matrix(0.0, pitch, yaw)
    for body_fixed in (True, False):
        r = Renderer(SIZE, body_fixed=body_fixed)
        r.load_world(ball)
        _, depth = r.render([0.0, 0.0, 0.0], rot, depth=True)
        rows, cols = np.nonzero(depth < r.far)
        u, v = cols.mean() + 0.5, rows.mean() + 0.5
        # yawing left moves the ball right in both cases
        eye, forward, up = camera_frame([0, 0, 0], rot, body_fixed)
        left = np.cross(up, forward)
        p = np.array([10.0, 0.0, 0.0])
        assert u == pytest.approx(cx - fx * (p @ left) / (p @ forward), abs=0.5)
        assert v == pytest.approx(cy - fy * (p @ up) / (p @ forward), abs=0.5)
        if body_fixed:
            assert v < cy - 10  # nose down: the ball rises in the image
        else:
            assert v == pytest.approx(cy, abs=0.5)
        r.close()


def test_roll_turns_the_image():
    """Rolled 90 deg right (body y turned up), body z points to inertial -y: a ball on the
    left (+y) is "below" the camera and appears at the bottom of the image."""
    r = Renderer(SIZE)
    r.load_world(world_of(Primitive("sphere", (10.0, 3.0, 0.0), (0.2,))))
    _, depth = r.render([0.0, 0.0, 0.0], rpy_to_matrix(math.pi / 2, 0.0, 0.0), depth=True)
    rows, cols = np.nonzero(depth < r.far)
    fx, fy, cx, cy = camera_intrinsics(SIZE, paper.FOV_DEG)
    assert cols.mean() + 0.5 == pytest.approx(cx, abs=0.5)
    assert rows.mean() + 0.5 == pytest.approx(cy + fy * 3.0 / 10.0, abs=0.5)
    r.close()


def test_backprojected_wall_points_have_the_wall_x(renderer):
    renderer.load_world(world_of(wall_at(5.0)))
    position = np.array([1.0, 0.5, -0.3])
    rot = rpy_to_matrix(0.1, -0.15, 0.4)
    _, depth = renderer.render(position, rot, depth=True)
    points = backproject(depth, position, rot, paper.FOV_DEG)
    assert len(points) == depth.size
    np.testing.assert_allclose(points[:, 0], 5.0, atol=0.03)
    # the same pixels, level gimbal
    r = Renderer(SIZE, body_fixed=False)
    r.load_world(world_of(wall_at(5.0)))
    _, depth = r.render(position, rot, depth=True)
    points = backproject(depth, position, rot, paper.FOV_DEG, body_fixed=False)
    np.testing.assert_allclose(points[:, 0], 5.0, atol=0.03)
    r.close()


def test_nothing_hit_is_far_and_background_is_sky_outdoors():
    r = Renderer((36, 64))
    floor = Primitive("box", (0.0, 0.0, -2.5), (40.0, 40.0, 0.5), material="concrete")
    for outdoor, color in ((True, SKY_RGB), (False, INDOOR_BACKGROUND_RGB)):
        r.load_world(world_of(floor, outdoor=outdoor))
        rgb, depth = r.render([0.0, 0.0, 0.0], np.eye(3), depth=True)
        sky = depth >= r.far
        assert sky[:18].all() and not sky[-6:].any()  # upper half sky, lower rows floor
        assert (rgb[sky] == color).all()
        assert (depth[sky] == r.far).all()
    r.close()


def test_lighting_separates_the_faces_of_a_box(renderer):
    """Seen from a corner, the top, front and side faces of a white box differ in shade."""
    renderer.load_world(
        world_of(Primitive("box", (0.0, 0.0, 0.0), (1.0, 1.0, 1.0), material="painted_white"))
    )
    view = renderer.render_view(eye=[-4.0, -4.0, 3.0], target=[0.0, 0.0, 0.0], image_size=(90, 160))
    assert view.shape == (90, 160, 3)
    # one pixel on each face, from the projection of each face centre
    means = []
    for face in ([0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]):
        u, v = _project(np.array(face), [-4.0, -4.0, 3.0], [0.0, 0.0, 0.0], (90, 160), 60.0)
        means.append(view[int(v) - 1 : int(v) + 2, int(u) - 1 : int(u) + 2].mean())
    assert (
        min(
            abs(a - b)
            for a, b in [(means[0], means[1]), (means[0], means[2]), (means[1], means[2])]
        )
        > 4.0
    )


def _project(p, eye, target, size, fov):
    eye, target = np.asarray(eye, float), np.asarray(target, float)
    f = (target - eye) / np.linalg.norm(target - eye)
    left = np.cross([0.0, 0.0, 1.0], f)
    left /= np.linalg.norm(left)
    up = np.cross(f, left)
    fx, fy, cx, cy = camera_intrinsics(size, fov)
    d = p - eye
    return cx - fx * (d @ left) / (d @ f), cy - fy * (d @ up) / (d @ f)


def test_walls_carry_their_material_texture(renderer):
    from mavca.worlds.materials import mean_color

    images = {}
    for material in ("brick", "wood"):
        renderer.load_world(world_of(wall_at(3.0, material)))
        images[material] = renderer.render([0.0, 0.0, 0.0], np.eye(3))[0].astype(float)
        assert images[material].std(axis=(0, 1)).max() > 5.0  # a pattern, not a flat colour
        # the shading scales the texture by about the same factor in every channel
        rgb = images[material].reshape(-1, 3).mean(axis=0)
        ref = np.asarray(mean_color(material)) * 255.0
        np.testing.assert_allclose(rgb / rgb.sum(), ref / ref.sum(), atol=0.03)
    assert np.abs(images["brick"] - images["wood"]).mean() > 10.0


def test_textures_repeat_in_metres_not_per_face():
    """A 10 m face gets two 5 m repeats; a small face keeps the true scale."""
    big = primitive_mesh(Primitive("box", (0.0, 0.0, 0.0), (5.0, 5.0, 0.1)))
    small = primitive_mesh(Primitive("box", (0.0, 0.0, 0.0), (0.5, 0.5, 0.5)))
    assert big[2].max() == pytest.approx(2.0)
    assert small[2].max() == pytest.approx(0.2)
    assert (big[2] >= 0).all() and (small[2] >= 0).all()


@pytest.mark.parametrize(
    "prim",
    [
        Primitive("box", (1.0, 2.0, 3.0), (0.5, 0.2, 0.3), rpy=(0.3, 0.2, 1.0)),
        Primitive("cylinder", (1.0, -2.0, 0.5), (0.3, 1.2), rpy=(1.2, 0.0, 0.4)),
        Primitive("sphere", (0.0, 0.0, 1.0), (0.7,)),
    ],
)
def test_meshes_lie_on_the_primitive_and_face_outwards(prim):
    verts, normals, uvs, tris = primitive_mesh(prim)
    lo, hi = prim.aabb()
    assert (verts >= lo - 1e-9).all() and (verts <= hi + 1e-9).all()
    np.testing.assert_allclose(np.linalg.norm(normals, axis=1), 1.0)
    a, b, c = verts[tris[:, 0]], verts[tris[:, 1]], verts[tris[:, 2]]
    face = np.cross(b - a, c - a)
    outward = (a + b + c) / 3.0 - np.asarray(prim.position)
    assert (np.einsum("ij,ij->i", face, outward) > 0).all()  # CCW seen from outside


def test_culling_changes_nothing_in_the_image():
    """Hiding the bodies outside the frustum must not change a single pixel."""
    rng = np.random.default_rng(0)
    prims = [wall_at(60.0)] + [
        Primitive(
            "box", tuple(rng.uniform([-40, -40, -3], [40, 40, 3])), (0.5, 0.5, 0.5), material=m
        )
        for m in ("wood", "metal", "brick") * 30
    ]
    r = Renderer((36, 64))
    r.load_world(world_of(*prims))
    assert len(r._bodies) > 20
    for yaw in (0.0, 1.0, 2.5, -2.0):
        rot = rpy_to_matrix(0.0, 0.1, yaw)
        culled = r.render([0.0, 0.0, 0.0], rot, depth=True)
        assert not r._shown.all()
        r._show(np.ones(len(r._bodies), dtype=bool))  # draw everything, textured
        r._cull = lambda planes: None
        full = r.render([0.0, 0.0, 0.0], rot, depth=True)
        np.testing.assert_array_equal(culled[0], full[0])
        np.testing.assert_array_equal(culled[1], full[1])
        del r._cull
    r.close()


def test_links_first_seen_later_are_textured_as_those_seen_at_once():
    """Textures are set when a link first comes into view: looking one way, then turning,
    gives the frames of a renderer that looked the second way at once."""
    world = _random_world(np.random.default_rng(3))
    ahead, behind = rpy_to_matrix(0.0, 0.1, 0.0), rpy_to_matrix(0.0, 0.1, math.pi)
    turning, direct = Renderer((36, 64)), Renderer((36, 64))
    turning.load_world(world)
    direct.load_world(world)
    turning.render([-25.0, 0.0, 0.0], ahead)
    assert turning._untextured.any()  # links behind the camera are still untextured
    for a, b in zip(
        turning.render([0.0, 0.0, 0.0], behind, depth=True),
        direct.render([0.0, 0.0, 0.0], behind, depth=True),
        strict=True,
    ):
        np.testing.assert_array_equal(a, b)
    turning.close()
    direct.close()


def _random_world(rng: np.random.Generator, n: int = 300) -> World:
    materials = ("wood", "metal", "brick", "concrete")
    prims = [
        Primitive(
            "box",
            tuple(rng.uniform(-20, 20, 3)),
            tuple(rng.uniform(0.2, 1, 3)),
            tuple(rng.uniform(-1, 1, 3)),
            materials[i % 4],
        )
        for i in range(n)
    ] + [Primitive("cylinder", tuple(rng.uniform(-20, 20, 3)), (0.3, 1.0), material="metal")]
    return world_of(*prims)


def _rss_mb() -> float:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * 4096 / 1e6


def _memory_growth() -> tuple[int, float]:
    """(new lists, MB per world) over 30 world loads after 6 warm-up loads."""
    render.MAX_RETIRED_VERTICES = 30_000  # a reset every ~4 worlds
    r = Renderer((36, 64))
    rng = np.random.default_rng(1)
    for _ in range(6):
        r.load_world(_random_world(rng))
    gc.collect()
    before, lists = _rss_mb(), sum(type(o) is list for o in gc.get_objects())
    for _ in range(30):
        r.load_world(_random_world(rng))
    gc.collect()
    growth = sum(type(o) is list for o in gc.get_objects()) - lists, (_rss_mb() - before) / 30
    r.close()
    return growth


@pytest.mark.slow
def test_reloading_worlds_keeps_memory_bounded():
    """pybullet keeps every list createVisualShape reads and every removed body's shape: the
    renderer reuses its lists and resets the client now and then, so memory does not grow.
    Measured in a fresh interpreter: in the suite's long-lived one, the allocator's own
    fragmentation from earlier tests moves RSS by as much as the effect measured."""
    import subprocess
    import sys

    code = (
        f"import sys; sys.path.insert(0, {str(Path(__file__).parent)!r}); "
        "import test_render; print(*test_render._memory_growth())"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    new_lists, mb_per_world = out.stdout.split()[-2:]
    assert int(new_lists) < 100  # fresh lists: 22 k/world
    assert float(mb_per_world) < 0.2  # MB per world (fresh lists: ~4, no reset: ~0.8)


def test_a_world_renders_the_same_after_others(monkeypatch):
    """Bodies removed, textures reused, the client reset in between: same frames, bit for bit."""
    monkeypatch.setattr(render, "MAX_RETIRED_VERTICES", 20_000)
    rng = np.random.default_rng(2)
    worlds = [_random_world(rng) for _ in range(3)]
    r = Renderer((36, 64))
    rot = rpy_to_matrix(0.0, 0.1, 0.3)

    def frames(world):
        r.load_world(world)
        return [r.render([-25.0, y, 0.0], rot, depth=True) for y in (-5.0, 0.0, 5.0)]

    first = frames(worlds[0])
    assert all((depth < r.far).mean() > 0.2 for _, depth in first)  # boxes in view
    resets = []
    for k in range(6):  # removals and at least one reset between the renders of worlds[0]
        frames(worlds[1 + k % 2])
        resets.append(r._retired_vertices == 0)
        again = frames(World(**{**worlds[0].__dict__}))  # equal, but not the loaded object
        for (rgb0, d0), (rgb1, d1) in zip(first, again, strict=True):
            np.testing.assert_array_equal(rgb0, rgb1)
            np.testing.assert_array_equal(d0, d1)
    assert any(resets) and not all(resets)
    assert len(r._textures) == 4
    r.close()


def test_same_world_is_not_rebuilt_and_close_is_idempotent():
    r = Renderer((36, 64))
    w = world_of(wall_at(5.0))
    r.load_world(w)
    bodies = list(r._bodies)
    r.load_world(w)
    assert r._bodies == bodies
    r.close()
    r.close()
    del r  # __del__ after close is safe


# --- Bit-identity with a committed reference (tests/data/render_reference.npz) ---------------
# The reference holds a snapshot of TL1 and FP (their primitives, so that later changes to the
# world generators do not move it) and SHA-256 digests of frames rendered at fixed poses when it
# was made. Any change to how the renderer builds its scene must leave every digest unchanged.
# Regenerate (only for an intended change of the images): python tests/test_render.py

REFERENCE = Path(__file__).parent / "data" / "render_reference.npz"
REFERENCE_POSES = {  # (position, roll-pitch-yaw)
    "TL1": [((0.0, 0.0, 0.0), (0.0, 0.0, 0.0)), ((9.0, -1.5, 1.0), (0.1, -0.15, 0.3)),
            ((27.0, 2.0, 2.5), (-0.05, 0.1, -0.5))],
    "FP": [((0.0, 0.0, 0.0), (0.0, 0.0, 0.0)), ((20.0, 3.0, 1.5), (0.05, -0.1, 0.4))],
}  # fmt: skip
REFERENCE_SIZES = ((36, 64), (144, 256))


def _snapshot(world: World) -> dict[str, np.ndarray]:
    prims = world.primitives
    size = np.zeros((len(prims), 3))
    for i, q in enumerate(prims):
        size[i, : len(q.size)] = q.size
    return {
        "kind": np.array([q.kind for q in prims]),
        "position": np.array([q.position for q in prims], dtype=float),
        "size": size,
        "rpy": np.array([q.rpy for q in prims], dtype=float),
        "material": np.array([q.material for q in prims]),
        "outdoor": np.array(world.outdoor),
    }


def _world_from(name: str, data: dict[str, np.ndarray]) -> World:
    n_size = {"box": 3, "cylinder": 2, "sphere": 1}
    prims = tuple(
        Primitive(str(k), tuple(map(float, p)), tuple(map(float, s[: n_size[str(k)]])),
                  tuple(map(float, r)), str(m))
        for k, p, s, r, m in zip(data[f"{name}/kind"], data[f"{name}/position"],
                                 data[f"{name}/size"], data[f"{name}/rpy"],
                                 data[f"{name}/material"], strict=True)
    )  # fmt: skip
    return World(name, prims, ((-1, -1, -1), (1, 1, 1)), 1.0, outdoor=bool(data[f"{name}/outdoor"]))


def _digest(array: np.ndarray) -> str:
    return hashlib.sha256(np.ascontiguousarray(array).tobytes()).hexdigest()


def _reference_digests(worlds: dict[str, World]) -> dict[str, str]:
    """Digests of RGB and depth at every reference pose and size, and of one third-person view."""
    out = {}
    for size in REFERENCE_SIZES:
        r = Renderer(size)
        for name, world in worlds.items():
            r.load_world(world)
            for i, (p, rpy) in enumerate(REFERENCE_POSES[name]):
                rgb, depth = r.render(np.array(p), rpy_to_matrix(*rpy), depth=True)
                key = f"{name}/{size[1]}x{size[0]}/{i}"
                out[f"{key}/rgb"], out[f"{key}/depth"] = _digest(rgb), _digest(depth)
            if size == REFERENCE_SIZES[0]:
                view = r.render_view([-6.0, -3.0, 4.0], [10.0, 0.0, 0.0], image_size=(90, 160))
                out[f"{name}/view"] = _digest(view)
        r.close()
    return out


@pytest.mark.slow
def test_frames_are_bit_identical_to_the_committed_reference():
    data = dict(np.load(REFERENCE))
    worlds = {name: _world_from(name, data) for name in REFERENCE_POSES}
    expected = {k[len("digest/") :]: str(v) for k, v in data.items() if k.startswith("digest/")}
    got = _reference_digests(worlds)
    assert got.keys() == expected.keys()
    differ = [k for k in expected if got[k] != expected[k]]
    assert not differ, f"frames differ from the reference: {differ}"


def test_world_mesh_holds_the_chunk_meshes_of_its_cells():
    """The world-at-once mesh builder gives each cell's chunk_mesh (as rounded for pybullet)."""
    data = dict(np.load(REFERENCE))
    for world, facet_m in itertools.product(
        [_world_from(name, data) for name in REFERENCE_POSES],
        (render.facet_width(64), render.facet_width(256)),
    ):
        mesh = render.world_mesh(world.primitives, facet_m)
        chunks = [(c.material, mesh.chunk_mesh(i), c.lo, c.hi) for i, c in enumerate(mesh.chunks)]
        cells: dict[tuple, list[Primitive]] = {}
        for q in world.primitives:
            cells.setdefault((q.material, *np.floor(np.array(q.position[:2]) / 10.0)), []).append(q)
        assert [c[0] for c in chunks] == [k[0] for k in sorted(cells)]
        for (material, mesh, lo, hi), key in zip(chunks, sorted(cells), strict=True):
            prims = cells[key]
            expected = render.chunk_mesh(prims, render._texture_tile(material), facet_m)
            for got, want, decimals in zip(mesh[:3], expected[:3], (5, 4, 5), strict=True):
                np.testing.assert_array_equal(
                    render.obj_rounded(got, decimals), render.obj_rounded(want, decimals)
                )
            np.testing.assert_array_equal(mesh[3], expected[3])
            boxes = [q.aabb() for q in prims]
            np.testing.assert_allclose(lo, np.min([b[0] for b in boxes], axis=0), atol=1e-12)
            np.testing.assert_allclose(hi, np.max([b[1] for b in boxes], axis=0), atol=1e-12)


def test_obj_rounding_matches_printf():
    rng = np.random.default_rng(3)
    values = np.concatenate([rng.uniform(-300, 300, 2000), np.arange(-50, 50) / 1e5 + 5e-6,
                             [0.0, -1e-9, 1.234565, 2.5e-6, -2.5e-6]])  # fmt: skip
    for decimals in (4, 5):
        expected = [float(f"{x:.{decimals}f}") for x in values]
        np.testing.assert_array_equal(render.obj_rounded(values, decimals), expected)


@pytest.mark.slow
def test_renderers_made_and_closed_do_not_leak_their_mesh_lists():
    """The warm start makes and closes an env (a renderer) per episode: pybullet keeps the
    lists each renderer hands it, so all renderers share one set."""
    rng = np.random.default_rng(2)
    worlds = [_random_world(rng) for _ in range(3)]

    def lists_after() -> int:
        for w in worlds:
            r = Renderer((36, 64))
            r.load_world(w)
            r.close()
        gc.collect()
        return sum(type(o) is list for o in gc.get_objects())

    before = lists_after()  # the shared set has grown to these worlds' size
    assert lists_after() - before < 100  # a set per renderer: thousands of lists each


def _make_reference() -> None:
    from mavca.atomic import savez_atomic
    from mavca.worlds import make_world

    worlds = {name: make_world(name) for name in REFERENCE_POSES}
    data = {f"{name}/{k}": v for name, w in worlds.items() for k, v in _snapshot(w).items()}
    data.update({f"digest/{k}": np.array(v) for k, v in _reference_digests(worlds).items()})
    savez_atomic(REFERENCE, **data)
    print(f"wrote {REFERENCE} ({REFERENCE.stat().st_size} bytes, {len(data)} arrays)")


if __name__ == "__main__":
    _make_reference()
