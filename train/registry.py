"""The controllers every verb can name (``agv bench``, ``agv play``), and how a user adds theirs.

Shipped names: a scripted law with a preset, ``<law>-<preset>`` (``stsmc-pso``, ``lqr-ga``; the
path-tracking baselines' ``default`` preset is the bare law name, ``pure-pursuit``), and the
learned ``ppo``, ``sac`` and ``td3`` (in ``agv bench`` each is every shipped training seed of its
recipe; elsewhere its seed 0). User controllers, everywhere a name is taken:

- ``NAME=module:factory``: any callable ``factory(action_mode=...)`` returning an object with
  SB3's ``predict`` (a scripted law, a wrapped policy, anything);
- ``--policy NAME=PATH`` (``agv bench``): a saved stable-baselines3 model of any algorithm, a run
  folder or a ``.zip``, with its ``vecnormalize.pkl`` when there is one beside it;
- an installed package's entry points in the group ``agv_env.controllers`` (name = factory);
- from Python, ``bench(args, controllers={"mine": policy_or_factory})``.

>>> "stsmc-pso" in CONTROLLER_NAMES and "ppo" in DEFAULT_CONTROLLERS and "lqr" in DEFAULT_CONTROLLERS
True
>>> make_controller("stsmc-pso", "setpoint").action_mode
'setpoint'
>>> parse_spec("mine=my_package.laws:make")
('mine', 'my_package.laws:make')
"""

from __future__ import annotations

import importlib
from collections.abc import Mapping
from pathlib import Path
from typing import Any

__all__ = [
    "BASELINES",
    "CONTROLLER_NAMES",
    "DEFAULT_CONTROLLERS",
    "ENTRY_POINT_GROUP",
    "EXTRA_CONTROLLERS",
    "LEARNED",
    "REFERENCE",
    "SCRIPTED",
    "TUNED_BASELINES",
    "available",
    "entry_point_controllers",
    "from_factory",
    "is_known",
    "learned_policies",
    "learned_seeds",
    "load_saved",
    "make_controller",
    "parse_spec",
    "scripted_law",
]

#: the thesis's two laws GA- and PSO-tuned, a tuned PID, and each law's hand-set default
THESIS_LAWS: tuple[str, ...] = ("stsmc-ga", "stsmc-pso", "fopid-ga", "fopid-pso", "pid-ga", "pid-pso",
                                "stsmc-default", "fopid-default", "pid-default")
#: the path-tracking baselines of the field: hand-set, then GA- and PSO-tuned with the thesis's
#: cost and budget (docs/controllers.md#baselines)
BASELINES: tuple[str, ...] = ("pure-pursuit", "stanley", "lqr", "mpc")
TUNED_BASELINES: tuple[str, ...] = ("pure-pursuit-ga", "pure-pursuit-pso", "stanley-ga", "stanley-pso", "lqr-ga",
                                    "lqr-pso", "mpc-ga", "mpc-pso")
SCRIPTED: tuple[str, ...] = (*THESIS_LAWS, *BASELINES, *TUNED_BASELINES)
#: learned controllers: each is every shipped training seed of its algorithm's recipe (or ``--ppo RUN_DIR``)
LEARNED: tuple[str, ...] = ("ppo", "sac", "td3")
#: what ``agv bench`` runs unless told otherwise
DEFAULT_CONTROLLERS: tuple[str, ...] = (*SCRIPTED, *LEARNED)
#: nameable but not run by default: the thesis's own Table 4.2 gains
EXTRA_CONTROLLERS: tuple[str, ...] = ("stsmc-thesis-ga", "stsmc-thesis-pso", "fopid-thesis-ga", "fopid-thesis-pso")
CONTROLLER_NAMES: tuple[str, ...] = (*DEFAULT_CONTROLLERS, *EXTRA_CONTROLLERS)
#: the controller whose median normalizes the benchmark's aggregate
REFERENCE = "stsmc-pso"
ENTRY_POINT_GROUP = "agv_env.controllers"


def scripted_law(name: str) -> tuple[str, str] | None:
    """(law, preset) of a scripted controller's name, or None: ``lqr`` -> (lqr, default),
    ``pure-pursuit-ga`` -> (pure-pursuit, ga); the longest law name that prefixes it wins."""
    from controllers import CONTROLLERS

    if name in CONTROLLERS:
        return name, "default"
    for law in sorted(CONTROLLERS, key=len, reverse=True):
        if name.startswith(law + "-") and len(name) > len(law) + 1:
            return law, name[len(law) + 1:]
    return None


def parse_spec(text: str) -> tuple[str, str]:
    """``NAME=TARGET`` -> (NAME, TARGET); a plain name -> (name, "")."""
    name, sep, target = text.partition("=")
    if sep and (not name or not target):
        raise ValueError(f"controller spec {text!r}: give NAME=module:factory (or NAME=PATH with --policy)")
    return name, target


def from_factory(name: str, factory: Any, mode: str) -> Any:
    """Call a user factory for ``mode`` (or take an object that already predicts) and check it."""
    if callable(factory) and not hasattr(factory, "predict"):
        try:
            policy = factory(action_mode=mode)
        except Exception as exc:  # a user's code: say whose it is
            raise ValueError(f"controller {name!r}: its factory raised {type(exc).__name__}: {exc}") from exc
    else:
        policy = factory
    if not callable(getattr(policy, "predict", None)):
        raise ValueError(f"controller {name!r}: {type(policy).__name__} has no predict(observation, state, "
                         "episode_start, deterministic) method")
    return policy


def _import_target(name: str, target: str) -> Any:
    module_name, sep, attr = target.partition(":")
    if not sep or not module_name or not attr:
        raise ValueError(f"controller {name!r}: {target!r} is not module:factory")
    try:
        module = importlib.import_module(module_name)
    except ImportError as exc:
        raise ValueError(f"controller {name!r}: cannot import {module_name!r}: {exc}") from exc
    try:
        return getattr(module, attr)
    except AttributeError:
        raise ValueError(f"controller {name!r}: module {module_name!r} has no {attr!r}") from None


def entry_point_controllers() -> dict[str, Any]:
    """The factories installed packages register in :data:`ENTRY_POINT_GROUP` (loaded on use)."""
    from importlib.metadata import entry_points

    return {ep.name: ep for ep in entry_points(group=ENTRY_POINT_GROUP)}


def load_saved(name: str, path: str | Path, mode: str) -> Any:
    """A saved stable-baselines3 model of any algorithm (a run folder or its ``.zip``) as a
    predictor, with its ``vecnormalize.pkl`` if there is one beside it, for envs at the default
    ``control_frequency`` (a policy trained at a whole fraction of it holds its actions)."""
    from train.trained import DEFAULT_CONTROL_FREQUENCY, load_policy

    folder = Path(path)
    if folder.suffix == ".zip":
        folder, zip_name = folder.parent, folder.name
    else:
        zip_name = "model.zip"
    if not (folder / zip_name).is_file():
        raise ValueError(f"policy {name!r}: no {zip_name} in {str(folder)!r}")
    try:
        policy = load_policy(folder, normalized=(folder / "vecnormalize.pkl").is_file(), model_file=zip_name,
                             default_mode=mode, env_frequency=DEFAULT_CONTROL_FREQUENCY)
    except ValueError as exc:
        raise ValueError(f"policy {name!r}: {exc}") from exc
    if policy.action_mode != mode:
        raise ValueError(f"policy {name!r} was trained for action_mode {policy.action_mode!r}, not {mode!r}")
    return policy


def make_controller(name: str, mode: str, ppo: str | None = None,
                    user: Mapping[str, Any] | None = None) -> Any:
    """A predictor (SB3's ``predict``) for ``name`` in action mode ``mode``: a shipped name of
    :data:`CONTROLLER_NAMES` or any scripted ``<law>-<preset>``, ``NAME=module:factory``, a name of
    ``user`` (name -> factory, predictor or saved-model path) or an installed entry point.

    :param ppo: for ``ppo``, a run folder to load instead of the shipped policy of ``mode``
    :raises ValueError: an unknown name, a factory that fails or returns no predictor, or a
        policy trained for another mode
    """
    label, target = parse_spec(name)
    if target:
        return from_factory(label, _import_target(label, target), mode)
    if user and name in user:
        given = user[name]
        if isinstance(given, (str, Path)):
            return load_saved(name, given, mode)
        return from_factory(name, given, mode)
    if name in LEARNED:  # one policy: the run folder given, else the lowest shipped training seed
        if name == "ppo" and ppo:
            return learned_policies(name, mode, ppo)[0][1]
        from train.trained import load_default_policy

        seeds = learned_seeds(name, mode)
        return load_default_policy(mode, algo=name, seed=seeds[0] if seeds else 0)
    law = scripted_law(name)
    if law is not None:
        from controllers import CONTROLLERS

        return CONTROLLERS[law[0]].from_preset(law[1], action_mode=mode)
    installed = entry_point_controllers()
    if name in installed:
        return from_factory(name, installed[name].load(), mode)
    raise ValueError(f"unknown controller {name!r}; valid: {', '.join(CONTROLLER_NAMES)}, any <law>-<preset>, "
                     f"NAME=module:factory, --policy NAME=PATH, or an installed entry point "
                     f"({', '.join(installed) or 'none installed'})")


def learned_policies(name: str, mode: str, ppo: str | None = None) -> list[tuple[int, Any]]:
    """(training seed, predictor) of every shipped seed of the learned algorithm ``name`` in
    ``mode``, by seed; for ``ppo`` with ``ppo`` given, the one run in that folder (its seed from
    its ``args.json``)."""
    from train.trained import DEFAULT_CONTROL_FREQUENCY, load_default_policies, load_policy

    if name == "ppo" and ppo:
        policy = load_policy(ppo, env_frequency=DEFAULT_CONTROL_FREQUENCY)
        if policy.action_mode != mode:
            raise ValueError(f"the PPO policy was trained for action_mode {policy.action_mode!r}, not {mode!r}")
        return [(learned_seeds(name, mode, ppo)[0], policy)]
    return sorted(load_default_policies(mode, algo=name).items())


def learned_seeds(name: str, mode: str, ppo: str | None = None) -> tuple[int, ...]:
    """The training seeds :func:`learned_policies` loads, without loading them."""
    from train.trained import run_args, shipped_seeds

    if name == "ppo" and ppo:
        return (int(run_args(ppo).get("seed", 0)),)
    return shipped_seeds(name, mode)


def available(name: str, mode: str, ppo: str | None) -> str | None:
    """None if ``name`` can run in ``mode``, else why not (no shipped policy of that mode)."""
    if name in LEARNED and not (name == "ppo" and ppo):
        from train.trained import default_policy_modes

        if not learned_seeds(name, mode):
            shipped = ", ".join(default_policy_modes(name)) or "none"
            return f"no shipped {name} policy for action_mode {mode!r} (shipped: {shipped})"
    return None


def is_known(name: str, user: Mapping[str, Any] | None = None) -> bool:
    """Whether ``name`` names a controller (without building it)."""
    return bool(parse_spec(name)[1]) or (user is not None and name in user) or name in CONTROLLER_NAMES \
        or scripted_law(name) is not None or name in entry_point_controllers()

