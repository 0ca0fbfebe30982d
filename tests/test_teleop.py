"""Teleoperation: scripted sessions (headless), the steering keys, and every way a session ends."""

import imageio.v2 as imageio
import numpy as np
import pytest

from mavca import paper, teleop, video

SMALL = (36, 64)
HOLD = round(video.END_HOLD_S * paper.F_S)
SCRIPT = """\
# t [s]  command
0.0   2.0 0.0 0.0
3.0   left left      # v_y = +1.0
7.0   space
9.0   2.5 0 0.5
12.0  quit
"""


class Scripted:
    """A stand-in policy: a fixed action, or an exception from step `crash_at` on."""

    def __init__(self, action=(0.0, 0.0, 0.0), crash_at=None, exc=None):
        self.action, self.crash_at, self.calls = np.array(action), crash_at, 0
        self.exc = RuntimeError("boom") if exc is None else exc

    def predict(self, obs, deterministic=True):
        self.calls += 1
        if self.crash_at is not None and self.calls > self.crash_at:
            if isinstance(self.exc, Exception):
                raise self.exc
            return self.exc, None  # a bad action
        return self.action.astype(np.float32), None


@pytest.mark.slow
def test_scripted_session_follows_the_commands_in_the_empty_corridor(tmp_path, capsys):
    """APF-CATF flies the scripted commands: its velocity settles on each one, it drifts left
    while told to, and it stays near the integrated reference; the video has every frame."""
    script = tmp_path / "script.txt"
    script.write_text(SCRIPT)
    out = tmp_path / "session.mp4"
    s = teleop.run_session("apf", "empty", 2.0, 0, script, out, image_size=SMALL)
    assert s.reason == "quit" and s.steps == 60
    assert capsys.readouterr().out.strip().startswith("teleop apf in empty: ended by quit")
    want = {(5, 15): [2.0, 0, 0], (25, 35): [2.0, 1.0, 0], (45, 60): [2.5, 0, 0.5]}
    v = np.diff(s.path, axis=0) / paper.DT
    for (a, b), command in want.items():
        np.testing.assert_array_equal(s.commands[a:b], np.tile(command, (b - a, 1)))
        np.testing.assert_allclose(v[a + 5 : b].mean(axis=0), command, atol=0.35)
    assert s.path[35, 1] - s.path[15, 1] > 3.0  # 4 s at +1 m/s to the left
    np.testing.assert_allclose(s.reference[-1], [0.2 * (45 * 2.0 + 15 * 2.5), 4.0, 1.5])
    assert np.linalg.norm(s.path - s.reference, axis=1).max() < 4.0
    with imageio.get_reader(out) as reader:
        assert sum(1 for _ in reader) == 60 + 1 + HOLD == s.frames


@pytest.mark.slow
def test_collision_ends_the_session_cleanly(tmp_path, capsys):
    out = tmp_path / "crash.mp4"
    s = teleop.run_session(
        "sac", "empty", 2.0, 0, [], out, image_size=SMALL, controller=Scripted([0, 1, 0])
    )
    assert s.reason == "collision" and 10 < s.steps < 20  # y = t^3 / 3 reaches the wall
    assert out.exists() and s.frames == s.steps + 1 + HOLD
    assert "ended by collision" in capsys.readouterr().out


@pytest.mark.parametrize(
    "exc, match",
    [(RuntimeError("boom"), "RuntimeError: boom"), (np.array([np.nan, 0, 0]), "finite")],
)
@pytest.mark.slow
def test_policy_crash_ends_the_session_cleanly(tmp_path, capsys, exc, match):
    s = teleop.run_session(
        "sac", "empty", 2.0, 0, [], image_size=SMALL, controller=Scripted(crash_at=3, exc=exc)
    )
    assert s.reason.startswith("policy error") and match in s.reason and s.steps == 3
    assert "ended by policy error" in capsys.readouterr().out


def test_time_limit_and_script_keys():
    events = teleop.parse_script("0 faster faster\n0.4 right\n")
    s = teleop.run_session(
        "sac", "empty", 2.0, 0, events, image_size=SMALL, max_seconds=1.0, controller=Scripted()
    )
    assert s.reason == "the time limit" and s.steps == 5
    np.testing.assert_array_equal(s.commands[:2], [[3.0, 0, 0]] * 2)
    np.testing.assert_array_equal(s.commands[2:], [[3.0, -0.5, 0]] * 3)


def test_steering_stays_within_the_command_bounds():
    st = teleop.Steering(forward=2.0)
    for key in ["left"] * 5 + ["up"] * 5 + ["faster"] * 5:
        st.press(key)
    np.testing.assert_array_equal(st.command, [3.5, 1.5, 1.0])
    for key in ["right"] * 9 + ["down"] * 9 + ["slower"] * 9:
        st.press(key)
    np.testing.assert_array_equal(st.command, [0.5, -1.5, -1.0])
    st.press("space")
    np.testing.assert_array_equal(st.command, [0.5, 0.0, 0.0])


@pytest.mark.parametrize(
    "text, match",
    [
        ("0 2.0\n2 5.0 0 0\n", "script:2"),  # too fast
        ("0 2.0 0 0\nbad 2.0\n", "script:2"),
        ("3 2.0\n1 2.0\n", "script:2"),  # time goes back
        ("0 jump\n", "unknown key"),
        ("0 2.0 1.0\n", "v_x"),  # two components
        ("1.0\n", "script:1"),  # no command
    ],
)
def test_bad_scripts(text, match):
    with pytest.raises(ValueError, match=match):
        teleop.parse_script(text)


def test_bad_session_arguments(tmp_path):
    with pytest.raises(ValueError, match="not a file"):
        teleop.run_session("apf", "empty", script=tmp_path / "missing.txt")
    with pytest.raises(ValueError, match="TL1"):
        teleop.run_session("apf", "TL9", script=[])
    with pytest.raises(ValueError, match="apf"):
        teleop.run_session("ppo", "empty", script=[])
