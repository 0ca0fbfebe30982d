"""Trial videos: frame count and size of a smoke trial, the camera panel, the map, the writer."""

import imageio.v2 as imageio
import numpy as np
import pytest
from PIL import Image

from mavca import paper, video
from mavca.envs import TeleopEnv
from mavca.worlds import make_world

HOLD = round(video.END_HOLD_S * paper.F_S)


def read_frames(path) -> np.ndarray:
    with imageio.get_reader(path) as reader:
        return np.stack([frame for frame in reader])


@pytest.mark.slow
def test_smoke_trial_video_has_a_frame_per_step(tmp_path):
    """APF-CATF on PG for 8 steps: reset + 8 steps + the held end, at 768x432 (GIF half size)."""
    out, gif = tmp_path / "pg.mp4", tmp_path / "pg.gif"
    summary = video.record_trial(
        "apf", "PG", 3.5, seed=0, out=out, gif=gif, max_steps=8, image_size=(36, 64)
    )
    assert summary["steps"] == 8 and summary["frames"] == 8 + 1 + HOLD
    assert summary["frame_size"] == video.FRAME_SIZE == (432, 768)
    frames = read_frames(out)
    assert frames.shape == (8 + 1 + HOLD, 432, 768, 3)
    with Image.open(gif) as img:  # identical held frames are merged into one longer frame
        assert img.size == (384, 216)
        durations = []
        for k in range(img.n_frames):
            img.seek(k)
            durations.append(img.info["duration"])
    assert durations == [200] * 8 + [200 * (1 + HOLD)]  # real time at f_s = 5 Hz
    # the frames move: the chase view follows the MAV
    assert np.abs(frames[0].astype(int) - frames[8].astype(int)).mean() > 2.0
    assert not list(tmp_path.glob(".*tmp*"))  # no temporary files left


@pytest.mark.slow
def test_camera_panel_is_full_size_whatever_the_policy_sees(tmp_path):
    """The shipped policy sees 36x64; the video's camera panel is the 144x256 camera itself."""
    frames = []
    model, size = video.make_controller("sac")
    assert size != paper.IMAGE_SIZE
    env = video.evaluation.make_env("sac", "PG", 2.0, size)
    composer = video.FrameComposer(env, "sac")
    recorder = video.Recorder(env, composer, frames.append, max_steps=2)
    video.evaluation.fly_trial(recorder, model, seed=4)
    composer.close()
    env.close()
    assert len(frames) == 3
    full = TeleopEnv(scenario="PG", image_size=paper.IMAGE_SIZE, eval_noise=True)
    obs, _ = full.reset(seed=4)
    full.close()
    below_label = slice(20, paper.IMAGE_SIZE[0])
    np.testing.assert_array_equal(frames[0][below_label, :256], obs["image"][below_label])


def test_map_marks_path_and_obstacles():
    world = make_world("PG")
    m = video.TopDownMap(world)
    assert m.base.height == video.MAP_SIZE[0]
    path = np.array([[0.0, 0.0, 0.0], [5.0, 2.0, 0.0], [10.0, 4.0, 0.0]])
    img = m.draw(path, np.array([[0.0, 0, 0], [10.0, 0, 0]]), np.array([2.0, 0, 0]), (255, 0, 0))
    assert img.shape == (*video.MAP_SIZE, 3)
    col, row = (m.px([5.0, 2.0]) - [0, 0])[0].astype(int)
    assert tuple(img[row, col]) == (255, 0, 0)  # the path, in the method's colour
    empty = video.TopDownMap(make_world("empty")).base
    assert len(np.unique(np.asarray(m.base).reshape(-1, 3), axis=0)) > len(
        np.unique(np.asarray(empty).reshape(-1, 3), axis=0)
    )  # PG's obstacles add colours to the bare raster


def test_writer_discards_files_on_error(tmp_path):
    out = tmp_path / "x.mp4"
    with pytest.raises(RuntimeError), video.VideoWriter(out) as writer:
        writer.append(np.zeros((432, 768, 3), np.uint8))
        raise RuntimeError("policy crashed")
    assert not out.exists() and not list(tmp_path.iterdir())
    with pytest.raises(ValueError, match="expected"), video.VideoWriter(out) as writer:
        writer.append(np.zeros((432, 768, 3), np.uint8))
        writer.append(np.zeros((10, 10, 3), np.uint8))


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"method": "ppo"}, "apf"),
        ({"scenario": "TL9"}, "TL1"),
        ({"v_d": -1.0}, "positive"),
        ({"max_steps": 0}, "max_steps"),
    ],
)
def test_bad_arguments(tmp_path, kwargs, match):
    args = {"method": "apf", "scenario": "PG", "v_d": 2.0, "out": tmp_path / "x.mp4", **kwargs}
    with pytest.raises(ValueError, match=match):
        video.record_trial(**args)
