"""Live teleoperation: you steer with the keyboard, the assistant (SAC or APF-CATF) flies it.

    python -m mavca.teleop --method sac|apf|apf_est --scenario TL1 [--speed 2.0] [--seed 0]
        [--policy PATH] [--video session.mp4] [--gif session.gif] [--script FILE]
        [--max-seconds S]

This is the paper's setting: the operator only sends a velocity command, and the assistant
follows it while it avoids what is in the way. A pygame window shows the MAV camera, a chase
view and the top-down map (the frames of `mavca.video`) at f_s = 5 Hz, in real time.

Keys (each press changes the command by one step; `TeleopEnv.command` bounds apply):

    Left / Right   shift the commanded direction left / right   (v_y += / -= 0.5 m/s, |v_y| <= 1.5)
    Up / Down      shift it up / down                           (v_z += / -= 0.5 m/s, |v_z| <= 1.0)
    W / S          faster / slower                              (v_x += / -= 0.5 m/s, 0.5..3.5)
    Space          straight ahead again                         (v_y = v_z = 0)
    Q / Esc        quit

`--script FILE` replays timed commands instead of the keyboard, headless (SDL's dummy video
driver) and as fast as the machine goes; with `--video` it records the session. Each line of
the file is a time in seconds and then either a velocity (`v_x` or `v_x v_y v_z`) or key names:

    # t [s]   command
    0.0       2.0 0.0 0.0
    4.0       left left        # v_y = +1.0
    8.0       space
    12.0      quit

A session ends on quit (or Ctrl-C), a collision, |e_p| > 25 m, the end of the line,
`--max-seconds`, or an exception in the policy; every end closes the window and the video
cleanly and prints one summary line.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from mavca import cli, evaluation, paper, video
from mavca.envs import COMMAND_FORWARD_MAX, COMMAND_LATERAL_MAX, COMMAND_VERTICAL_MAX, check_command

SPEED_STEP = 0.5  # m/s per W / S press
SHIFT_STEP = 0.5  # m/s per arrow press
FORWARD_MIN = 0.5  # slowest forward command the keys give [m/s]
KEYS = ("left", "right", "up", "down", "faster", "slower", "space", "quit")
KEY_ALIASES = {"w": "faster", "s": "slower", "centre": "space", "center": "space", "q": "quit"}
CAPTION = "mavca teleop: arrows steer, W/S speed, Space straight, Q quit"


# --- Steering --------------------------------------------------------------------------------
@dataclass
class Steering:
    """The operator's command, changed by key presses within the env's command bounds."""

    forward: float
    lateral: float = 0.0
    vertical: float = 0.0

    def press(self, key: str) -> None:
        key = check_key(key)
        if key == "left":
            self.lateral = min(self.lateral + SHIFT_STEP, COMMAND_LATERAL_MAX)
        elif key == "right":
            self.lateral = max(self.lateral - SHIFT_STEP, -COMMAND_LATERAL_MAX)
        elif key == "up":
            self.vertical = min(self.vertical + SHIFT_STEP, COMMAND_VERTICAL_MAX)
        elif key == "down":
            self.vertical = max(self.vertical - SHIFT_STEP, -COMMAND_VERTICAL_MAX)
        elif key == "faster":
            self.forward = min(self.forward + SPEED_STEP, COMMAND_FORWARD_MAX)
        elif key == "slower":
            self.forward = max(self.forward - SPEED_STEP, FORWARD_MIN)
        elif key == "space":
            self.lateral = self.vertical = 0.0

    def set(self, v: np.ndarray) -> None:
        self.forward, self.lateral, self.vertical = (float(c) for c in check_command(v))

    @property
    def command(self) -> np.ndarray:
        return np.array([self.forward, self.lateral, self.vertical])


def check_key(key: str) -> str:
    name = KEY_ALIASES.get(str(key).lower(), str(key).lower())
    if name not in KEYS:
        raise ValueError(f"unknown key {key!r}; valid: {KEYS} (aliases {sorted(KEY_ALIASES)})")
    return name


# --- Scripts ---------------------------------------------------------------------------------
@dataclass(frozen=True)
class ScriptEvent:
    """At step `step` (the first with t_i >= the line's time): a velocity or key presses."""

    step: int
    velocity: np.ndarray | None = None
    keys: tuple[str, ...] = ()


def parse_script(text: str, source: str = "script") -> list[ScriptEvent]:
    """Timed commands, one a line (see the module docstring); ValueError names the line."""
    events, last_t = [], 0.0
    for n, raw in enumerate(text.splitlines(), 1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        head, *rest = line.split()
        try:
            t = float(head)
            if not math.isfinite(t) or t < last_t or not rest:
                raise ValueError("a time >= the previous one, then a command")
            step = math.ceil(t * paper.F_S - 1e-9)
            try:
                numbers = [float(tok) for tok in rest]
            except ValueError:
                events.append(ScriptEvent(step, keys=tuple(check_key(k) for k in rest)))
            else:
                v = check_command(numbers[0] if len(numbers) == 1 else np.array(numbers))
                events.append(ScriptEvent(step, velocity=v))
        except ValueError as exc:
            raise ValueError(f"{source}:{n}: {raw.strip()!r}: {exc}") from None
        last_t = t
    return events


# --- A session -------------------------------------------------------------------------------
class Quit(Exception):
    """The operator (or the script, or the time limit) ended the session."""


class PolicyError(Exception):
    """The controller raised, or returned something that is not a finite (3,) action."""


class _Guarded:
    """Passes a controller through, turning its failures into PolicyError."""

    def __init__(self, controller: Any) -> None:
        self._controller = controller

    def __getattr__(self, name: str) -> Any:
        attr = getattr(self._controller, name)
        if name not in ("act", "predict"):
            return attr

        def call(*args, **kwargs):
            try:
                out = attr(*args, **kwargs)
            except Exception as exc:
                raise PolicyError(f"{type(exc).__name__}: {exc}") from exc
            action = np.asarray(out[0] if name == "predict" else out, dtype=float)
            if action.shape != (3,) or not np.all(np.isfinite(action)):
                raise PolicyError(f"not a finite action of shape (3,): {action!r}")
            return out

        return call


@dataclass
class Summary:
    """How a session went; `line()` is what the command prints."""

    method: str
    scenario: str
    reason: str
    steps: int
    path: np.ndarray
    reference: np.ndarray
    commands: np.ndarray
    video: str | None = None
    frames: int = 0
    extra: dict = field(default_factory=dict)

    @property
    def t(self) -> float:
        return self.steps * paper.DT

    def line(self) -> str:
        e_p = np.linalg.norm(self.path - self.reference, axis=1)
        text = (
            f"teleop {self.method} in {self.scenario}: ended by {self.reason} after "
            f"{self.t:.1f} s ({self.steps} steps); x {self.path[-1, 0]:.1f} m, "
            f"|e_p| mean {e_p.mean():.2f} m, max {e_p.max():.2f} m"
        )
        return text + (f"; video {self.video} ({self.frames} frames)" if self.video else "")


class _Window:
    """The pygame window (SDL's dummy driver when headless)."""

    def __init__(self, headless: bool) -> None:
        if headless:
            os.environ["SDL_VIDEODRIVER"] = "dummy"
        os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
        import pygame

        self.pg = pygame
        pygame.display.init()
        pygame.display.set_caption(CAPTION)
        self.screen = pygame.display.set_mode((video.FRAME_SIZE[1], video.FRAME_SIZE[0]))

    def keys(self) -> list[str]:
        """Key presses since the last call ("quit" for the window's close button)."""
        pg, out = self.pg, []
        names = {
            pg.K_LEFT: "left", pg.K_RIGHT: "right", pg.K_UP: "up", pg.K_DOWN: "down",
            pg.K_w: "faster", pg.K_s: "slower", pg.K_SPACE: "space",
            pg.K_q: "quit", pg.K_ESCAPE: "quit",
        }  # fmt: skip
        for event in pg.event.get():
            if event.type == pg.QUIT:
                out.append("quit")
            elif event.type == pg.KEYDOWN and event.key in names:
                out.append(names[event.key])
        return out

    def show(self, frame: np.ndarray) -> None:
        surface = self.pg.surfarray.make_surface(np.swapaxes(frame, 0, 1))
        self.screen.blit(surface, (0, 0))
        self.pg.display.flip()

    def close(self) -> None:
        self.pg.display.quit()


def run_session(
    method: str = "sac",
    scenario: str = "empty",
    v_d: float = paper.V_D_TRAIN,
    seed: int = 0,
    script: str | Path | list[ScriptEvent] | None = None,
    video_path: str | Path | None = None,
    policy: Any = None,
    image_size: tuple[int, int] | None = None,
    max_seconds: float | None = None,
    controller: Any = None,
    gif_path: str | Path | None = None,
) -> Summary:
    """One teleoperation session; returns its Summary (also printed as one line).

    Without `script` the keyboard steers in real time; with it the session replays the script
    headless, as fast as it can. `video_path` / `gif_path` record it (MP4 / half-size GIF).
    `controller` replaces the method's (tests).
    """
    scenario = evaluation.check_scenario(scenario)
    v_d = evaluation.check_speed(v_d)
    events = _events(script)
    if controller is None:
        controller, size = video.make_controller(method, policy, image_size)
    else:
        evaluation.check_method(method)
        size = tuple(image_size) if image_size is not None else paper.IMAGE_SIZE
    max_steps = None if max_seconds is None else math.ceil(max_seconds * paper.F_S - 1e-9)
    env = evaluation.make_env(method, scenario, v_d, size)
    composer = video.FrameComposer(env, method, f"{scenario}  teleop  seed {seed}")
    window = _Window(headless=events is not None)
    recording = video_path is not None or gif_path is not None
    writer = video.VideoWriter(video_path, gif_path) if recording else None
    steering = Steering(forward=v_d)
    pending = list(events or [])
    commands: list[np.ndarray] = []
    clock = time.perf_counter()

    def before_step(inner) -> None:
        nonlocal clock
        i = inner.unwrapped.i
        if max_steps is not None and i >= max_steps:
            raise Quit("the time limit")
        presses = window.keys()
        while pending and pending[0].step <= i:
            event = pending.pop(0)
            if event.velocity is not None:
                steering.set(event.velocity)
            presses += list(event.keys)
        for key in presses:
            if key == "quit":
                raise Quit("quit")
            steering.press(key)
        commands.append(inner.unwrapped.command(steering.command))
        if events is None:  # real time: one step per control period
            clock += paper.DT
            time.sleep(max(0.0, clock - time.perf_counter()))

    def on_frame(frame: np.ndarray) -> None:
        window.show(frame)
        if writer is not None:
            writer.append(frame)

    recorder = video.Recorder(env, composer, on_frame, before_step)
    reason, ok = None, False
    try:
        with evaluation._one_torch_thread():
            try:
                evaluation.fly_trial(recorder, _Guarded(controller), seed)
                reason = video.ending(recorder.last_info, recorder.truncated).lower()
            except Quit as exc:
                reason = str(exc)
            except KeyboardInterrupt:
                reason = "Ctrl-C"
            except PolicyError as exc:
                reason = f"policy error ({exc})"
        ok = True
    finally:
        if writer is not None:
            if ok and recorder.last_frame is not None:
                for _ in range(round(video.END_HOLD_S * paper.F_S)):
                    writer.append(recorder.last_frame)
            writer.close(ok=ok)
        window.close()
        composer.close()
        env.close()
    summary = Summary(
        method,
        scenario,
        reason,
        int(recorder.last_info["step"]),
        np.array(recorder.track.path),
        np.array(recorder.track.reference),
        np.array(commands).reshape(-1, 3),
        str(video_path or gif_path) if recording else None,
        writer.n_frames if writer is not None else 0,
    )
    print(summary.line(), flush=True)
    return summary


def _events(script: str | Path | list[ScriptEvent] | None) -> list[ScriptEvent] | None:
    if script is None or isinstance(script, list):
        return script
    path = Path(script)
    if not path.is_file():
        raise ValueError(f"script {str(path)!r} is not a file")
    return parse_script(path.read_text(), str(path))


def main(argv: list[str] | None = None) -> Summary:
    parser = argparse.ArgumentParser(
        prog="python -m mavca.teleop",
        description="Steer the MAV with the keyboard; the assistant avoids the obstacles.",
        epilog=CAPTION,
    )
    parser.add_argument("--method", default="sac", help=f"one of {evaluation.METHODS}")
    parser.add_argument("--scenario", default="empty", help="TL1..TL4, TU1..TU4, FP, PG, empty")
    parser.add_argument("--speed", type=float, default=paper.V_D_TRAIN, help="initial v_x")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--policy", default=None, help=f"SB3 model (default {video.DEFAULT_POLICY})"
    )
    parser.add_argument("--video", default=None, help="record the session as MP4")
    parser.add_argument("--gif", default=None, help="record the session as a half-size GIF")
    parser.add_argument("--script", default=None, help="timed commands instead of the keyboard")
    parser.add_argument("--max-seconds", type=float, default=None)
    cli.add_debug_flag(parser)
    args = parser.parse_args(argv)
    return run_session(
        args.method,
        args.scenario,
        args.speed,
        args.seed,
        args.script,
        args.video,
        args.policy,
        max_seconds=args.max_seconds,
        gif_path=args.gif,
    )


if __name__ == "__main__":
    sys.exit(cli.run(main, sys.argv[1:], "mavca.teleop"))
