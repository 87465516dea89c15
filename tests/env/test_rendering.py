"""Rendering: rgb_array frames, the vector env's frame, and RecordVideo."""

from __future__ import annotations

import os
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import agv_env  # noqa: F401

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")


def test_rgb_array_frame_shows_path_vehicle_and_strip() -> None:
    env = gym.make("agv_env/Circle-v0", render_mode="rgb_array")
    env.reset(seed=0)
    for _ in range(50):
        env.step(np.array([0.3, 0.0], np.float32))
    frame = env.render()
    assert isinstance(frame, np.ndarray) and frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    h, w, _ = frame.shape
    view = frame[: h - 120]
    blue_body = np.all(frame == [40, 90, 160], axis=-1).sum()
    path = np.all(view == [120, 120, 200], axis=-1).sum()
    trail = np.all(view == [220, 120, 40], axis=-1).sum()
    assert blue_body > 100 and path > 50 and trail > 10
    assert len(np.unique(frame[h - 120:].reshape(-1, 3), axis=0)) > 3  # the error strip has curves
    env.close()


def _single_frame(seed: int, actions: np.ndarray) -> np.ndarray:
    env = gym.make("agv_env/SineHeading-v0", render_mode="rgb_array")
    env.reset(seed=seed)
    for a in actions:
        env.step(a)
    frame = env.render()
    env.close()
    return np.asarray(frame)


def test_vector_env_renders_sub_env_zero() -> None:
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, (40, 3, 2)).astype(np.float32)
    envs = gym.make_vec("agv_env/SineHeading-v0", num_envs=3, render_mode="rgb_array")
    envs.reset(seed=0)
    for a in actions:
        envs.step(a)
    frame = envs.render()
    assert frame is not None and frame.dtype == np.uint8 and frame.shape[2] == 3
    # sub-env i reset with seed s follows the single env reset with seed s + i: the frame is sub-env 0's
    np.testing.assert_array_equal(frame, _single_frame(0, actions[:, 0]))
    assert not np.array_equal(frame, _single_frame(1, actions[:, 1]))


def test_render_without_mode_warns_and_returns_none() -> None:
    env = gym.make("agv_env/SineHeading-v0").unwrapped
    env.reset(seed=0)
    with pytest.warns(UserWarning, match="render_mode"):
        assert env.render() is None


def test_human_mode_draws_to_a_window() -> None:
    import pygame

    env = gym.make("agv_env/Circle-v0", render_mode="human")
    env.reset(seed=0)
    assert env.render() is None
    for _ in range(50):
        env.step(np.array([0.3, 0.0], np.float32))
    window = pygame.surfarray.array3d(pygame.display.get_surface()).swapaxes(0, 1)
    # the window shows what rgb_array shows of the same state: path, vehicle and trail
    ref = gym.make("agv_env/Circle-v0", render_mode="rgb_array")
    ref.reset(seed=0)
    for _ in range(50):
        ref.step(np.array([0.3, 0.0], np.float32))
    np.testing.assert_array_equal(window, ref.render())
    assert np.all(window == [40, 90, 160], axis=-1).sum() > 100  # the vehicle's body
    env.close()
    ref.close()


def test_record_video(tmp_path: Path) -> None:
    pytest.importorskip("moviepy")
    env = gym.make("agv_env/DoubleLaneChange-v0", render_mode="rgb_array")
    env = gym.wrappers.RecordVideo(env, str(tmp_path / "videos"), episode_trigger=lambda e: True, disable_logger=True)
    env.reset(seed=0)
    for _ in range(30):
        env.step(np.zeros(2, np.float32))
    env.close()
    videos = list((tmp_path / "videos").glob("*.mp4"))
    assert videos and videos[0].stat().st_size > 1000
