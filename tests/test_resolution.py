"""mavca.resolution: the encoder's image-size variants, area downsampling, and views of one
flight at several sizes that repeat the env's own frame at its size."""

import dataclasses

import numpy as np
import pytest
import torch as th

from mavca import perception, pretrain, randomization, resolution
from mavca.profiles import with_changes


def test_each_doubling_turns_one_more_stride_one_layer_into_stride_two():
    assert resolution.variant_strides((2, 2, 1, 1), 0) == (2, 2, 1, 1)
    assert resolution.variant_strides((2, 2, 1, 1), 1) == (2, 2, 2, 1)
    assert resolution.variant_strides((2, 2, 1, 1), 2) == (2, 2, 2, 2)
    with pytest.raises(ValueError, match="allow 0 to 2 doublings"):
        resolution.variant_strides((2, 2, 1, 1), 3)


def test_every_variant_of_the_cpu_encoder_ends_on_the_same_feature_map_and_weights():
    assert resolution.variant_sizes("cpu") == ((36, 64), (72, 128), (144, 256))
    shapes = []
    for size in resolution.variant_sizes("cpu"):
        encoder = pretrain.build_encoder(resolution.variant_profile("cpu", size))
        assert encoder.image_hw == size
        assert encoder.convs(th.zeros(1, 3, *size)).shape == (1, 64, 9, 16)
        shapes.append([p.shape for p in encoder.parameters()])
    assert shapes[0] == shapes[1] == shapes[2]


def test_a_size_without_a_variant_is_a_value_error_naming_the_valid_ones():
    with pytest.raises(ValueError, match="valid: 36x64, 72x128, 144x256"):
        resolution.variant_profile("cpu", (48, 64))


def test_area_downsampling_averages_blocks_and_rounds_halves_up():
    images = np.zeros((1, 4, 4, 3), np.uint8)
    images[0, :2, :2] = [[0], [1]]  # block (0, 0): 0, 0, 1, 1 -> 0.5 -> 1
    images[0, 2:, 2:] = 255
    out = resolution.area_downsample(images, (2, 2))
    assert out.dtype == np.uint8 and out.shape == (1, 2, 2, 3)
    assert out[0, :, :, 0].tolist() == [[1, 0], [0, 255]]
    with pytest.raises(ValueError, match="not one integer factor"):
        resolution.area_downsample(images, (2, 3))


def test_a_groups_views_repeat_the_benchmarks_own_frames_at_its_size():
    args = ("FP", 3, 1, (18, 32))
    own = perception.collect_group("FP", "perturbed", 3, 1, (18, 32), (9, 16), 1, 5)
    views = resolution.collect_group_views(
        *args, [(18, 32), (36, 64)], (9, 16), seed=1, steps_per_scene=5
    )
    assert np.array_equal(views["views"][(18, 32)], own["image"])
    assert np.array_equal(views["true_own"], own["true"])
    assert views["views"][(36, 64)].shape == (3, 36, 64, 3) and views["true"].shape == (3, 9, 16)


def test_randomized_views_repeat_the_pretrain_frames_at_the_profiles_size():
    settings = dataclasses.asdict(randomization.load_settings())
    settings.update(plain_fraction=0.0, photometric_fraction=1.0, texture_bank=4)
    changes = {"randomize": settings, "max_episode_steps": 3}
    profile = with_changes("cpu", env={"image_size": [18, 32]}, pretrain=changes)
    images, targets = pretrain.collect_depth_frames(profile, 4, seed=2)
    views, fine = resolution.collect_view_frames(profile, [(18, 32), (36, 64)], 4, seed=2)
    assert np.array_equal(views[(18, 32)], images)
    assert views[(36, 64)].shape == (4, 36, 64, 3) and fine.shape == targets.shape
    alone, same = resolution.collect_view_frames(profile, [(18, 32)], 4, seed=2)
    assert np.array_equal(alone[(18, 32)], images) and np.array_equal(same, targets)
