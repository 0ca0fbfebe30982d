"""Trial videos: watch one flight of a method in a scenario, frame by frame at f_s = 5 Hz.

    python -m mavca.video --method sac --scenario TL1 --speed 2.0 --seed 0 --out trial.mp4 \
        [--gif trial.gif] [--policy data/models/cpu/policy.zip] [--max-steps N]

Each frame (768x432) shows, side by side, the MAV camera at the paper's full 256x144 (rendered
for display by a second renderer when the policy sees a smaller image; the policy keeps its own
input), a chase view from behind and above with the MAV marked, and under them a top-down map
with the obstacles, the requested trajectory, the path so far and the MAV; a text panel gives
t, the speed, |e_p|, the command and the method. The trial is the evaluation's own
(`mavca.evaluation.fly_trial`, same env and seed), so a video shows exactly a trial of Table I.

Display views are rendered here, never by the env: its step renders only what it returns.
`teleop` reuses the frame composer and the writer.

>>> summary = record_trial("apf", "PG", 3.5, seed=0, out="pg.mp4")
"""

from __future__ import annotations

import argparse
import contextlib
import math
import sys
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from PIL import Image, ImageDraw, ImageFont

from mavca import cli, evaluation, paper
from mavca.atomic import atomic_path
from mavca.camera import camera_intrinsics
from mavca.plotting import outline
from mavca.render import Renderer
from mavca.worlds import World, materials
from mavca.worlds.primitives import STRUCTURE_LABELS

ROOT = Path(__file__).resolve().parent.parent
DEFAULT_POLICY = ROOT / "data" / "models" / "cpu" / "policy.zip"
METHOD_LABELS = {"sac": "SAC (ours)", "apf": "APF-CATF", "apf_est": "APF-CATF (est. depth)"}
# Fig. 5's orange and purple; matplotlib's green for APF-CATF on estimated depth
METHOD_RGB = {"sac": (255, 127, 14), "apf": (148, 103, 189), "apf_est": (44, 160, 44)}

CAMERA_SIZE = paper.IMAGE_SIZE  # (144, 256): the MAV camera as the paper renders it
CHASE_SIZE = (288, 512)
MAP_SIZE = (144, 768)
FRAME_SIZE = (CHASE_SIZE[0] + MAP_SIZE[0], CAMERA_SIZE[1] + CHASE_SIZE[1])  # (432, 768)
CHASE_BACK, CHASE_UP, CHASE_AHEAD, CHASE_FOV = 6.0, 2.5, 4.0, 60.0  # TeleopEnv.render_chase's
MAP_MARGIN = 0.8  # beyond the world's y bounds, so side walls show [m]
MAP_AHEAD_S = 30.0  # the current command is drawn this far ahead [s]
END_HOLD_S = 1.0  # the last frame is held this long, so the end can be read
MAP_BACKGROUND = {False: (228, 228, 224), True: (206, 224, 196)}  # indoor floor, outdoor ground


# --- Top-down map -------------------------------------------------------------------------
class TopDownMap:
    """The world seen from above, rasterized once; each frame draws the lines on a crop of it.

    y extent of the world fills the map's height; along x the map scrolls with the MAV when the
    world is longer than the map is wide. x to the right, y up.
    """

    def __init__(self, world: World, size: tuple[int, int] = MAP_SIZE) -> None:
        (x0, y0, _), (x1, y1, _) = world.bounds
        y0, y1 = y0 - MAP_MARGIN, y1 + MAP_MARGIN
        self.size = size
        self.x0, self.y1 = x0, y1
        self.scale = size[0] / (y1 - y0)  # px per m
        width = max(size[1], math.ceil((x1 - x0) * self.scale))
        self.pad = (width - math.ceil((x1 - x0) * self.scale)) // 2
        base = Image.new("RGB", (width, size[0]), MAP_BACKGROUND[bool(world.outdoor)])
        draw = ImageDraw.Draw(base)
        prims = [p for p in world.primitives if p.label not in ("floor", "ceiling", "ground")]
        structure = [p for p in prims if p.label in STRUCTURE_LABELS]
        objects = sorted(
            (p for p in prims if p.label not in STRUCTURE_LABELS), key=lambda p: p.aabb()[1][2]
        )
        for prim in structure:
            draw.polygon(self._poly(outline(prim, (0, 1))), fill=(150, 150, 150))
        for prim in objects:
            rgb = tuple(int(255 * c) for c in materials.mean_color(prim.material))
            draw.polygon(self._poly(outline(prim, (0, 1))), fill=rgb, outline=(40, 40, 40))
        self.base = base

    def px(self, xy: np.ndarray) -> np.ndarray:
        """World (x, y) -> map pixel (column, row), in the full raster."""
        xy = np.atleast_2d(np.asarray(xy, float))[:, :2]
        return np.stack(
            [self.pad + (xy[:, 0] - self.x0) * self.scale, (self.y1 - xy[:, 1]) * self.scale], 1
        )

    def _poly(self, xy: np.ndarray) -> list[tuple[float, float]]:
        return [tuple(q) for q in self.px(xy)]

    def draw(
        self,
        path: np.ndarray,
        reference: np.ndarray,
        v_d: np.ndarray,
        color: tuple[int, int, int],
        hit: np.ndarray | None = None,
    ) -> np.ndarray:
        """The map (H, W, 3) uint8 around the MAV: requested trajectory so far (thin, dark) and
        ahead along the current command (thin, grey), the path flown (colour), the MAV, a cross
        where it collided."""
        h, w = self.size
        mav = self.px(path[-1])[0]
        left = int(np.clip(mav[0] - 0.3 * w, 0, self.base.width - w))
        img = self.base.crop((left, 0, left + w, h))
        draw = ImageDraw.Draw(img)
        shift = np.array([left, 0.0])

        def line(points: np.ndarray, fill, width: int) -> None:
            pts = self.px(points) - shift
            if len(pts) > 1:
                draw.line([tuple(q) for q in pts], fill=fill, width=width)

        ahead = np.stack([reference[-1], reference[-1] + np.asarray(v_d) * MAP_AHEAD_S])
        line(ahead, (120, 120, 120), 1)
        line(reference, (20, 20, 20), 1)
        line(path, color, 3)
        cx, cy = mav - shift
        r = max(3.0, paper.MAV_RADIUS * self.scale)
        draw.ellipse((cx - r, cy - r, cx + r, cy + r), fill=color, outline=(0, 0, 0))
        if hit is not None and np.all(np.isfinite(hit)):
            hx, hy = self.px(hit)[0] - shift
            for sx in (-1, 1):
                draw.line((hx - 6, hy - 6 * sx, hx + 6, hy + 6 * sx), fill=(220, 0, 0), width=3)
        return np.asarray(img)


# --- Frames --------------------------------------------------------------------------------
@dataclass
class Track:
    """What a frame needs from the flight so far (one row per control step)."""

    path: list[np.ndarray] = field(default_factory=list)
    reference: list[np.ndarray] = field(default_factory=list)


def _font(size: int) -> ImageFont.ImageFont:
    return ImageFont.load_default(size=size)


def _chase_marker(draw: ImageDraw.ImageDraw, p: np.ndarray, rotation: np.ndarray) -> None:
    """The MAV drawn into the chase view: the view has no MAV body (the camera sits inside it),
    so its arms and rotors are projected where TeleopEnv.render_chase puts it."""
    eye = p + np.array([-CHASE_BACK, 0.0, CHASE_UP])
    forward = p + np.array([CHASE_AHEAD, 0.0, 0.0]) - eye
    forward /= np.linalg.norm(forward)
    left = np.cross([0.0, 0.0, 1.0], forward)
    left /= np.linalg.norm(left)
    up = np.cross(forward, left)
    fx, fy, cx, cy = camera_intrinsics(CHASE_SIZE, CHASE_FOV)

    def project(q: np.ndarray) -> tuple[float, float]:
        d = q - eye
        depth = d @ forward
        return cx - fx * (d @ left) / depth, cy - fy * (d @ up) / depth

    arm = 0.3
    tips = [p + rotation @ np.array([sx * arm, sy * arm, 0.0]) for sx, sy in ((1, 1), (1, -1))]
    tips += [2 * p - t for t in tips]
    centre = project(p)
    for tip in tips:
        draw.line((centre, project(tip)), fill=(30, 30, 30), width=3)
    for tip in tips:
        u, v = project(tip)
        r = 0.12 * fx / ((tip - eye) @ forward)
        draw.ellipse((u - r, v - r, u + r, v + r), outline=(20, 20, 20), fill=(200, 40, 40))


class FrameComposer:
    """Composes the display frame of an env's current state (see the module docstring).

    The MAV camera comes from the observation when the env renders at 144x256, else from a
    display renderer of its own; the chase view from `TeleopEnv.render_chase`.
    """

    def __init__(self, env: gym.Env, method: str, title: str = "") -> None:
        self.env = env.unwrapped
        self.method = method
        self.title = title
        self.color = METHOD_RGB.get(method, (255, 127, 14))
        self._camera: Renderer | None = None
        self._map: TopDownMap | None = None
        self._world: World | None = None
        self._font, self._small = _font(15), _font(12)

    def _views_for(self, world: World) -> None:
        if world is self._world:
            return
        self._map = TopDownMap(world)
        if tuple(self.env.image_size) != CAMERA_SIZE:
            if self._camera is None:
                self._camera = Renderer(CAMERA_SIZE, body_fixed=self.env.body_fixed_camera)
            self._camera.load_world(world)
        self._world = world

    def camera(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        """The MAV camera at 144x256, whatever the policy's input size."""
        if self._camera is None:
            return obs["image"]
        s = self.env.state
        return self._camera.render(s.p, s.R)[0]

    def frame(self, obs: dict, info: dict, track: Track, status: str = "") -> np.ndarray:
        """One frame (432, 768, 3) uint8 of the env's current state."""
        self._views_for(self.env.world)
        s = self.env.state
        view = self.env.render_chase(image_size=CHASE_SIZE, back=CHASE_BACK, up=CHASE_UP)
        chase = Image.fromarray(view)
        _chase_marker(ImageDraw.Draw(chase), s.p, s.R)
        hit = info.get("collision_point")
        top = self._map.draw(
            np.array(track.path), np.array(track.reference), info["v_d"], self.color, hit
        )
        out = Image.new("RGB", (FRAME_SIZE[1], FRAME_SIZE[0]), (24, 24, 28))
        out.paste(Image.fromarray(self.camera(obs)), (0, 0))
        out.paste(chase, (CAMERA_SIZE[1], 0))
        out.paste(Image.fromarray(top), (0, CHASE_SIZE[0]))
        self._text(ImageDraw.Draw(out), info, status)
        return np.asarray(out)

    def _text(self, draw: ImageDraw.ImageDraw, info: dict, status: str) -> None:
        e_p = float(np.linalg.norm(info["position"] - info["reference"]))
        v = info["velocity"]
        lines = [
            (METHOD_LABELS.get(self.method, self.method), self.color, self._font),
            (self.title, (230, 230, 230), self._small),
            (f"t      {info['t']:6.1f} s", (240, 240, 240), self._font),
            (f"|v|    {np.linalg.norm(v):6.2f} m/s", (240, 240, 240), self._font),
            (f"|e_p|  {e_p:6.2f} m", (240, 240, 240), self._font),
            ("v_d  " + " ".join(f"{c:+.1f}" for c in info["v_d"]), (200, 200, 200), self._small),
            (
                "p    " + " ".join(f"{c:+.1f}" for c in info["position"]),
                (200, 200, 200),
                self._small,
            ),
        ]
        y = CAMERA_SIZE[0] + 4
        for text, fill, font in lines:
            draw.text((8, y), text, fill=fill, font=font)
            y += font.size + 3
        if status:
            draw.text((8, y), status, fill=(255, 90, 80), font=self._font)
        draw.text((CAMERA_SIZE[1] + 6, 4), "chase view", fill=(255, 255, 255), font=self._small)
        draw.text((4, 2), "MAV camera", fill=(255, 255, 255), font=self._small)

    def close(self) -> None:
        if self._camera is not None:
            self._camera.close()
            self._camera = None


def ending(info: dict, truncated: bool) -> str:
    """How an episode ended, in words ("" while it goes on)."""
    if info.get("collision"):
        return "COLLISION"
    if info.get("deviation_exceeded"):
        return f"|e_p| > {paper.E_P_MAX:g} m"
    return "end of the line" if truncated else ""


# --- Writing -------------------------------------------------------------------------------
class VideoWriter:
    """MP4 (H.264 from the ffmpeg that imageio-ffmpeg ships) and/or GIF, written atomically:
    frames stream into temporary files that replace the targets only when `close(ok=True)`.

    The GIF is scaled by `gif_scale` (README-sized) and kept in memory until it is written.
    """

    def __init__(
        self,
        mp4: str | Path | None = None,
        gif: str | Path | None = None,
        fps: float = paper.F_S,
        gif_scale: float = 0.5,
    ) -> None:
        if mp4 is None and gif is None:
            raise ValueError("VideoWriter needs an mp4 and/or a gif path")
        if not 0.0 < gif_scale <= 1.0:
            raise ValueError(f"gif_scale must be in (0, 1], got {gif_scale}")
        self.fps, self.gif_scale, self.gif_path = float(fps), gif_scale, gif
        self.n_frames = 0
        self.frame_size: tuple[int, int] | None = None
        self._stack = contextlib.ExitStack()
        self._mp4 = None
        self._gif_frames: list[Image.Image] = []
        if mp4 is not None:
            import imageio.v2 as imageio

            tmp = self._stack.enter_context(atomic_path(mp4))
            self._mp4 = imageio.get_writer(
                tmp,
                format="FFMPEG",
                mode="I",
                fps=self.fps,
                codec="libx264",
                pixelformat="yuv420p",
                quality=3.5,  # crf 33: ~6 kB a frame at 768x432, text still sharp
                macro_block_size=16,
                ffmpeg_log_level="error",
            )

    def append(self, frame: np.ndarray) -> None:
        if self.frame_size is None:
            self.frame_size = frame.shape[:2]
        elif frame.shape[:2] != self.frame_size:
            raise ValueError(f"frame of shape {frame.shape}, expected {self.frame_size}")
        if self._mp4 is not None:
            self._mp4.append_data(frame)
        if self.gif_path is not None:
            img = Image.fromarray(frame)
            if self.gif_scale < 1.0:
                size = (round(img.width * self.gif_scale), round(img.height * self.gif_scale))
                img = img.resize(size, Image.Resampling.LANCZOS)
            self._gif_frames.append(img.quantize(colors=192, method=Image.Quantize.MEDIANCUT))
        self.n_frames += 1

    def close(self, ok: bool = True) -> None:
        """Finish the files; `ok=False` discards them (the targets stay as they were)."""
        try:
            if self._mp4 is not None:
                self._mp4.close()
                self._mp4 = None
            if ok and self.gif_path is not None and self._gif_frames:
                with atomic_path(self.gif_path) as tmp:
                    first, *rest = self._gif_frames
                    duration = round(1000.0 / self.fps)
                    first.save(
                        tmp,
                        format="GIF",
                        save_all=True,
                        append_images=rest,
                        duration=duration,
                        loop=0,
                        optimize=True,
                    )
        except BaseException:
            ok = False
            raise
        finally:
            self._gif_frames = []
            if ok:
                self._stack.close()
            else:
                self._stack.__exit__(RuntimeError, RuntimeError("discarded"), None)

    def __enter__(self) -> VideoWriter:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        self.close(ok=exc_type is None)


# --- Recording a flight --------------------------------------------------------------------
class Recorder(gym.Wrapper):
    """Wraps an env so that every reset and step also composes a display frame.

    `before_step(env)` runs before each step (teleop: read the keys, send the command; it may
    raise to end the session); `on_frame(frame)` receives each frame; `max_steps` truncates
    the episode early (smoke videos). The env itself renders nothing more than before.
    """

    def __init__(
        self,
        env: gym.Env,
        composer: FrameComposer | None,
        on_frame: Callable[[np.ndarray], None] | None = None,
        before_step: Callable[[gym.Env], None] | None = None,
        max_steps: int | None = None,
    ) -> None:
        super().__init__(env)
        self.composer, self.on_frame, self.before_step = composer, on_frame, before_step
        self.max_steps = max_steps
        self.track = Track()
        self.last_info: dict[str, Any] = {}
        self.last_frame: np.ndarray | None = None
        self.truncated = False

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self.track = Track([info["position"]], [info["reference"]])
        self.truncated = False
        self._show(obs, info, "")
        return obs, info

    def step(self, action):
        if self.before_step is not None:
            self.before_step(self.env)
        obs, reward, terminated, truncated, info = self.env.step(action)
        if self.max_steps is not None and info["step"] >= self.max_steps:
            truncated = True
        self.truncated = truncated
        self.track.path.append(info["position"])
        self.track.reference.append(info["reference"])
        self._show(obs, info, ending(info, truncated) if terminated or truncated else "")
        return obs, reward, terminated, truncated, info

    def _show(self, obs, info, status: str) -> None:
        self.last_info = info
        if self.composer is not None and self.on_frame is not None:
            self.last_frame = self.composer.frame(obs, info, self.track, status)
            self.on_frame(self.last_frame)


def make_controller(
    method: str, policy: Any = None, image_size: tuple[int, int] | None = None
) -> tuple[Any, tuple[int, int]]:
    """The evaluation's controller of a method and the env image size it needs.

    "sac": the SB3 policy (a path, default the shipped cpu policy) at its own input size;
    "apf": APF-CATF at `image_size` (default 144x256, as in Table I);
    "apf_est": APF-CATF on the depth that policy's frozen encoder estimates, at its input size.
    """
    evaluation.check_method(method)
    if method == "apf":
        from mavca.baseline import APFCATF

        return APFCATF(), tuple(image_size) if image_size is not None else paper.IMAGE_SIZE
    model = evaluation.load_policy(policy if policy is not None else DEFAULT_POLICY)
    size = evaluation.policy_image_size(model)
    if image_size is not None and tuple(image_size) != size:
        raise ValueError(f"image_size {tuple(image_size)} does not match the policy's {size}")
    if method == "apf_est":
        from mavca.apf_est import EstimatedDepthAPF

        return EstimatedDepthAPF.from_policy(model), size
    return model, size


def record_trial(
    method: str,
    scenario: str,
    v_d: float = paper.V_D_TRAIN,
    seed: int = 0,
    out: str | Path | None = "trial.mp4",
    gif: str | Path | None = None,
    policy: Any = None,
    max_steps: int | None = None,
    image_size: tuple[int, int] | None = None,
    gif_scale: float = 0.5,
) -> dict[str, Any]:
    """Fly one evaluation trial (`evaluation.fly_trial`, noise fixed by `seed`) and write it as
    a video; returns the trial's summary fields plus the files, frame count and frame size.

    `max_steps` cuts the trial short (its summary then reads as truncated).
    """
    scenario = evaluation.check_scenario(scenario)
    v_d = evaluation.check_speed(v_d)
    if max_steps is not None and int(max_steps) < 1:
        raise ValueError(f"max_steps must be >= 1, got {max_steps}")
    controller, size = make_controller(method, policy, image_size)
    env = evaluation.make_env(method, scenario, v_d, size)
    composer = FrameComposer(env, method, f"{scenario}  v_d {v_d:g} m/s  seed {seed}")
    try:
        with VideoWriter(out, gif, gif_scale=gif_scale) as writer:
            recorder = Recorder(env, composer, writer.append, max_steps=max_steps)
            with evaluation._one_torch_thread():
                fields, _ = evaluation.fly_trial(recorder, controller, seed)
            for _ in range(round(END_HOLD_S * paper.F_S)):
                writer.append(recorder.last_frame)
    finally:
        composer.close()
        env.close()
    return {
        "method": method,
        "scenario": scenario,
        "v_d": v_d,
        "seed": seed,
        **fields,
        "mp4": str(out) if out is not None else None,
        "gif": str(gif) if gif is not None else None,
        "frames": writer.n_frames,
        "frame_size": writer.frame_size,
    }


def video_path(out_dir: str | Path, method: str, scenario: str, v_d: float, seed: int) -> Path:
    """Where `record_trials` writes the video of one trial."""
    return Path(out_dir) / f"trial_{method}_{scenario}_v{v_d:g}_seed{seed}.mp4"


def record_trials(
    trials,
    scenarios: list[str],
    v_d: float,
    seeds: list[int],
    out_dir: str | Path,
    policy: Any = None,
    apf_image_size: tuple[int, int] = paper.IMAGE_SIZE,
    methods: tuple[str, ...] = ("apf", "sac"),
) -> Any:
    """Videos of evaluated trials (rows of `trials`, the results table) of `methods` in
    `scenarios` at `v_d` for `seeds`, one MP4 each (`video_path`; the default leaves apf_est
    out, so that the committed videos stay small); returns one row per video, with the re-flown
    trial's steps and success beside the recorded ones (they agree when the world, the policy
    and the image size are those of the evaluation)."""
    import pandas as pd

    rows = []
    for scenario in scenarios:
        for method in sorted(set(trials.method) & set(evaluation.METHODS) & set(methods)):
            for seed in seeds:
                done = trials[
                    (trials.method == method)
                    & (trials.scenario == scenario)
                    & (trials.v_d == v_d)
                    & (trials.seed == seed)
                ]
                if done.empty:
                    continue
                out = video_path(out_dir, method, scenario, v_d, seed)
                size = tuple(apf_image_size) if method == "apf" else None
                s = record_trial(method, scenario, v_d, seed, out, policy=policy, image_size=size)
                rows.append(
                    dict(
                        method=method,
                        scenario=scenario,
                        seed=seed,
                        video=str(out),
                        frames=s["frames"],
                        steps=s["steps"],
                        success=s["success"],
                        steps_evaluated=int(done.steps.iloc[0]),
                        success_evaluated=int(done.success.iloc[0]),
                    )
                )
    return pd.DataFrame(rows)


def main(argv: list[str] | None = None) -> dict[str, Any]:
    parser = argparse.ArgumentParser(
        prog="python -m mavca.video", description=__doc__.split("\n")[0]
    )
    parser.add_argument("--method", required=True, help=f"one of {evaluation.METHODS}")
    parser.add_argument("--scenario", required=True, help="TL1..TL4, TU1..TU4, FP, PG, empty")
    parser.add_argument("--speed", type=float, default=paper.V_D_TRAIN, help="v_d [m/s]")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default="trial.mp4", help="MP4 file")
    parser.add_argument("--gif", default=None, help="also write a GIF (half size)")
    parser.add_argument("--policy", default=None, help=f"SB3 model (default {DEFAULT_POLICY})")
    parser.add_argument("--max-steps", type=int, default=None, help="cut the trial short")
    cli.add_debug_flag(parser)
    args = parser.parse_args(argv)
    summary = record_trial(
        args.method,
        args.scenario,
        args.speed,
        args.seed,
        args.out,
        args.gif,
        args.policy,
        args.max_steps,
    )
    print(
        f"{args.method} {summary['scenario']} v_d={summary['v_d']:g} seed={summary['seed']}: "
        f"{summary['steps']} steps, success={summary['success']}, "
        f"collision={summary['collision']} -> {summary['frames']} frames "
        f"{summary['frame_size'][1]}x{summary['frame_size'][0]}: {args.out} {args.gif or ''}"
    )
    return summary


if __name__ == "__main__":
    sys.exit(cli.run(main, sys.argv[1:], "mavca.video"))
