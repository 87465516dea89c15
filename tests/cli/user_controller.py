"""A controller defined outside the package, as a user's own module would define one: passed to
``agv bench`` as ``mine=tests.cli.user_controller:make_policy``."""

from __future__ import annotations

from typing import Any

import numpy as np

from agv_env import OBS_INDEX


class ProportionalSteering:
    """Steer towards the path, hold the speed: a hand-made law with SB3's ``predict``."""

    def __init__(self, action_mode: str) -> None:
        self.action_mode = action_mode

    def predict(self, observation: np.ndarray, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:
        obs = np.atleast_2d(observation)
        steer = 2.0 * obs[:, OBS_INDEX["heading_error"]] + 0.3 * obs[:, OBS_INDEX["lateral_error"]]
        drive = 0.2 * obs[:, OBS_INDEX["speed_error"]]
        act = np.clip(np.stack([steer, drive], axis=1), -1, 1).astype(np.float32)
        return (act[0] if np.ndim(observation) == 1 else act), state


def make_policy(action_mode: str) -> ProportionalSteering:
    return ProportionalSteering(action_mode)


def broken(action_mode: str) -> Any:
    raise RuntimeError("this factory fails")


def no_predict(action_mode: str) -> Any:
    return object()
