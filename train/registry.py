"""The controllers every verb can name (``agv bench``, ``agv play``): the scripted laws with a
preset (``<law>-<preset>``) and the learned policy (``ppo``), built for one action mode.

>>> "stsmc-pso" in CONTROLLER_NAMES and "ppo" in DEFAULT_CONTROLLERS
True
>>> make_controller("stsmc-pso", "setpoint").action_mode
'setpoint'
"""

from __future__ import annotations

from typing import Any

__all__ = ["CONTROLLER_NAMES", "DEFAULT_CONTROLLERS", "EXTRA_CONTROLLERS", "LEARNED", "REFERENCE", "SCRIPTED",
           "available", "make_controller"]

#: the scripted controllers of the benchmark: the thesis's two laws GA- and PSO-tuned, a tuned PID,
#: and each law's hand-set default
SCRIPTED: tuple[str, ...] = ("stsmc-ga", "stsmc-pso", "fopid-ga", "fopid-pso", "pid-ga", "pid-pso",
                             "stsmc-default", "fopid-default", "pid-default")
#: learned controllers (shipped policies, or ``--ppo RUN_DIR``)
LEARNED: tuple[str, ...] = ("ppo",)
#: what ``agv bench`` runs unless told otherwise
DEFAULT_CONTROLLERS: tuple[str, ...] = (*SCRIPTED, *LEARNED)
#: nameable but not run by default: the thesis's own Table 4.2 gains
EXTRA_CONTROLLERS: tuple[str, ...] = ("stsmc-thesis-ga", "stsmc-thesis-pso", "fopid-thesis-ga", "fopid-thesis-pso")
CONTROLLER_NAMES: tuple[str, ...] = (*DEFAULT_CONTROLLERS, *EXTRA_CONTROLLERS)
#: the controller whose median normalizes the benchmark's aggregate
REFERENCE = "stsmc-pso"


def make_controller(name: str, mode: str, ppo: str | None = None) -> Any:
    """A predictor (SB3's ``predict``) for ``name`` of :data:`CONTROLLER_NAMES` in action mode
    ``mode``.

    :param ppo: for ``ppo``, a run folder to load instead of the shipped policy of ``mode``
    :raises ValueError: an unknown name, or a PPO policy trained for another mode
    """
    if name == "ppo":
        from train.trained import load_default_policy, load_policy

        policy = load_policy(ppo) if ppo else load_default_policy(mode)
        if policy.action_mode != mode:
            raise ValueError(f"the PPO policy was trained for action_mode {policy.action_mode!r}, not {mode!r}")
        return policy
    from controllers import CONTROLLERS

    kind, _, preset = name.partition("-")
    if kind not in CONTROLLERS or not preset:
        raise ValueError(f"unknown controller {name!r}; valid: {', '.join(CONTROLLER_NAMES)}")
    return CONTROLLERS[kind].from_preset(preset, action_mode=mode)


def available(name: str, mode: str, ppo: str | None) -> str | None:
    """None if ``name`` can run in ``mode``, else why not (no shipped policy of that mode)."""
    if name == "ppo" and ppo is None:
        from train.trained import default_policy_modes

        if mode not in default_policy_modes():
            return f"no shipped PPO policy for action_mode {mode!r} (shipped: {', '.join(default_policy_modes())})"
    return None
