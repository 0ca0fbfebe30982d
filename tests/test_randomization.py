"""Domain randomization of the encoder's frames: seeded, exact depth targets at the jittered
pose, nothing held out ever drawn, the open field, the renderer's look options and the
settings' checks."""

import dataclasses
import os

import numpy as np
import pytest

from mavca import paper, raycast
from mavca.collide import Collider
from mavca.pretrain import collect_depth_frames, depth_targets
from mavca.profiles import load_profile, with_changes
from mavca.randomization import (
    RandomizedTeleopEnv,
    draw_episode,
    jitter_image,
    jitter_pose,
    load_settings,
    texture_bank,
    training_world,
)
from mavca.render import DEFAULT_LIGHTING, Lighting, Renderer
from mavca.worlds import barriers, catalog, materials, scenes
from mavca.worlds.primitives import STRUCTURE_LABELS, Primitive, World, rpy_to_matrix

SETTINGS = load_settings()
SMALL = dataclasses.replace(SETTINGS, texture_bank=3)  # a bank of 3 is made in a second
ALLOWED_MATERIALS = set(materials.TRAIN_MATERIALS) | set(scenes.OF_GROUNDS)


def small_profile(**randomize):
    settings = dataclasses.asdict(dataclasses.replace(SMALL, **randomize))
    return with_changes("smoke", pretrain={"randomize": settings, "max_episode_steps": 8})


def test_randomized_frames_are_seeded():
    profile = small_profile(plain_fraction=0.0, open_field_fraction=1.0)  # fields: made fast
    a = collect_depth_frames(profile, 12, seed=1)
    b = collect_depth_frames(profile, 12, seed=1)
    c = collect_depth_frames(profile, 12, seed=2)
    assert a[0].shape == (12, 36, 64, 3) and a[1].shape == (12, 4, 8)
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])
    assert not np.array_equal(a[0], c[0])
    assert a[1].min() >= 0.0 and a[1].max() <= 1.0


def test_off_by_default_in_the_shipped_profiles():
    assert load_profile("cpu").pretrain.randomize is None
    assert load_profile("smoke").pretrain.randomize is None


def test_the_jittered_frame_has_the_depth_of_its_pose():
    """Image and depth of a randomized frame come from one render at the jittered pose: a
    plain re-render there has the same depth, bit for bit, and the ray-cast grid agrees."""
    rng = np.random.default_rng(0)
    with texture_bank(rng, SMALL) as bank:
        episode = draw_episode(rng, dataclasses.replace(SMALL, plain_fraction=0.0), bank)
        env = RandomizedTeleopEnv(SMALL, rng, image_size=(36, 64))
        env.next_episode(episode)
        obs, _ = env.reset(seed=3)
        for _ in range(5):
            obs, *_ = env.step(np.array([0.3, 0.2, -0.1], np.float32))
        position, rotation = env.camera_pose
        assert not np.allclose(position, env.state.p) or not np.allclose(rotation, env.state.R)
        plain = Renderer((36, 64))
        plain.load_world(episode.world)
        image, depth = plain.render(position, rotation, depth=True)
        assert np.array_equal(depth, obs["depth"])
        assert not np.array_equal(image, obs["image"])  # the look differs, the geometry not
        scene, camera = raycast.Scene.from_world(episode.world), raycast.Camera.make((36, 64))
        cells = raycast.cast_cells(scene, camera, position[None], rotation[None], (9, 16), 20.0)
        cast = 1.0 - np.minimum(cells[0], 20.0) / 20.0
        rendered = depth_targets(obs["depth"][None], (9, 16), 20.0)[0]
        assert np.mean(np.abs(cast - rendered) <= 0.05) >= 0.95
        plain.close()
        env.close()


def test_jittered_pose_stays_inside_the_collision_sphere():
    rng = np.random.default_rng(1)
    args = dataclasses.replace(SETTINGS, camera_position_std=0.1, camera_angle_std_deg=3.0)
    p, r = np.array([1.0, 2.0, 3.0]), rpy_to_matrix(0.1, -0.2, 0.3)
    offsets, angles = [], []
    for _ in range(500):
        q, s = jitter_pose(rng, p, r, args)
        offsets.append(np.abs(q - p).max())
        angles.append(np.degrees(np.arccos(np.clip((np.trace(r.T @ s) - 1) / 2, -1, 1))))
        np.testing.assert_allclose(s.T @ s, np.eye(3), atol=1e-12)
    assert max(offsets) <= 0.2 + 1e-12 < paper.MAV_RADIUS
    assert 0.5 < np.median(angles) < 10.0


def test_photometric_jitter_is_seeded_and_keeps_the_frame():
    image = np.random.default_rng(0).integers(0, 256, (36, 64, 3), dtype=np.uint8)
    a = jitter_image(image, np.random.default_rng(5), SETTINGS)
    b = jitter_image(image, np.random.default_rng(5), SETTINGS)
    assert a.dtype == np.uint8 and a.shape == image.shape
    assert np.array_equal(a, b) and not np.array_equal(a, image)
    still = dataclasses.replace(
        SETTINGS, brightness=0.0, contrast=(1.0, 1.0), saturation=(1.0, 1.0), gamma=(1.0, 1.0),
        channel_gain=0.0, pixel_noise_std=(0.0, 0.0), blur_fraction=0.0,
    )  # fmt: skip
    assert np.array_equal(jitter_image(image, np.random.default_rng(5), still), image)


def test_nothing_held_out_is_ever_drawn():
    rng = np.random.default_rng(2)
    heldout_labels = set(catalog.HELDOUT_TYPES) | set(barriers.HELDOUT_KINDS.values())
    heldout_labels.add(scenes.FILLER_HELDOUT)
    with texture_bank(rng, SMALL) as bank:
        assert not set(bank.sources) & set(materials.HELDOUT_MATERIALS)
        assert set(bank.sources) <= set(materials.TRAIN_MATERIALS) | {"procedural"}
        for _ in range(4):
            episode = draw_episode(rng, SMALL, bank)
            used = {p.material for p in episode.world.primitives}
            labels = {p.label for p in episode.world.primitives}
            assert used <= ALLOWED_MATERIALS, used - ALLOWED_MATERIALS
            assert not labels & heldout_labels
            assert set(episode.textures) <= used
            assert set(episode.textures.values()) <= set(bank.paths)


def test_distractors_are_added_past_the_start():
    args = dataclasses.replace(SETTINGS, open_field_fraction=0.0, distractors=(5, 5))
    world = training_world(np.random.default_rng(3), args)
    extra = world.obstacles("distractor")
    assert len(extra) == 5 and world.meta["n_distractors"] == 5
    assert all(p.position[0] >= paper.START_CLEAR_X for p in extra)
    assert {p.material for p in extra} <= set(materials.TRAIN_MATERIALS)


def test_open_field_is_an_open_outdoor_scene():
    world = scenes.open_field(7)
    assert world.fingerprint() == scenes.open_field(7).fingerprint()
    assert world.fingerprint() != scenes.open_field(8).fingerprint()
    assert world.outdoor and world.x_max == scenes.OF_X_MAX
    labels = {p.label for p in world.primitives}
    assert not labels & {"wall", "ceiling", "fence", "floor"}
    objects = {o["type"] for o in world.meta["objects"]}
    assert objects <= set(catalog.TRAIN_TYPES) | {"block", "pillar"}
    assert {"block", "pillar"} & objects and set(catalog.TRAIN_TYPES) & objects
    n = len(world.meta["objects"])
    assert scenes.OF_N_OBJECTS[0] <= n <= scenes.OF_N_OBJECTS[1]
    assert world.meta["n_on_line"] >= 0.3 * n
    assert {p.material for p in world.primitives} <= ALLOWED_MATERIALS
    assert all(p.aabb()[0][0] >= paper.START_CLEAR_X for p in world.primitives
               if p.label not in STRUCTURE_LABELS)  # fmt: skip
    hit, _ = Collider(world, paper.MAV_RADIUS).sweep(np.zeros((1, 3)))
    assert not hit


def test_lighting_and_background_change_the_image_not_the_depth():
    wall = Primitive("box", (5.0, 0.0, 0.0), (0.1, 1.0, 1.0), material="brick")
    world = World("wall", (wall,), ((0, -5, -5), (10, 5, 5)), 10.0)
    r = Renderer((36, 64))
    r.load_world(world)
    base, depth = r.render(np.zeros(3), np.eye(3), depth=True)
    again, _ = r.render(np.zeros(3), np.eye(3), lighting=DEFAULT_LIGHTING)
    assert np.array_equal(base, again)
    dark = Lighting((0.0, 0.0, 1.0), (1.0, 0.5, 0.5), 0.2, 0.3, 0.0)
    lit, lit_depth = r.render(np.zeros(3), np.eye(3), True, dark, (10, 200, 30))
    assert np.array_equal(depth, lit_depth)
    hit = depth < r.far
    assert hit.any() and (~hit).any()
    assert lit[hit].mean() < base[hit].mean()
    assert np.all(lit[~hit] == (10, 200, 30)) and np.all(base[~hit] == (50, 50, 55))


def test_a_texture_override_draws_that_file(tmp_path):
    from PIL import Image

    wall = Primitive("box", (3.0, 0.0, 0.0), (0.1, 5.0, 5.0), material="brick")
    world = World("wall", (wall,), ((0, -5, -5), (10, 5, 5)), 10.0)
    Image.fromarray(np.full((8, 8, 3), (0, 255, 0), np.uint8)).save(tmp_path / "green.png")
    r = Renderer((36, 64))
    r.load_world(world, {"brick": str(tmp_path / "green.png")})
    green, _ = r.render(np.zeros(3), np.eye(3))
    assert green[..., 1].mean() > 5 * max(green[..., 0].mean(), green[..., 2].mean())
    r.load_world(world)  # the same world without the override is drawn anew
    brick, _ = r.render(np.zeros(3), np.eye(3))
    assert brick[..., 0].mean() > brick[..., 1].mean()


@pytest.mark.parametrize(
    "change, match",
    [
        ({"plain_fraction": 1.5}, "plain_fraction must be in"),
        ({"contrast": [1.4, 0.6]}, "contrast must be"),
        ({"camera_position_std": 0.2}, "collision sphere"),
        ({"hue_shift": 0.7}, "hue_shift"),
    ],
)
def test_settings_are_checked(change, match):
    settings = {**dataclasses.asdict(SETTINGS), **change}
    with pytest.raises(ValueError, match=match):
        with_changes("cpu", pretrain={"randomize": settings})


def test_texture_banks_of_ended_processes_are_removed(tmp_path):
    import subprocess
    import sys

    from mavca.randomization import BANK_PREFIX, remove_orphan_banks

    ended = subprocess.Popen([sys.executable, "-c", "pass"])
    ended.wait()
    dead = tmp_path / f"{BANK_PREFIX}{ended.pid}_abc"
    alive = tmp_path / f"{BANK_PREFIX}{os.getpid()}_def"
    other = tmp_path / "mavca_textures_notapid"
    for folder in (dead, alive, other):
        folder.mkdir()
    assert remove_orphan_banks(tmp_path) == [dead]
    assert not dead.exists() and alive.exists() and other.exists()
