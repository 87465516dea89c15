"""RLlib on the agv_env ids (agv_env.rllib): the registry helper and a short RLlib PPO run.

RLlib pins its own Gymnasium, so it lives in a virtual environment of its own: ``make test``
runs this file there too (``make test-rllib``, with ``AGV_ENV_REQUIRE_RLLIB=1``, where a missing
Ray is a failure, not a skip). In the main environment, without Ray, the file is skipped.
"""

from __future__ import annotations

import os

import numpy as np
import pytest

if os.environ.get("AGV_ENV_REQUIRE_RLLIB") != "1":
    pytest.importorskip("ray.rllib", reason="the rllib extra (make test-rllib runs this file with it)")

from agv_env import ENV_IDS
from agv_env.rllib import EnvCreator, register_rllib_envs


def test_register_rejects_an_unknown_id() -> None:
    with pytest.raises(ValueError, match=r"unknown agv_env id 'agv_env/Nope-v0'; valid choices: agv_env/Tracking-v0"):
        register_rllib_envs(["agv_env/Nope-v0"])


def test_registered_creator_passes_env_config_to_gym_make() -> None:
    from ray.rllib.env.env_context import EnvContext
    from ray.tune.registry import ENV_CREATOR, _global_registry

    ids = register_rllib_envs()
    assert set(ENV_IDS) <= set(ids)
    creator = _global_registry.get(ENV_CREATOR, "agv_env/Circle-v0")
    # RLlib hands the creator an EnvContext (a dict with worker attributes)
    env = creator(EnvContext({"action_mode": "setpoint", "horizon": 3.0}, worker_index=1))
    assert env.unwrapped.config["action_mode"] == "setpoint"
    assert env.unwrapped.config["scenario"] == "circle"
    obs, _ = env.reset(seed=0)
    assert obs.shape == env.observation_space.shape
    with pytest.raises(ValueError, match="action_mode"):  # the env's own validation, unchanged
        EnvCreator("agv_env/Circle-v0")({"action_mode": "torque"})


@pytest.mark.slow
def test_rllib_ppo_trains_on_an_agv_id() -> None:
    """A short RLlib PPO run (new API stack, in-process env runner) on RandomRoad-v0: it samples
    whole batches from the env, updates the policy, and its module acts in the env's spaces."""
    import ray
    import torch
    from ray.rllib.algorithms.ppo import PPOConfig

    register_rllib_envs(["agv_env/RandomRoad-v0"])
    ray.init(num_cpus=1, include_dashboard=False, log_to_driver=False)
    algo = None
    try:
        config = (
            PPOConfig()
            .environment("agv_env/RandomRoad-v0", env_config={"horizon": 1.0, "randomize": True})
            .env_runners(num_env_runners=0, num_envs_per_env_runner=2, rollout_fragment_length=100)
            .training(train_batch_size_per_learner=400, minibatch_size=100, num_epochs=2, lr=3e-4)
            .rl_module(model_config={"fcnet_hiddens": [32, 32]})
            .debugging(seed=0)
        )
        algo = config.build_algo()
        module = algo.get_module()
        before = [p.detach().clone() for p in module.parameters()]
        for _ in range(2):
            result = algo.train()
        after = list(module.parameters())
        assert result["num_env_steps_sampled_lifetime"] >= 800
        # 1 s episodes at 100 Hz: RLlib saw them end (at the env's own horizon at the latest)
        runners = result["env_runners"]
        assert runners["episode_len_max"] <= 100 and runners["num_episodes_lifetime"] >= 8
        assert np.isfinite(result["env_runners"]["episode_return_mean"])
        assert any(not torch.equal(a, b) for a, b in zip(before, after, strict=True))
        obs_space = algo.env_runner.env.single_observation_space
        assert obs_space.shape == (19,)
    finally:
        if algo is not None:
            algo.stop()
        ray.shutdown()
