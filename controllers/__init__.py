"""Scripted controllers acting as policies: STSMC, FOPID and PID (depends on agv_env only).

Each implements the stable-baselines3 predictor protocol, so
``stable_baselines3.common.evaluation.evaluate_policy(controller, env)`` scores it like PPO.
"""

from controllers.base import ScriptedController
from controllers.fopid import FOPID, PID
from controllers.stsmc import STSMC

CONTROLLERS: dict[str, type[ScriptedController]] = {"stsmc": STSMC, "fopid": FOPID, "pid": PID}

__all__ = ["CONTROLLERS", "FOPID", "PID", "STSMC", "ScriptedController"]
