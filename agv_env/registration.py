"""The env ids, their registration, and the one answer to "a scenario name or a highway-env id".

Gymnasium ignores entry-point plugins since 1.0, so :func:`register` runs on ``import agv_env``
(idempotently): ``gym.make("agv_env/...")`` and ``gym.make("agv_env:agv_env/...")`` both work.

>>> resolve_env("circle")
EnvChoice(env_id='agv_env/Tracking-v0', kwargs={'scenario': 'circle'}, highway=False)
>>> resolve_env("agv_env/Racetrack-v0").highway
True
>>> resolve_env("moon")  # doctest: +ELLIPSIS
Traceback (most recent call last):
ValueError: unknown scenario 'moon'; valid: sine_heading, ..., random_road, or a highway-env id: ...
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, NamedTuple

from agv_env.config import SCENARIO_NAMES

__all__ = ["ENV_IDS", "HIGHWAY_IDS", "EnvChoice", "register", "resolve_env"]

ENTRY_POINT = "agv_env.envs.tracking:TrackingEnv"
VECTOR_ENTRY_POINT = "agv_env.envs.tracking:TrackingVectorEnv"
GENERIC_ID = "agv_env/Tracking-v0"

#: id -> default keyword arguments
ENV_IDS: dict[str, dict[str, str]] = {
    GENERIC_ID: {},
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


def register() -> None:
    """Register every id with Gymnasium (those already registered are left alone)."""
    import gymnasium as gym

    for env_id, kwargs in ENV_IDS.items():
        if env_id not in gym.registry:
            # no max_episode_steps: the env truncates at its own horizon, so horizon= is the one source
            gym.register(id=env_id, entry_point=ENTRY_POINT, vector_entry_point=VECTOR_ENTRY_POINT,
                         kwargs=dict(kwargs))
    for env_id, entry in HIGHWAY_IDS.items():
        if env_id not in gym.registry:
            gym.register(id=env_id, entry_point=entry)


class EnvChoice(NamedTuple):
    """What :func:`resolve_env` makes of a scenario: the id to make and its keyword arguments."""

    env_id: str  #: ``agv_env/Tracking-v0`` for scenario names and lists, else the highway-env id
    kwargs: dict[str, Any]  #: ``{"scenario": ...}`` for the core envs; ``{}`` for a highway-env id
    highway: bool  #: a highway-env id (its single envs vectorize through Gymnasium's vector envs)


def resolve_env(scenario: str | Sequence[str]) -> EnvChoice:
    """The env of ``scenario``: a scenario name of ``agv_env.SCENARIO_NAMES``, a list of them (each
    reset draws one), or one highway-env id of :data:`HIGHWAY_IDS` (alone, never in a list).

    :raises ValueError: naming the unknown scenario and the valid choices
    """
    if isinstance(scenario, str):
        if scenario in HIGHWAY_IDS:
            return EnvChoice(scenario, {}, True)
        names: list[str] = [scenario]
    else:
        names = list(scenario)
        if not names:
            raise ValueError("give at least one scenario")
    for name in names:
        if name in HIGHWAY_IDS:
            raise ValueError(f"a highway-env id runs alone, not in a list: {names}")
        if name not in SCENARIO_NAMES:
            raise ValueError(f"unknown scenario {name!r}; valid: {', '.join(SCENARIO_NAMES)}, or a highway-env id: "
                             f"{', '.join(HIGHWAY_IDS)}")
    return EnvChoice(GENERIC_ID, {"scenario": names[0] if isinstance(scenario, str) else names}, False)
