"""highway-env scenarios: the AGV's own dynamics and motors on highway-env roads, with traffic.

The only part of ``agv_env`` that imports highway_env (an optional dependency: the ``highway``
extra); the ids ``agv_env/HighwayLaneKeeping-v0``, ``agv_env/Racetrack-v0`` and
``agv_env/Highway-v0`` import it when made.
"""

from __future__ import annotations

try:
    import highway_env  # noqa: F401
except ImportError as exc:  # pragma: no cover - the highway extra is installed in the test env
    from gymnasium.error import DependencyNotInstalled

    raise DependencyNotInstalled("the highway-env scenarios need highway-env: pip install 'agv-env[highway]'") from exc

from agv_env.highway.envs import (
    GAP_RANGE,
    TERMINATIONS,
    TRAFFIC_FIELDS,
    HighwayLaneKeepingEnv,
    HighwayTrackingEnv,
    RacetrackTrackingEnv,
    RoadTrackingEnv,
)
from agv_env.highway.lanes import Centreline, centreline, sample_lane, speed_profile
from agv_env.highway.vehicle import AGVAction, AGVVehicle

__all__ = [
    "GAP_RANGE",
    "TERMINATIONS",
    "TRAFFIC_FIELDS",
    "AGVAction",
    "AGVVehicle",
    "Centreline",
    "HighwayLaneKeepingEnv",
    "HighwayTrackingEnv",
    "RacetrackTrackingEnv",
    "RoadTrackingEnv",
    "centreline",
    "sample_lane",
    "speed_profile",
]
