"""Mirrored episodes: the training data made left-right symmetric.

The vehicle, its motors, tyres and noise are the same reflected left for right, so an episode on
a path reflected about the vehicle's heading is an episode on the path itself with every lateral
quantity negated: the observation times :data:`OBS_MIRROR` (heading, lateral and yaw fields and
the curvature preview change sign; speeds and the longitudinal fields do not) and the action
times :data:`ACTION_MIRROR` (steering negated, drive kept), in each action mode. The training
scenarios are not symmetric (the heading step always turns left, the lane change always leaves to
the left, the figure eight always starts the same lobe). Symmetric data does not by itself stop a
policy holding a side offset (an offset costs the same in a reflected episode as in the original;
docs/training.md has the probe): a policy that cannot hold one is ``symmetrize``'s
(train/trained.py).

``mirror`` (an ``agv train`` field, a probability) reflects each training episode with that
probability, drawn at the episode's start from the wrapper's own generator (seeded from the
run's seed and pickled with the training env in every checkpoint, so a resumed run draws what
the uninterrupted one would). The policy sees the reflected observation and its action is
reflected back before the env applies it, so nothing of the env changes; the infos stay those of
the env (unreflected). Evaluation and inference are not mirrored.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from stable_baselines3.common.vec_env import VecEnvWrapper
from stable_baselines3.common.vec_env.base_vec_env import VecEnvObs, VecEnvStepReturn

from agv_env import OBS_FIELDS
from train.checkpoints import PicklableWrapper

__all__ = ["ACTION_MIRROR", "EVEN_FIELDS", "OBS_MIRROR", "MirrorVecEnv", "validate_mirror"]

#: the observation fields that a reflection leaves as they are (all others change sign)
EVEN_FIELDS: frozenset[str] = frozenset({"speed_error", "speed", "ref_speed", "ref_accel"})
#: per observation field (``agv_env.OBS_FIELDS`` order), its sign under a left-right reflection
OBS_MIRROR: np.ndarray = np.array([1.0 if f in EVEN_FIELDS else -1.0 for f in OBS_FIELDS], dtype=np.float32)
#: per action channel (steering, drive), its sign under a left-right reflection
ACTION_MIRROR: np.ndarray = np.array([-1.0, 1.0], dtype=np.float32)


def validate_mirror(probability: Any) -> float:
    """``probability`` as a float in [0, 1].

    :raises ValueError: naming the bad value and the valid range
    """
    if isinstance(probability, bool) or not isinstance(probability, (int, float)) \
            or not (math.isfinite(probability) and 0.0 <= probability <= 1.0):
        raise ValueError(f"mirror must be a probability in [0, 1] (the share of training episodes reflected "
                         f"left for right; 0 turns it off), got {probability!r}")
    return float(probability)


class MirrorVecEnv(PicklableWrapper, VecEnvWrapper):  # type: ignore[misc]
    """An SB3 ``VecEnvWrapper`` that reflects each episode left for right with ``probability``:
    the observations (``terminal_observation`` too) times :data:`OBS_MIRROR`, the actions times
    :data:`ACTION_MIRROR` before they reach the env.

    :param venv: the SB3 VecEnv of a core id (``agv_env.sb3.TrackingVecEnv``): 19 observation
        fields and two action channels
    :param probability: the chance that an episode is reflected, drawn at its start
    :param seed: the seed of the wrapper's generator (``numpy.random.default_rng``'s)
    """

    def __init__(self, venv: Any, probability: float, seed: int | list[int] | None = None) -> None:
        self.probability = validate_mirror(probability)
        obs_shape, act_shape = venv.observation_space.shape, venv.action_space.shape
        if obs_shape != OBS_MIRROR.shape or act_shape != ACTION_MIRROR.shape:
            raise ValueError(f"mirror needs a core id's observation {OBS_MIRROR.shape} and action "
                             f"{ACTION_MIRROR.shape} (agv_env/Tracking-v0 and its named ids), got {obs_shape} and "
                             f"{act_shape}")
        super().__init__(venv)
        self.rng = np.random.default_rng(seed)
        self.flipped = np.zeros(self.num_envs, dtype=bool)  # per sub-env: is its episode reflected
        # per sub-env signs of its observation and action, set at each episode start (_draw)
        self.obs_sign = np.ones((self.num_envs, OBS_MIRROR.size), dtype=np.float32)
        self.action_sign = np.ones((self.num_envs, ACTION_MIRROR.size), dtype=np.float32)

    def _draw(self, rows: np.ndarray) -> None:
        self.flipped[rows] = self.rng.random(len(rows)) < self.probability
        self.obs_sign[rows] = np.where(self.flipped[rows, None], OBS_MIRROR, 1.0)
        self.action_sign[rows] = np.where(self.flipped[rows, None], ACTION_MIRROR, 1.0)

    def _reflect(self, obs: np.ndarray) -> np.ndarray:
        return (obs * self.obs_sign).astype(np.float32)

    def reset(self) -> VecEnvObs:
        self._draw(np.arange(self.num_envs))
        return self._reflect(np.asarray(self.venv.reset()))

    def step_async(self, actions: np.ndarray) -> None:
        actions = np.asarray(actions)
        self.venv.step_async((actions * self.action_sign).astype(actions.dtype))

    def step_wait(self) -> VecEnvStepReturn:
        obs, rewards, dones, infos = self.venv.step_wait()
        ended = np.flatnonzero(dones)
        for i in ended:  # the ended episode's last observation, in its own reflection
            if self.flipped[i] and "terminal_observation" in infos[i]:
                infos[i]["terminal_observation"] = (np.asarray(infos[i]["terminal_observation"]) * self.obs_sign[i]
                                                    ).astype(np.float32)
        self._draw(ended)  # SB3's autoreset: obs[i] of an ended sub-env begins its next episode
        return self._reflect(np.asarray(obs)), rewards, dones, infos
