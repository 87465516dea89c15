"""``agv play``: watch any controller (PPO included) drive a scenario, as a video or in a window.

    agv play --controller stsmc-pso --scenario double_lane_change --video lane_change.mp4
    agv play --controller ppo --scenario figure_eight --params thesis_perturbed --video eight.gif
    agv play --controller pid-pso --scenario circle --human
    agv play --controller stsmc-default --scenario agv_env/Highway-v0 --video highway.gif

The env's own ``rgb_array`` frames (reference path in blue, the driven trail in orange, the
heading and speed errors in the strip below; for the highway-env ids highway-env's viewer with
the reference in blue) with the controller, time and the lateral, heading
and speed errors written over each frame. ``.gif`` is written by Pillow, ``.mp4`` by moviepy
(the dev extra); the file appears only once complete.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

import numpy as np

VIDEO_SUFFIXES = (".gif", ".mp4")


def frames(controller: str, scenario: str, params: str = "thesis", seed: int = 0, mode: str = "voltage",
           horizon: float = 20.0, fps: float = 25.0, human: bool = False, ppo: str | None = None) -> list[np.ndarray]:
    """Run one episode; the overlaid frames at ``fps`` (none with ``human``: a window instead)."""

    from agv_env.evaluation import make_env
    from train.bench import episode_env
    from train.registry import make_controller

    policy = make_controller(controller, mode, ppo)
    kwargs = episode_env(scenario, params, mode, horizon, seed)
    env = make_env(kwargs.pop("scenario"), render_mode="human" if human else "rgb_array", **kwargs)
    every = max(1, round(env.unwrapped.config["control_frequency"] / fps))
    obs, info = env.reset(seed=seed)
    out: list[np.ndarray] = []
    start = np.array([True])
    k = 0
    while True:
        if k % every == 0:
            frame = env.render()
            if frame is not None:
                out.append(overlay(np.asarray(frame), controller, info))
        action, _ = policy.predict(obs[None], episode_start=start, deterministic=True)
        start[:] = False
        obs, _, terminated, truncated, info = env.step(np.asarray(action).reshape(2))
        k += 1
        if terminated or truncated:
            frame = env.render()
            if frame is not None:
                why = info.get("termination") or "left the corridor"
                out.append(overlay(np.asarray(frame), controller, info, why if terminated else "end"))
            break
    env.close()
    return out


def overlay(frame: np.ndarray, controller: str, info: dict[str, Any], note: str = "") -> np.ndarray:
    """``frame`` with the controller, time and tracking errors written in its top-left corner."""
    from PIL import Image, ImageDraw

    img = Image.fromarray(frame)
    draw = ImageDraw.Draw(img)
    text = (f"{controller}  t = {info['t']:5.2f} s  {note}\n"
            f"lateral error {info['lateral_error']:+.3f} m\n"
            f"heading error {info['heading_error']:+.4f} rad\n"
            f"speed error   {info['speed_error']:+.3f} m/s")
    draw.rectangle((4, 4, 236, 66), fill=(255, 255, 255))
    draw.multiline_text((8, 6), text, fill=(20, 20, 20), spacing=2)
    return np.asarray(img)


def write_video(images: list[np.ndarray], path: str | Path, fps: float) -> Path:
    """Write ``images`` to ``path`` (.gif or .mp4) atomically."""
    from agv_env.files import atomic_path

    target = Path(path)
    if target.suffix not in VIDEO_SUFFIXES:
        raise ValueError(f"video file must end in {' or '.join(VIDEO_SUFFIXES)}, got {str(target)!r}")
    if not images:
        raise ValueError("no frames to write")
    with atomic_path(target) as tmp:
        if target.suffix == ".gif":
            from PIL import Image

            pics = [Image.fromarray(f) for f in images]
            pics[0].save(tmp, save_all=True, append_images=pics[1:], duration=round(1000 / fps), loop=0)
        else:
            try:
                from moviepy import ImageSequenceClip
            except ImportError as exc:  # pragma: no cover - moviepy comes with the dev extra
                raise ValueError("writing .mp4 needs moviepy (pip install moviepy), or write a .gif") from exc
            ImageSequenceClip(images, fps=fps).write_videofile(str(tmp), codec="libx264", audio=False, logger=None)
    return target


def add_arguments(ap: argparse.ArgumentParser) -> None:
    from train.bench import PARAM_SETS
    from train.registry import CONTROLLER_NAMES

    ap.add_argument("--controller", required=True, choices=CONTROLLER_NAMES, metavar="NAME",
                    help=f"one of {', '.join(CONTROLLER_NAMES)}")
    ap.add_argument("--scenario", required=True,
                    help="a scenario name (agv_env.SCENARIO_NAMES) or a highway-env id (agv_env.HIGHWAY_IDS)")
    ap.add_argument("--params", default="thesis", choices=PARAM_SETS, help="parameter set")
    ap.add_argument("--seed", type=int, default=0, help="reset seed")
    ap.add_argument("--mode", default="voltage", help="action mode")
    ap.add_argument("--horizon", type=float, default=20.0, help="episode length [s]")
    ap.add_argument("--fps", type=float, default=25.0, help="video frames per second")
    ap.add_argument("--ppo", default=None, metavar="RUN_DIR", help="a PPO run folder instead of the shipped policy")
    where = ap.add_mutually_exclusive_group(required=True)
    where.add_argument("--video", help="output file, .mp4 or .gif")
    where.add_argument("--human", action="store_true", help="show a window instead")


def main(ns: argparse.Namespace, argv: list[str] | None = None) -> int:
    from agv_env import resolve_env

    try:
        resolve_env(ns.scenario)
        if ns.video and Path(ns.video).suffix not in VIDEO_SUFFIXES:
            raise ValueError(f"--video must end in {' or '.join(VIDEO_SUFFIXES)}, got {ns.video!r}")
        if not (np.isfinite(ns.fps) and ns.fps > 0):
            raise ValueError(f"--fps must be > 0, got {ns.fps}")
        images = frames(ns.controller, ns.scenario, ns.params, ns.seed, ns.mode, ns.horizon, ns.fps, ns.human, ns.ppo)
        if ns.video:
            path = write_video(images, ns.video, ns.fps)
            print(f"{len(images)} frames -> {path}")
    except ValueError as exc:
        print(f"agv play: error: {exc}", file=sys.stderr)
        return 2
    return 0
