"""`agv train --algo sac|td3`: the same guarantees as PPO's (tests/cli/test_train.py): a short
run retrains to the same weights, and a SIGKILLed run resumes with its replay buffer and ends bit
for bit where the uninterrupted one does. SAC's runs here have the smoothness terms of train/smooth.py
on, mirrored episodes (train/mirror.py, whose draws a checkpoint carries) and a fine copy of the
lateral error (train/fine.py), TD3's the low-pass
filtered observation fields of train/lowpass.py (whose state a checkpoint carries mid-episode), so
a resume that forgot any of them would differ."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from tests.cli.test_train import _assert_same, _run_dir

ROOT = Path(__file__).resolve().parents[2]
ALGOS = ("sac", "td3")
CONFIG = {"total_timesteps": 3200, "n_envs": 4, "batch_size": 64, "horizon": 2.0, "learning_starts": 200,
          "buffer_size": 5000, "net_arch": [32, 32], "checkpoint_every": 400, "eval_every": 1600, "eval_episodes": 2,
          "progress_bar": False}
EXTRA = {"sac": {"smooth_temporal": 0.1, "smooth_spatial": 0.1, "mirror": 0.5, "obs_fine": {"lateral_error": 0.1}},
         "td3": {"obs_lowpass": {"lateral_error": 0.3, "speed_error": 1.0}}}


def _config(tmp: Path, algo: str) -> Path:
    cfg = tmp / f"{algo}.json"
    cfg.write_text(json.dumps({**CONFIG, **EXTRA[algo], "algo": algo, "out": str(tmp / "runs")}))
    return cfg


def _train(tmp: Path, algo: str) -> Path:
    subprocess.run([sys.executable, "-m", "train.cli", "train", "--config", str(_config(tmp, algo))], cwd=ROOT,
                   check=True, capture_output=True, timeout=600)
    return _run_dir(tmp / "runs")


def _final_state(run: Path, algo: str) -> dict[str, object]:
    """Weights (actor, critics, targets), every optimizer, SAC's temperature, the replay buffer,
    the update count, VecNormalize's statistics and the RNG states of the last checkpoint."""
    import pickle

    from train.learn import algorithm_class

    model = algorithm_class(algo).load(run / "model.zip", device="cpu")
    latest = run / "checkpoints" / json.loads((run / "latest.json").read_text())["checkpoint"]
    model.load_replay_buffer(latest / "replay_buffer.pkl")
    buf = model.replay_buffer
    with open(run / "vecnormalize.pkl", "rb") as fh:
        norm = pickle.load(fh)
    state: dict[str, object] = {
        "policy": model.policy.state_dict(), "actor_opt": model.actor.optimizer.state_dict(),
        "critic_opt": model.critic.optimizer.state_dict(), "num_timesteps": model.num_timesteps,
        "n_updates": model._n_updates, "last_obs": model._last_obs,
        "buffer": {"pos": buf.pos, "full": buf.full, "obs": buf.observations, "actions": buf.actions,
                   "rewards": buf.rewards, "dones": buf.dones},
        "obs_rms": (norm.obs_rms.mean, norm.obs_rms.var, norm.obs_rms.count),
        "rng": json.loads((latest / "state.json").read_text())["rng"]}
    if algo == "sac":
        state["log_ent_coef"] = model.log_ent_coef.detach().clone()
        state["ent_opt"] = model.ent_coef_optimizer.state_dict()
    return state


@pytest.fixture(scope="module")
def uninterrupted_runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    return {algo: _train(tmp_path_factory.mktemp(f"uninterrupted-{algo}"), algo) for algo in ALGOS}


@pytest.fixture(scope="module")
def uninterrupted(uninterrupted_runs: dict[str, Path]) -> dict[str, dict[str, object]]:
    return {algo: _final_state(run, algo) for algo, run in uninterrupted_runs.items()}


@pytest.mark.slow
@pytest.mark.parametrize("algo", ALGOS)
def test_export_drops_the_optimizer_moments_and_keeps_the_policy(tmp_path: Path, algo: str,
                                                                uninterrupted_runs: dict[str, Path]) -> None:
    """What ships is half a SAC / TD3 model zip (256 x 256 nets: 1.5 of 3.2 MB) and acts the same."""
    import zipfile

    import torch

    from train.learn import algorithm_class
    from train.trained import export_policy, load_policy

    run = uninterrupted_runs[algo]
    shipped = export_policy(run, tmp_path / "shipped")
    full, small = zipfile.ZipFile(run / "model.zip"), zipfile.ZipFile(shipped / "model.zip")
    assert full.namelist() == small.namelist()
    for name in full.namelist():
        if name.endswith("optimizer.pth"):
            state = torch.load(small.open(name), weights_only=True)
            assert state["state"] == {} and torch.load(full.open(name), weights_only=True)["state"]
        else:
            assert small.read(name) == full.read(name), name
    assert (shipped / "model.zip").stat().st_size < 0.8 * (run / "model.zip").stat().st_size
    a = algorithm_class(algo).load(run / "model.zip", device="cpu")
    b = algorithm_class(algo).load(shipped / "model.zip", device="cpu")
    obs = np.random.default_rng(0).normal(size=(64, a.observation_space.shape[0])).astype(np.float32)
    np.testing.assert_array_equal(a.predict(obs, deterministic=True)[0], b.predict(obs, deterministic=True)[0])
    raw = obs[:, :19]  # a run with obs_lowpass appends its filtered fields itself
    np.testing.assert_array_equal(load_policy(run).predict(raw)[0], load_policy(shipped).predict(raw)[0])


@pytest.mark.slow
@pytest.mark.parametrize("algo", ALGOS)
def test_same_seed_and_config_retrain_to_the_same_weights(tmp_path: Path, algo: str,
                                                          uninterrupted: dict[str, dict[str, object]]) -> None:
    run = _train(tmp_path, algo)
    record = json.loads((run / "training.json").read_text())
    assert record["args"]["algo"] == algo and record["num_timesteps"] == 3200
    assert {"torch", "stable_baselines3", "numpy", "agv_env"} <= set(record["machine"])
    assert (run / "eval" / "evaluations.npz").exists() and any((run / "tb").rglob("events.out.tfevents.*"))
    _assert_same(_final_state(run, algo), uninterrupted[algo])


@pytest.mark.slow
@pytest.mark.parametrize("algo", ALGOS)
def test_sigkilled_run_resumes_with_its_replay_buffer_bit_for_bit(tmp_path: Path, algo: str,
                                                                  uninterrupted: dict[str, dict[str, object]]) -> None:
    cmd = [sys.executable, "-m", "train.cli", "train", "--config", str(_config(tmp_path, algo))]
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    latest, deadline = None, time.time() + 180
    while time.time() < deadline and latest is None:
        runs = list((tmp_path / "runs").glob("*")) if (tmp_path / "runs").exists() else []
        if runs and (runs[0] / "latest.json").exists():
            steps = int(json.loads((runs[0] / "latest.json").read_text())["num_timesteps"])
            latest = steps if steps >= 800 else None  # past learning_starts: updates to lose
        time.sleep(0.02)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert latest is not None and latest < 3200, "the run ended before it could be killed"
    run = _run_dir(tmp_path / "runs")
    assert not (run / "model.zip").exists()
    res = subprocess.run([sys.executable, "-m", "train.cli", "train", "--resume", str(run)], cwd=ROOT,
                         capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr
    assert json.loads((run / "training.json").read_text())["resumed"]
    _assert_same(_final_state(run, algo), uninterrupted[algo])
    assert np.load(run / "eval" / "evaluations.npz")["timesteps"].tolist() == [1600, 3200]


def test_off_policy_fields_are_checked() -> None:
    from train.cli import main

    assert main(["train", "--algo", "dqn"]) == 2
    assert main(["train", "--algo", "sac", "--tau", "0"]) == 2
    assert main(["train", "--algo", "td3", "--action-noise", "-1"]) == 2
    assert main(["train", "--algo", "sac", "--gradient-steps", "0"]) == 2
    assert main(["train", "--algo", "sac", "--smooth-temporal", "-0.1"]) == 2
    assert main(["train", "--algo", "sac", "--smooth-spatial", "nan"]) == 2
    assert main(["train", "--algo", "td3", "--smooth-sigma", "0"]) == 2
    assert main(["train", "--algo", "ppo", "--smooth-temporal", "0.1"]) == 2
    assert main(["train", "--algo", "sac", "--obs-lowpass", '{"lateral_eror": 1.0}']) == 2
    assert main(["train", "--algo", "sac", "--obs-lowpass", '{"lateral_error": 0}']) == 2


@pytest.mark.slow
@pytest.mark.parametrize("algo", ALGOS)
def test_rl_zoo_trains_sac_and_td3_on_the_ids_with_the_shipped_hyperparams(tmp_path: Path, algo: str) -> None:
    conf = ROOT / "train" / "hyperparams" / f"{algo}.yml"
    res = subprocess.run([sys.executable, "-m", "rl_zoo3.train", "--algo", algo, "--env", "agv_env/Tracking-v0",
                          "--gym-packages", "agv_env", "-conf", str(conf), "-n", "600", "--seed", "0",
                          "--eval-freq", "-1", "-params", "learning_starts:200", "--log-folder", str(tmp_path)],
                         capture_output=True, text=True, timeout=600, cwd=tmp_path)
    assert res.returncode == 0, res.stderr[-2000:]
    (run,) = (tmp_path / algo).iterdir()
    assert (run / "agv_env-Tracking-v0.zip").exists()


@pytest.mark.parametrize(("algo", "arch"), [("sac", {"pi": [24, 24, 24], "qf": [16]}),
                                            ("td3", {"pi": [24, 24, 24], "qf": [16]}),
                                            ("ppo", {"pi": [24, 24, 24], "vf": [16]})])
def test_net_arch_per_network_builds_each_network_as_given_and_survives_a_save(
        tmp_path: Path, algo: str, arch: dict[str, list[int]]) -> None:
    import gymnasium as gym
    import torch

    from train.learn import TrainArgs, algorithm_class, algorithm_kwargs, validate

    args = TrainArgs(algo=algo, net_arch=arch, n_envs=1, n_steps=32, batch_size=32, buffer_size=100)
    validate(args)
    env = gym.make("agv_env/Tracking-v0")
    model = algorithm_class(algo)("MlpPolicy", env, **algorithm_kwargs(args, env.action_space), device="cpu")
    model.save(tmp_path / "model.zip")
    loaded = algorithm_class(algo).load(tmp_path / "model.zip", device="cpu")
    def hidden(net: torch.nn.Module, ends_in_output: bool) -> list[int]:  # the hidden layers' widths
        widths = [m.out_features for m in net if isinstance(m, torch.nn.Linear)]
        return widths[:-1] if ends_in_output else widths

    for policy in (model.policy, loaded.policy):
        if algo == "ppo":
            nets = {"pi": (policy.mlp_extractor.policy_net, False), "vf": (policy.mlp_extractor.value_net, False)}
        elif algo == "sac":
            nets = {"pi": (policy.actor.latent_pi, False), "qf": (policy.critic.q_networks[0], True)}
        else:  # TD3's actor is one Sequential that ends in the action layer
            nets = {"pi": (policy.actor.mu, True), "qf": (policy.critic.q_networks[0], True)}
        assert {key: hidden(*net) for key, net in nets.items()} == arch
    env.close()


def test_a_net_arch_dict_must_name_the_algorithms_networks(tmp_path: Path) -> None:
    from train.cli import main
    from train.learn import TrainArgs, validate

    with pytest.raises(ValueError, match=r"net_arch for sac as a dict needs exactly the keys \['pi', 'qf'\], "
                                         r"got \['pi', 'vf'\]"):
        validate(TrainArgs(algo="sac", net_arch={"pi": [8], "vf": [8]}))
    with pytest.raises(ValueError, match=r"\['pi', 'vf'\], got \['pi'\]"):
        validate(TrainArgs(algo="ppo", net_arch={"pi": [8]}))
    with pytest.raises(ValueError, match=r"net_arch\['qf'\] must be a list of layer widths, got 8"):
        validate(TrainArgs(algo="td3", net_arch={"pi": [8], "qf": 8}))
    cfg = tmp_path / "bad.json"
    cfg.write_text(json.dumps({"algo": "td3", "net_arch": {"actor": [8], "critic": [8]}, "out": str(tmp_path)}))
    assert main(["train", "--config", str(cfg)]) == 2
    assert not any(tmp_path.glob("*/args.json"))  # refused before a run folder is made


def test_sac_target_entropy_sets_the_temperatures_target_per_action_dimension() -> None:
    """-1 per dimension is SB3's 'auto'; a lower target makes the temperature fall faster from
    the same start (same seed, same updates otherwise); the field is SAC's alone."""
    import gymnasium as gym

    from train.learn import TrainArgs, algorithm_class, algorithm_kwargs, validate

    temperatures = {}
    for target in (-1.0, -3.0):
        args = TrainArgs(algo="sac", target_entropy=target, net_arch=[16], batch_size=32, buffer_size=1000,
                         learning_starts=100)
        validate(args)
        env = gym.make("agv_env/Tracking-v0", horizon=2.0)
        model = algorithm_class("sac")("MlpPolicy", env, **algorithm_kwargs(args, env.action_space), seed=0,
                                       device="cpu")
        assert model.target_entropy == target * 2  # two action dimensions
        model.learn(300)
        temperatures[target] = model.log_ent_coef.exp().item()
        env.close()
    assert temperatures[-3.0] < temperatures[-1.0]
    for algo in ("ppo", "td3"):
        with pytest.raises(ValueError, match=f"target_entropy is SAC's .*not {algo}'s"):
            validate(TrainArgs(algo=algo, target_entropy=-3.0))
    with pytest.raises(ValueError, match="target_entropy must be a finite number, got nan"):
        validate(TrainArgs(algo="sac", target_entropy=float("nan")))
