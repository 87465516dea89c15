"""The rl-baselines3-zoo files (train/hyperparams/*.yml) say what the shipped recipes say: each
``agv_env/Tracking-v0`` entry has its config's hyperparameters and exactly the env keyword
arguments ``agv train`` builds from it, so a zoo run trains on the recipe's envs. The zoo runs
themselves are in test_train.py and test_train_off_policy.py."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from train.learn import OFF_POLICY, LinearSchedule, TrainArgs, algorithm_kwargs, args_from_namespace, run_env_kwargs
from train.trained import shipped_config

ROOT = Path(__file__).resolve().parents[2]
ALGOS = ("ppo", "sac", "td3")  # each file holds its algorithm's shipped voltage recipe
# no zoo key: a file that cannot carry them says so
SMOOTHNESS = ("smooth_temporal", "smooth_spatial", "obs_lowpass", "obs_fine", "mirror", "symmetrize")


def _zoo(args: TrainArgs) -> dict[str, Any]:
    """The zoo entry that builds the same SB3 model as ``agv train``: its constructor arguments
    (:func:`train.learn.algorithm_kwargs`, so a new one shows up here), the normalization and
    the env keyword arguments, with the two objects written as the zoo writes them."""
    from gymnasium import spaces

    kwargs = algorithm_kwargs(args, spaces.Box(-1.0, 1.0, (2,)))
    lr = kwargs["learning_rate"]
    kwargs["learning_rate"] = ["linear", lr.start] if isinstance(lr, LinearSchedule) else lr
    if kwargs.pop("action_noise", None) is not None:  # TD3's NormalActionNoise of std action_noise
        kwargs.update(noise_type="normal", noise_std=args.action_noise)
    normalize = True if args.algo not in OFF_POLICY else "{'norm_obs': True, 'norm_reward': False}"
    return {"n_envs": args.n_envs, "n_timesteps": args.total_timesteps, "policy": "MlpPolicy",
            "normalize": normalize, **kwargs, "env_kwargs": run_env_kwargs(args)}


def _plain(obj: Any) -> Any:
    """JSON's view (tuples as lists), so YAML's and Python's values compare."""
    return json.loads(json.dumps(obj))


def _close(a: Any, b: Any, where: str) -> None:
    if isinstance(a, dict) and isinstance(b, dict):
        assert set(a) == set(b), f"{where}: keys {sorted(set(a) ^ set(b))} differ"
        for k in a:
            _close(a[k], b[k], f"{where}.{k}")
    elif isinstance(a, list) and isinstance(b, list):
        assert len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b)):
            _close(x, y, f"{where}[{i}]")
    elif isinstance(a, float) or isinstance(b, float):
        assert np.isclose(float(a), float(b), rtol=1e-9, atol=0.0), f"{where}: {a!r} != {b!r}"
    else:
        assert a == b, f"{where}: {a!r} != {b!r}"


@pytest.mark.parametrize("algo", ALGOS)
def test_each_zoo_file_holds_its_shipped_recipe(algo: str) -> None:
    args = args_from_namespace(argparse.Namespace(config=str(shipped_config(algo, "voltage"))))
    assert args.algo == algo
    text = (ROOT / "train" / "hyperparams" / f"{algo}.yml").read_text()
    zoo = yaml.safe_load(text)  # anchors, merge keys and !!float, as rl_zoo3 reads them
    entry = dict(zoo["agv_env/Tracking-v0"])
    entry["policy_kwargs"] = eval(entry["policy_kwargs"], {"dict": dict})  # as rl_zoo3 does
    if isinstance(entry["learning_rate"], str):  # rl_zoo3's "lin_<start>": linear from start to 0
        schedule, start = entry["learning_rate"].split("_")
        entry["learning_rate"] = [{"lin": "linear"}.get(schedule, schedule), float(start)]
    want = _plain(_zoo(args))
    _close(_plain(entry), want, f"{algo}.yml agv_env/Tracking-v0")
    for name in SMOOTHNESS:
        if getattr(args, name):
            assert name in text, f"{algo}.yml must say that the zoo cannot apply the recipe's {name}"
    # the single-scenario ids: the recipe's hyperparameters on their own env
    for env_id, other in zoo.items():
        if env_id != "agv_env/Tracking-v0":
            assert {k: v for k, v in other.items() if k != "env_kwargs"} == \
                   {k: v for k, v in zoo["agv_env/Tracking-v0"].items() if k != "env_kwargs"}, env_id


def test_the_check_sees_a_drifted_file() -> None:
    args = args_from_namespace(argparse.Namespace(config=str(shipped_config("sac", "voltage"))))
    entry = _plain(_zoo(args))
    drifted = {**entry, "env_kwargs": {**entry["env_kwargs"], "max_slip_angle": 0.5}}
    with pytest.raises(AssertionError, match="max_slip_angle"):
        _close(drifted, entry, "sac")
    with pytest.raises(AssertionError, match="reward_shapes"):
        _close({**entry, "env_kwargs": {k: v for k, v in entry["env_kwargs"].items() if k != "reward_shapes"}},
               entry, "sac")
