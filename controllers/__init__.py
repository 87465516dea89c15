"""Scripted controllers acting as policies: the thesis's STSMC and FOPID, a PID, and the
path-tracking baselines pure pursuit, Stanley, LQR and MPC (depends on agv_env only; MPC's QPs
are solved by OSQP).

Each implements the stable-baselines3 predictor protocol, so
``stable_baselines3.common.evaluation.evaluate_policy(controller, env)`` scores it like PPO.
"""

from controllers.base import ScriptedController
from controllers.fopid import FOPID, PID
from controllers.mpc import MPC
from controllers.stsmc import STSMC
from controllers.tracking import LQR, PurePursuit, Stanley

#: every law by its name in the command line (``agv bench --controllers <name>-<preset>``)
CONTROLLERS: dict[str, type[ScriptedController]] = {"stsmc": STSMC, "fopid": FOPID, "pid": PID,
                                                    "pure-pursuit": PurePursuit, "stanley": Stanley, "lqr": LQR,
                                                    "mpc": MPC}

__all__ = ["CONTROLLERS", "FOPID", "LQR", "MPC", "PID", "STSMC", "PurePursuit", "ScriptedController", "Stanley"]
