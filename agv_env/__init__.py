"""agv-env: Gymnasium environments of an autonomous ground vehicle tracking a reference.

Importing the package registers the ids below (idempotently), so ``gym.make("agv_env/...")``
and ``gym.make("agv_env:agv_env/...")`` both work.
"""

from __future__ import annotations

from agv_env._backend import SERIAL_MAX_ENVS, kernel_status
from agv_env.config import (
    ACTION_MODES,
    DEFAULT_RANDOMIZE,
    SCENARIO_NAMES,
    TYRE_MODELS,
    EnvConfig,
    default_config,
    make_config,
)
from agv_env.dynamics import error_model
from agv_env.layout import INFO_FIELDS, OBS_FIELDS, OBS_INDEX, REWARD_TERMS
from agv_env.params import MotorParams, VehicleParams
from agv_env.references import NAMED_SCENARIOS, SCENARIOS
from agv_env.registration import ENV_IDS, HIGHWAY_IDS, EnvChoice, register, resolve_env

__version__ = "0.2.0"

register()

__all__ = [
    "ACTION_MODES",
    "DEFAULT_RANDOMIZE",
    "ENV_IDS",
    "HIGHWAY_IDS",
    "INFO_FIELDS",
    "NAMED_SCENARIOS",
    "OBS_FIELDS",
    "OBS_INDEX",
    "REWARD_TERMS",
    "SCENARIOS",
    "SCENARIO_NAMES",
    "SERIAL_MAX_ENVS",
    "TYRE_MODELS",
    "EnvChoice",
    "EnvConfig",
    "MotorParams",
    "VehicleParams",
    "default_config",
    "error_model",
    "kernel_status",
    "make_config",
    "register",
    "resolve_env",
]
