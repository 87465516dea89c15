"""RLlib (Ray) on the agv_env ids (needs the ``rllib`` extra: ``pip install "agv-env[rllib]"``).

RLlib builds its envs in every env-runner process from Ray Tune's env registry, not from
Gymnasium's, and a remote process has not imported ``agv_env``. :func:`register_rllib_envs`
registers each id (every core id, and the highway-env ids where highway-env is installed) with a
creator that imports ``agv_env`` and calls ``gym.make(id, **env_config)``, so an algorithm's
``env_config`` is the env's keyword arguments, with the same validation and errors as
``gym.make``::

    from ray.rllib.algorithms.ppo import PPOConfig
    from agv_env.rllib import register_rllib_envs

    register_rllib_envs()
    config = (PPOConfig()
              .environment("agv_env/RandomRoad-v0", env_config={"action_mode": "voltage", "randomize": True})
              .env_runners(num_env_runners=2, num_envs_per_env_runner=8))
    algo = config.build_algo()
    print(algo.train()["env_runners"]["episode_return_mean"])

RLlib vectorizes with Gymnasium's own vector envs (one single env per sub-env), not the batched
kernel of ``gym.make_vec``; the envs, their observations and rewards are the same. Observation
normalization is the user's choice here (RLlib's ``MeanStdFilter`` connector), where ``agv train``
always normalizes.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Any

__all__ = ["EnvCreator", "register_rllib_envs"]


class EnvCreator:
    """What Ray Tune's registry calls in each RLlib env-runner: ``gym.make(env_id, **env_config)``.

    A class, not a closure, so Ray pickles it by reference to this module.

    :param env_id: a registered agv_env id, e.g. ``agv_env/RandomRoad-v0``
    """

    def __init__(self, env_id: str) -> None:
        self.env_id = env_id

    def __call__(self, env_config: Mapping[str, Any] | None = None) -> Any:
        import gymnasium as gym

        import agv_env  # noqa: F401  (registers the ids in this process)

        # RLlib's EnvContext is a dict with worker_index and friends as attributes, not items
        return gym.make(self.env_id, **dict(env_config or {}))

    def __repr__(self) -> str:
        return f"EnvCreator({self.env_id!r})"


def register_rllib_envs(env_ids: Iterable[str] | None = None) -> list[str]:
    """Register agv_env ids with Ray Tune's env registry, so RLlib configs can name them.

    :param env_ids: the ids to register (default: every id of ``agv_env.ENV_IDS``, and
        ``agv_env.HIGHWAY_IDS`` where highway-env is installed)
    :return: the ids registered
    :raises ImportError: Ray is not installed (the ``rllib`` extra)
    :raises ValueError: an id that agv_env does not register, naming the valid ones
    """
    from importlib.util import find_spec

    from agv_env.registration import ENV_IDS, HIGHWAY_IDS
    from agv_env.validation import choice

    try:
        from ray.tune.registry import register_env
    except ImportError as exc:
        raise ImportError('agv_env.rllib needs Ray\'s RLlib: pip install "agv-env[rllib]"') from exc
    if env_ids is None:
        ids = list(ENV_IDS) + (list(HIGHWAY_IDS) if find_spec("highway_env") is not None else [])
    else:
        ids = [choice("agv_env id", i, [*ENV_IDS, *HIGHWAY_IDS]) for i in env_ids]  # all checked first
    for env_id in ids:
        register_env(env_id, EnvCreator(env_id))
    return ids
