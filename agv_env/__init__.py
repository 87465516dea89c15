"""agv-env: Gymnasium environments of an autonomous ground vehicle tracking a reference.

Importing the package registers the ids below (idempotently), so ``gym.make("agv_env/...")``
and ``gym.make("agv_env:agv_env/...")`` both work.
"""

from __future__ import annotations

import gymnasium as gym

from agv_env.core import ACTION_MODES, DEFAULT_RANDOMIZE, SCENARIO_NAMES, TYRE_MODELS, default_config, make_config
from agv_env.dynamics import error_model
from agv_env.layout import INFO_FIELDS, OBS_FIELDS, OBS_INDEX, REWARD_TERMS
from agv_env.params import MotorParams, VehicleParams
from agv_env.references import SCENARIOS

__version__ = "0.1.0"

_ENTRY = "agv_env.envs.tracking:TrackingEnv"
_VECTOR_ENTRY = "agv_env.envs.tracking:TrackingVectorEnv"

#: id -> default keyword arguments
ENV_IDS: dict[str, dict[str, str]] = {
    "agv_env/Tracking-v0": {},
    "agv_env/SineHeading-v0": {"scenario": "sine_heading"},
    "agv_env/ConstantHeading-v0": {"scenario": "constant_heading"},
    "agv_env/Circle-v0": {"scenario": "circle"},
    "agv_env/DoubleLaneChange-v0": {"scenario": "double_lane_change"},
    "agv_env/FigureEight-v0": {"scenario": "figure_eight"},
    "agv_env/RandomRoad-v0": {"scenario": "random_road"},
}


#: highway-env scenarios (need the ``highway`` extra): id -> entry point; gym.make_vec vectorizes
#: them with Gymnasium's sync or async vector env
HIGHWAY_IDS: dict[str, str] = {
    "agv_env/HighwayLaneKeeping-v0": "agv_env.highway.envs:HighwayLaneKeepingEnv",
    "agv_env/Racetrack-v0": "agv_env.highway.envs:RacetrackTrackingEnv",
    "agv_env/Highway-v0": "agv_env.highway.envs:HighwayTrackingEnv",
}


def _register() -> None:
    for env_id, kwargs in ENV_IDS.items():
        if env_id in gym.registry:
            continue
        # no max_episode_steps: the env truncates at its own horizon, so horizon= is the one source
        gym.register(id=env_id, entry_point=_ENTRY, vector_entry_point=_VECTOR_ENTRY, kwargs=dict(kwargs))
    for env_id, entry in HIGHWAY_IDS.items():
        if env_id not in gym.registry:
            gym.register(id=env_id, entry_point=entry)


_register()

__all__ = [
    "ACTION_MODES",
    "DEFAULT_RANDOMIZE",
    "ENV_IDS",
    "HIGHWAY_IDS",
    "INFO_FIELDS",
    "OBS_FIELDS",
    "OBS_INDEX",
    "REWARD_TERMS",
    "SCENARIOS",
    "SCENARIO_NAMES",
    "TYRE_MODELS",
    "MotorParams",
    "VehicleParams",
    "default_config",
    "error_model",
    "make_config",
]
