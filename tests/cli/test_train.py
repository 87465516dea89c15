"""`agv train`: a PPO smoke run, save/load/predict, and a SIGKILLed run that resumes (small, fast)."""

from __future__ import annotations

import hashlib
import json
import os
import re
import shlex
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from train.cli import main
from train.trained import SHIPPED_FILES, policy_dir

ROOT = Path(__file__).resolve().parents[2]
SMALL = ["--n-envs", "8", "--n-steps", "64", "--batch-size", "256", "--n-epochs", "2", "--horizon", "2",
         "--eval-episodes", "2", "--no-progress-bar"]


def _run_dir(out: Path) -> Path:
    (run,) = [p for p in out.iterdir() if p.is_dir()]
    return run


@pytest.mark.slow
def test_ppo_smoke_run_saves_loads_and_predicts(tmp_path: Path) -> None:
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecNormalize

    from agv_env.sb3 import TrackingVecEnv

    assert main(["train", *SMALL, "--total-timesteps", "1024", "--checkpoint-every", "512", "--eval-every", "512",
                 "--out", str(tmp_path)]) == 0
    run = _run_dir(tmp_path)
    args = json.loads((run / "args.json").read_text())
    assert args["total_timesteps"] == 1024 and args["scenario"] == ["random_road"]
    assert json.loads((run / "latest.json").read_text())["num_timesteps"] == 1024
    assert (run / "eval" / "evaluations.npz").exists() and any((run / "tb").rglob("events.out.tfevents.*"))
    assert not [p for p in run.rglob(".*") if p.is_file()]  # no temporaries left
    record = json.loads((run / "training.json").read_text())
    assert record["command"].startswith("agv train ") and "--total-timesteps 1024" in record["command"]
    assert record["num_timesteps"] == 1024 and record["wall_s"] > 0 and record["machine"]["cpu_count"] >= 1
    assert (run / "curve.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert main(["export", str(run), str(tmp_path / "shipped")]) == 0
    assert sorted(p.name for p in (tmp_path / "shipped").iterdir()) == sorted(SHIPPED_FILES)
    assert main(["export", str(tmp_path / "shipped" / "none"), str(tmp_path / "x")]) == 2
    venv = VecNormalize.load(str(run / "vecnormalize.pkl"), TrackingVecEnv(2, scenario="circle", horizon=2.0))
    venv.training = False
    model = PPO.load(run / "model.zip", device="cpu")
    assert model.num_timesteps == 1024
    obs = venv.reset()
    action, _ = model.predict(obs, deterministic=True)
    assert action.shape == (2, 2) and np.all(np.isfinite(action))
    # the loaded policy normalizes inside: on raw observations it acts as SB3 does on normalized ones
    from agv_env.evaluation import rollout
    from train.trained import load_policy

    policy = load_policy(run)
    raw = venv.get_original_obs()
    np.testing.assert_array_equal(policy.predict(raw)[0], action)
    np.testing.assert_array_equal(policy.predict(raw[0])[0], model.predict(obs[0], deterministic=True)[0])
    traces = rollout(policy, [0, 1], scenario="circle", horizon=1.0)  # like any controller
    assert np.all(np.isfinite(traces["lateral_error"]))
    with pytest.raises(ValueError, match="non-finite"):
        policy.predict(np.full(19, np.nan, np.float32))
    with pytest.raises(ValueError, match=r"no model\.zip"):
        load_policy(tmp_path / "missing")


@pytest.mark.slow
def test_saved_normalization_is_the_statistics_of_what_training_saw(tmp_path: Path,
                                                                    monkeypatch: pytest.MonkeyPatch) -> None:
    """The VecNormalize statistics a run saves (and its policy normalizes with) are the running
    mean and variance of the raw observations the training env produced, recomputed here from
    a record of them, not read back from the same file."""
    from agv_env.sb3 import TrackingVecEnv
    from train.learn import TrainArgs, train
    from train.trained import load_policy

    seen: list[np.ndarray] = []
    real_reset, real_step = TrackingVecEnv.reset, TrackingVecEnv.step_wait

    def reset(self):  # type: ignore[no-untyped-def]
        obs = real_reset(self)
        if self.num_envs == 8:  # the training env (the evaluation env has 2)
            seen.append(obs.copy())
        return obs

    def step_wait(self):  # type: ignore[no-untyped-def]
        out = real_step(self)
        if self.num_envs == 8:
            seen.append(out[0].copy())
        return out

    monkeypatch.setattr(TrackingVecEnv, "reset", reset)
    monkeypatch.setattr(TrackingVecEnv, "step_wait", step_wait)
    args = TrainArgs(total_timesteps=1024, n_envs=8, n_steps=64, batch_size=256, n_epochs=1, horizon=2.0,
                     checkpoint_every=512, eval_every=512, eval_episodes=2, progress_bar=False, out=str(tmp_path))
    run = train(args)
    data = np.concatenate(seen).astype(np.float64)
    assert len(data) == 8 + 1024  # the reset, then every step of every sub-env
    # RunningMeanStd starts at mean 0, var 1, count 1e-4 and merges batches by Chan's formula
    eps, n = 1e-4, len(data)
    mean, var = data.mean(axis=0), data.var(axis=0)
    want_mean = n * mean / (n + eps)
    want_var = (eps * 1.0 + n * var + (mean**2) * eps * n / (n + eps)) / (n + eps)
    policy = load_policy(run)
    rms = policy.normalization.obs_rms
    assert rms.count == pytest.approx(n + eps, abs=1e-9)
    # (VecNormalize averages each float32 batch in float32: agreement to float32's precision)
    np.testing.assert_allclose(rms.mean, want_mean, rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(rms.var, want_var, rtol=1e-6, atol=1e-7)
    # and the policy applies them: (obs - mean) / sqrt(var + 1e-8), clipped at 10
    raw = data[-8:].astype(np.float32)
    expected = np.clip((raw - want_mean) / np.sqrt(want_var + 1e-8), -10.0, 10.0)
    np.testing.assert_allclose(policy.normalize(raw), expected, rtol=1e-5, atol=1e-5)
    # without the statistics the policy is refused, unless asked for raw observations
    (run / "vecnormalize.pkl").unlink()
    with pytest.raises(ValueError, match=r"no vecnormalize\.pkl"):
        load_policy(run)
    assert load_policy(run, normalized=False).normalization is None


def test_train_rejects_bad_arguments(tmp_path: Path) -> None:
    assert main(["train", "--scenario", "moon", "--out", str(tmp_path)]) == 2
    assert main(["train", "--batch-size", "100000", "--n-envs", "2", "--n-steps", "8", "--out", str(tmp_path)]) == 2
    bad = tmp_path / "cfg.json"
    bad.write_text(json.dumps({"n_envs": 4, "learning_rat": 1e-3}))
    assert main(["train", "--config", str(bad), "--out", str(tmp_path)]) == 2
    assert main(["train", "--resume", str(tmp_path / "nothing")]) == 2
    assert not [p for p in tmp_path.iterdir() if p.is_dir()]  # no run folder was started


@pytest.mark.parametrize(("field", "value", "message"), [
    ("learning_rate", 0.0, r"learning_rate must be a finite number > 0, got 0\.0"),
    ("learning_rate", float("nan"), r"learning_rate must be a finite number > 0, got nan"),
    ("gamma", 1.5, r"gamma must be a discount factor in \(0, 1\], got 1\.5"),
    ("gamma", True, r"gamma must be a finite number, got True"),
    ("gae_lambda", -0.1, r"gae_lambda must be in \[0, 1\], got -0\.1"),
    ("clip_range", -0.2, r"clip_range must be a finite number > 0"),
    ("ent_coef", float("inf"), r"ent_coef must be a finite number >= 0, got inf"),
    ("log_std_init", float("nan"), r"log_std_init must be a finite number, got nan"),
    ("net_arch", [64, -1], r"net_arch\[1\] \(a layer width\) must be an integer >= 1, got -1"),
    ("net_arch", [64, 32.5], r"net_arch\[1\] \(a layer width\) must be an integer >= 1, got 32\.5"),
    ("net_arch", {"pi": [8, 0], "vf": [8]}, r"net_arch\['pi'\]\[1\] \(a layer width\) must be an integer >= 1"),
])
def test_train_refuses_an_out_of_range_hyperparameter_naming_it(tmp_path: Path, field: str, value: object,
                                                                 message: str) -> None:
    """What SB3 and torch would take silently (a discount of 1.5) or fail on deep in a run (a
    negative layer width) is refused before a run folder is made."""
    from train.learn import TrainArgs, validate

    with pytest.raises(ValueError, match=message):
        validate(TrainArgs(**{field: value}))  # type: ignore[arg-type]
    cfg = tmp_path / "bad.json"
    cfg.write_text(json.dumps({field: value, "out": str(tmp_path)}, allow_nan=True))
    assert main(["train", "--config", str(cfg)]) == 2
    assert not [p for p in tmp_path.iterdir() if p.is_dir()]


def test_net_arch_may_have_no_hidden_layer() -> None:
    from train.learn import TrainArgs, validate

    validate(TrainArgs(net_arch=[]))  # a linear policy: SB3 builds it
    validate(TrainArgs(algo="sac", net_arch={"pi": [], "qf": [8]}))


def test_randomize_scale_sets_the_training_vehicles_ranges_and_refuses_bad_ones(tmp_path: Path) -> None:
    """``randomize_scale`` multiplies the nominal vehicle: the training sub-envs draw cornering
    stiffness down to 0.4x (randomize=True's 0.5x is the floor without it), the other fields keep
    their default ranges; bad scales are refused before a run folder exists."""
    from agv_env import VehicleParams
    from train.learn import TrainArgs, run_vec_env, validate

    nominal = VehicleParams.preset("thesis")
    args = TrainArgs(randomize_scale={"cornering_stiffness_front": [0.4, 1.0]}, n_envs=256)
    validate(args)
    env = run_vec_env(args, 256)
    env.seed(3)
    env.reset()
    drawn = env.get_attr("params")
    front = np.array([p.cornering_stiffness_front for p in drawn]) / nominal.cornering_stiffness_front
    rear = np.array([p.cornering_stiffness_rear for p in drawn]) / nominal.cornering_stiffness_rear
    mass = np.array([p.mass for p in drawn]) / nominal.mass
    assert front.min() < 0.45 and 0.4 <= front.min() and front.max() <= 1.0
    assert 0.5 <= rear.min() < 0.55 and rear.max() <= 1.0
    assert 0.9 <= mass.min() and mass.max() <= 1.1
    env.close()
    for bad in ('{"cornering_stiffness_front": [0, 1]}', '{"cornering_stiffness_front": [1, 0.5]}',
                '{"tyre": [0.5, 1]}', '{"mass": 2}'):
        assert main(["train", "--randomize-scale", bad, "--out", str(tmp_path)]) == 2
    assert main(["train", "--randomize-scale", '{"mass": [0.5, 1]}', "--no-randomize", "--out", str(tmp_path)]) == 2
    assert not list(tmp_path.iterdir())


SHIPPED_PPO = policy_dir("ppo", "voltage", 0).parent


@pytest.mark.slow
def test_init_from_starts_from_the_named_seeds_weights_and_statistics(tmp_path: Path) -> None:
    """A fine-tuning stage: ``--init-from`` with ``{seed}`` loads that seed's shipped weights (the
    policy before the first update is the source's) and continues its observation statistics;
    training.json records the folder and the hash of its model."""
    import pickle

    import torch

    from train.learn import TrainArgs, init_source, run_vec_env, warm_start

    source = SHIPPED_PPO / "s1"
    assert main(["train", *SMALL, "--action-mode", "voltage", "--seed", "1", "--total-timesteps", "512",
                 "--checkpoint-every", "512", "--eval-every", "512", "--out", str(tmp_path / "ft"),
                 "--init-from", str(SHIPPED_PPO / "s{seed}")]) == 0
    run = _run_dir(tmp_path / "ft")
    record = json.loads((run / "training.json").read_text())
    digest = hashlib.sha256((source / "model.zip").read_bytes()).hexdigest()
    assert record["init_from"] == {"path": str(source), "model_sha256": digest}
    with open(source / "vecnormalize.pkl", "rb") as f:
        before = pickle.load(f).obs_rms.count
    with open(run / "vecnormalize.pkl", "rb") as f:
        after = pickle.load(f).obs_rms.count
    assert after == before + 8 + 512  # the reset's 8 observations, then 512 steps: continued, not restarted
    assert main(["train", "--resume", str(run)]) == 0  # a resumed session keeps the record of its start
    assert json.loads((run / "training.json").read_text())["init_from"] == record["init_from"]

    # before any update the networks are the source's, tensor for tensor (actors, critics and
    # their targets for SAC and TD3)
    from stable_baselines3.common.vec_env import VecNormalize

    from train.learn import algorithm_class, algorithm_kwargs

    for algo in ("ppo", "sac", "td3"):
        folder = policy_dir(algo, "voltage", 0)
        shipped_args = json.loads((folder / "args.json").read_text())
        args = TrainArgs(algo=algo, action_mode="voltage", seed=0, n_envs=2, batch_size=256,
                         net_arch=shipped_args["net_arch"], obs_lowpass=shipped_args.get("obs_lowpass", {}),
                         init_from=str(folder.parent / "s{seed}"))
        env = VecNormalize(run_vec_env(args, 2))
        model = algorithm_class(algo)("MlpPolicy", env, **algorithm_kwargs(args, env.action_space), device="cpu",
                                      seed=0)
        warm_start(model, env, init_source(args))
        source = algorithm_class(algo).load(folder / "model.zip", device="cpu")
        shipped = source.policy.state_dict()
        assert model.policy.state_dict().keys() == shipped.keys()
        for name, tensor in model.policy.state_dict().items():
            assert torch.equal(tensor, shipped[name]), (algo, name)
        if algo == "sac":  # the temperature goes on from the source's, not SB3's fresh 1.0
            assert torch.equal(model.log_ent_coef.detach(), source.log_ent_coef.detach())
            assert float(model.log_ent_coef.detach().exp()) < 0.1
        env.close()


def test_init_from_refuses_what_does_not_fit_naming_it(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = str(tmp_path / "runs")
    cases = [(["--init-from", str(tmp_path / "none")], "no model.zip or vecnormalize.pkl"),
             (["--algo", "sac", "--init-from", str(SHIPPED_PPO / "s0")], "holds a ppo model; this run trains sac"),
             (["--net-arch", "32", "32", "--init-from", str(SHIPPED_PPO / "s0")],
              r"its networks \(\[64, 64\]\) do not match this run's net_arch \[32, 32\]")]
    for flags, message in cases:
        argv = ["train", *SMALL, "--action-mode", "voltage", "--total-timesteps", "256", *flags, "--out", out]
        assert main(argv) == 2
        assert re.search(message, capsys.readouterr().err), message
    assert not (tmp_path / "runs").exists() or not list((tmp_path / "runs").iterdir())  # no run folder left


CONFIG = {"total_timesteps": 8192, "n_envs": 8, "n_steps": 64, "batch_size": 256, "n_epochs": 2, "horizon": 2.0,
          "checkpoint_every": 512, "eval_every": 4096, "eval_episodes": 2, "progress_bar": False}


def _config(tmp_path: Path) -> Path:
    cfg = tmp_path / "run.json"
    cfg.write_text(json.dumps({**CONFIG, "out": str(tmp_path / "runs")}))
    return cfg


def _start_run(tmp_path: Path, min_checkpoint: int) -> tuple[subprocess.Popen[bytes], int | None]:
    """Start an 8192-step training run; return once it has a checkpoint of at least
    ``min_checkpoint`` steps (with that count), or after 120 s (with None)."""
    cmd = [sys.executable, "-m", "train.cli", "train", "--config", str(_config(tmp_path))]
    # a shell without job control (`make test &`, a CI runner's script) starts its background jobs
    # with SIGINT ignored, and an ignored signal stays ignored across exec: the run would never see
    # Ctrl-C. A handler installed here is reset to the default on exec, so the run gets its
    # KeyboardInterrupt wherever the suite was started from.
    handler = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    finally:
        signal.signal(signal.SIGINT, handler)
    deadline = time.time() + 120
    while time.time() < deadline:
        runs = [p for p in (tmp_path / "runs").glob("*") if p.is_dir()] if (tmp_path / "runs").exists() else []
        if runs and (runs[0] / "latest.json").exists():
            latest = int(json.loads((runs[0] / "latest.json").read_text())["num_timesteps"])
            if latest >= min_checkpoint:
                return proc, latest
        time.sleep(0.02)
    return proc, None


def _final_state(run: Path) -> dict[str, object]:
    """What a finished run ends with: the policy's and the optimizer's state dicts, the model's last
    observation, the VecNormalize statistics and every RNG state of the last checkpoint."""
    import pickle

    from stable_baselines3 import PPO

    model = PPO.load(run / "model.zip", device="cpu")
    with open(run / "vecnormalize.pkl", "rb") as fh:
        norm = pickle.load(fh)
    latest = json.loads((run / "latest.json").read_text())["checkpoint"]
    rng = json.loads((run / "checkpoints" / latest / "state.json").read_text())["rng"]
    return {"policy": model.policy.state_dict(), "optimizer": model.policy.optimizer.state_dict(),
            "last_obs": model._last_obs, "num_timesteps": model.num_timesteps,
            "obs_rms": (norm.obs_rms.mean, norm.obs_rms.var, norm.obs_rms.count),
            "ret_rms": (norm.ret_rms.mean, norm.ret_rms.var, norm.ret_rms.count), "rng": rng}


def _assert_same(a: object, b: object, where: str = "") -> None:
    """Bit-for-bit equality of nested dicts, sequences, tensors and arrays."""
    import torch

    if isinstance(a, dict):
        assert isinstance(b, dict) and a.keys() == b.keys(), where
        for k in a:
            _assert_same(a[k], b[k], f"{where}/{k}")
    elif isinstance(a, (list, tuple)):
        assert isinstance(b, (list, tuple)) and len(a) == len(b), where
        for k, (x, y) in enumerate(zip(a, b)):
            _assert_same(x, y, f"{where}[{k}]")
    elif isinstance(a, torch.Tensor):
        assert torch.equal(a, b), where
    elif isinstance(a, np.ndarray):
        np.testing.assert_array_equal(a, b, err_msg=where)
    else:
        assert a == b, where


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory: pytest.TempPathFactory) -> dict[str, object]:
    """The final state of the 8192-step run of :data:`CONFIG`, left uninterrupted."""
    tmp = tmp_path_factory.mktemp("uninterrupted")
    subprocess.run([sys.executable, "-m", "train.cli", "train", "--config", str(_config(tmp))], cwd=ROOT,
                   check=True, capture_output=True, timeout=600)
    return _final_state(_run_dir(tmp / "runs"))


@pytest.mark.slow
def test_same_seed_and_config_retrain_to_the_same_weights(tmp_path: Path, uninterrupted: dict[str, object]) -> None:
    subprocess.run([sys.executable, "-m", "train.cli", "train", "--config", str(_config(tmp_path))], cwd=ROOT,
                   check=True, capture_output=True, timeout=600)
    _assert_same(_final_state(_run_dir(tmp_path / "runs")), uninterrupted)


@pytest.mark.slow
def test_sigkilled_run_resumes_bit_for_bit_like_the_uninterrupted_one(tmp_path: Path,
                                                                      uninterrupted: dict[str, object]) -> None:
    start = time.perf_counter()
    proc, latest = _start_run(tmp_path, 1024)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert latest is not None and latest < 8192, "the run ended before it could be killed"
    run = _run_dir(tmp_path / "runs")
    assert not (run / "model.zip").exists()  # killed before the end
    killed_at = json.loads((run / "checkpoints" / f"{latest:012d}" / "state.json").read_text())["wall_s"]
    res = subprocess.run([sys.executable, "-m", "train.cli", "train", "--resume", str(run)], cwd=ROOT,
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    elapsed = time.perf_counter() - start
    assert json.loads((run / "latest.json").read_text())["num_timesteps"] == 8192
    from stable_baselines3 import PPO

    assert PPO.load(run / "model.zip", device="cpu").num_timesteps == 8192
    assert len(list((run / "checkpoints").iterdir())) <= 2
    record = json.loads((run / "training.json").read_text())
    # the wall time of both sessions: past what the killed one had reached, within the real time
    assert record["resumed"] and killed_at < record["wall_s"] < elapsed
    # the record names the command that started the run, not only the one that finished it
    assert record["command"].startswith("agv train --config ") and record["command"].endswith("run.json")
    assert record["sessions"] == [record["command"], "agv " + shlex.join(["train", "--resume", str(run)])]
    # weights, optimizer state, last observation, VecNormalize statistics and RNG states
    _assert_same(_final_state(run), uninterrupted)
    # and the evaluation log spans both sessions (CONFIG evaluates every 4096 steps)
    assert np.load(run / "eval" / "evaluations.npz")["timesteps"].tolist() == [4096, 8192]


def _shipped() -> list[tuple[str, str, int]]:
    from train.trained import SHIPPED_ALGOS, default_policy_modes, shipped_seeds

    return [(algo, mode, seed) for algo in SHIPPED_ALGOS for mode in default_policy_modes(algo)
            for seed in shipped_seeds(algo, mode)]


def test_every_algorithm_and_mode_ships_every_seed_of_one_recipe() -> None:
    from train.trained import POLICIES_DIR, default_policy_modes, shipped_seeds

    assert "voltage" in default_policy_modes("ppo") and "setpoint" in default_policy_modes("ppo")
    assert len(shipped_seeds("ppo", "voltage")) >= 5
    for algo in ("ppo", "sac", "td3"):
        for mode in default_policy_modes(algo):
            seeds = shipped_seeds(algo, mode)
            recipes = []
            for seed in seeds:
                record = json.loads((POLICIES_DIR / algo / mode / f"s{seed}" / "training.json").read_text())
                assert record["seed"] == seed and record["args"].get("algo", "ppo") == algo
                recipes.append({k: v for k, v in record["args"].items() if k not in ("seed", "out")})
            # no picking: the seeds are 0..n-1 of one recipe (only the seed differs)
            assert list(seeds) == list(range(len(seeds))) and all(r == recipes[0] for r in recipes), (algo, mode)


def test_each_shipped_policy_is_the_recipe_its_command_names_in_the_repo(monkeypatch: pytest.MonkeyPatch) -> None:
    """A recorded command re-run from a clone trains the same recipe: it names a config file of
    ``train/configs/`` whose fields (with the command's flags, or for an ``agv sweep`` trial its
    algorithm and seed) are the recorded arguments."""
    import dataclasses
    import shlex

    from train import sweep
    from train.cli import build_parser
    from train.learn import TrainArgs, args_from_namespace

    monkeypatch.chdir(ROOT)  # a recorded command names its files from the repo's root
    for algo, mode, seed in _shipped():
        record = json.loads((ROOT / "train" / "policies" / algo / mode / f"s{seed}" / "training.json").read_text())
        argv = shlex.split(record["command"])
        assert argv[0] == "agv" and argv[1] in ("train", "sweep"), record["command"]
        config = argv[argv.index("--config") + 1]
        assert config.startswith("train/configs/") and (ROOT / config).is_file(), (algo, mode, seed, config)
        argv[argv.index("--config") + 1] = str(ROOT / config)
        ns = build_parser().parse_args(argv[1:])
        if argv[1] == "train":
            args = args_from_namespace(ns)
        else:  # a sweep trial: the sweep's own trial of this algorithm and seed
            (trial,) = [t for t in sweep.trial_configs(sweep.args_from_namespace(ns))
                        if t["args"]["algo"] == algo and t["args"]["seed"] == seed]
            args = TrainArgs(**trial["args"])
        assert args.seed == seed
        drop = ("seed", "out")
        # a field added after the run was trained counts as its default (what the run had)
        recorded = {**dataclasses.asdict(TrainArgs()), **record["args"]}
        assert ({k: v for k, v in dataclasses.asdict(args).items() if k not in drop}
                == {k: v for k, v in recorded.items() if k not in drop}), (algo, mode, seed)
        if args.init_from:  # a fine-tuning stage: the very model it started from ships with it
            source = ROOT / args.init_from.replace("{seed}", str(seed))
            digest = hashlib.sha256((source / "model.zip").read_bytes()).hexdigest()
            assert record["init_from"]["model_sha256"] == digest, (algo, mode, seed, source)


@pytest.mark.parametrize(("algo", "mode", "seed"), _shipped())
def test_default_policy_loads_offline_and_predicts_like_sb3(algo: str, mode: str, seed: int) -> None:
    import pickle

    from agv_env import default_config
    from agv_env.sb3 import TrackingVecEnv
    from train.learn import algorithm_class
    from train.trained import load_default_policy, policy_dir

    folder = policy_dir(algo, mode, seed)
    recorded = json.loads((folder / "args.json").read_text())
    # the recipe's policy rate: compared step for step in an env of that rate; for the default
    # env it holds each action for the whole multiple of steps between decisions
    default_rate = default_config()["control_frequency"]
    rate = recorded.get("env_options", {}).get("control_frequency", default_rate)
    assert load_default_policy(action_mode=mode, algo=algo, seed=seed).hold == round(default_rate / rate)
    policy = load_default_policy(action_mode=mode, algo=algo, seed=seed, env_frequency=rate)
    assert policy.action_mode == mode and policy.hold == 1
    record = json.loads((folder / "training.json").read_text())
    assert record["command"].split()[:2] in (["agv", "train"], ["agv", "sweep"]) and record["seed"] == seed
    assert "random_road" in record["args"]["scenario"] and len(record["args"]["scenario"]) > 1
    assert record["args"]["randomize"] and record["args"]["action_mode"] == mode
    assert (folder / "curve.png").read_bytes()[:4] == b"\x89PNG"
    assert sum(p.stat().st_size for p in folder.iterdir()) < 2_000_000  # small enough to ship
    model = algorithm_class(algo).load(folder / "model.zip", device="cpu",
                                       custom_objects={"learning_rate": 0.0, "lr_schedule": lambda _: 0.0})
    with open(folder / "vecnormalize.pkl", "rb") as fh:
        stats = pickle.load(fh)
    # what the run's args.json asks for, rebuilt here: its observation filter and its symmetrization
    lowpass = None
    if recorded.get("obs_lowpass"):
        from train.lowpass import LowPass

        lowpass = LowPass(recorded["obs_lowpass"], rate)
    assert policy.symmetrize == bool(recorded.get("symmetrize", False))
    venv = TrackingVecEnv(6, scenario=["random_road", "circle"], action_mode=mode, randomize=True,
                          control_frequency=rate)
    venv.seed(3)
    obs = venv.reset()
    start = np.ones(6, dtype=bool)
    for _ in range(20):
        ours, _ = policy.predict(obs, episode_start=start)
        seen = obs if lowpass is None else lowpass(obs, start)
        sb3, _ = model.predict(stats.normalize_obs(seen), deterministic=True)
        if policy.symmetrize:
            from train.mirror import ACTION_MIRROR, OBS_MIRROR

            signs = OBS_MIRROR if lowpass is None else np.concatenate([OBS_MIRROR, OBS_MIRROR[lowpass.index]])
            reflected, _ = model.predict(stats.normalize_obs(seen * signs), deterministic=True)
            np.testing.assert_allclose(ours, (sb3 + reflected * ACTION_MIRROR) / 2, rtol=0, atol=1e-6)
        else:
            np.testing.assert_array_equal(ours, sb3)
        obs, _, done, _ = venv.step(ours)
        start = done


def test_shipped_config_is_the_config_the_shipped_seeds_command_names() -> None:
    from train.trained import shipped_config

    for algo, mode, seed in _shipped():
        record = json.loads((policy_dir(algo, mode, seed) / "training.json").read_text())
        path = shipped_config(algo, mode)
        assert path.parent == ROOT / "train" / "configs" and f"--config train/configs/{path.name}" in record["command"]
    with pytest.raises(ValueError, match="no default sac policy for action_mode 'setpoint'; shipped: voltage"):
        shipped_config("sac", "setpoint")


def test_default_policy_refuses_what_is_not_shipped_naming_what_is() -> None:
    from train import load_default_policies
    from train.trained import load_default_policy, shipped_seeds

    with pytest.raises(ValueError, match="no default ppo policy for action_mode 'ideal'"):
        load_default_policy(action_mode="ideal")
    with pytest.raises(ValueError, match="shipped seeds: 0, 1"):
        load_default_policy(seed=99)
    with pytest.raises(ValueError, match="algo"):
        load_default_policy(algo="dqn")
    assert sorted(load_default_policies("voltage")) == list(shipped_seeds("ppo", "voltage"))


@pytest.mark.slow
def test_bench_train_smoke(tmp_path: Path) -> None:
    res = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "bench_train.py"), "--rollouts", "1", "--n-envs",
                          "4", "--n-steps", "32", "--batch-size", "64", "--epochs", "1", "--off-policy-steps", "64",
                          "--out", str(tmp_path)],
                         capture_output=True, text=True, timeout=600, cwd=ROOT, check=True)
    assert "| Pendulum-v1 (make_vec_env) |" in res.stdout and "ratio" in res.stdout
    data = json.loads((tmp_path / "bench_train.json").read_text())
    assert data["agv_env"]["env_steps_per_s"] > 0 and data["pendulum"]["env_steps_per_s"] > 0
    assert set(data["off_policy"]) == {"sac", "td3"} and "| sac" in res.stdout
    import argparse

    from train.learn import args_from_namespace
    from train.trained import DEFAULT_CONTROL_FREQUENCY, shipped_config

    for algo in ("sac", "td3"):  # timed with the smoothness terms of its shipped config, if any
        a = args_from_namespace(argparse.Namespace(config=str(shipped_config(algo, "voltage"))))
        terms = [a.smooth_temporal, a.smooth_spatial, a.smooth_sigma]
        assert data["off_policy"][algo]["smoothness"] == (terms if terms[0] or terms[1] else None)
        assert data["off_policy"][algo]["settings"] == {  # timed with the config's own update schedule
            "n_envs": a.n_envs, "net_arch": list(a.net_arch), "batch_size": a.batch_size,
            "train_freq": a.train_freq, "gradient_steps": a.gradient_steps,
            "control_frequency": a.env_options.get("control_frequency", DEFAULT_CONTROL_FREQUENCY)}  # its own rate


@pytest.mark.slow
def test_rl_zoo_trains_on_the_ids_with_the_shipped_hyperparams(tmp_path: Path) -> None:
    conf = ROOT / "train" / "hyperparams" / "ppo.yml"
    res = subprocess.run([sys.executable, "-m", "rl_zoo3.train", "--algo", "ppo", "--env", "agv_env/Tracking-v0",
                          "--gym-packages", "agv_env", "-conf", str(conf), "-n", "8192", "--seed", "0",
                          "--eval-freq", "-1", "--log-folder", str(tmp_path)], capture_output=True, text=True,
                         timeout=600, cwd=tmp_path)
    assert res.returncode == 0, res.stderr[-2000:]
    assert "total_timesteps | 8192" in res.stdout
    (run,) = (tmp_path / "ppo").iterdir()
    assert (run / "agv_env-Tracking-v0.zip").exists()


@pytest.mark.slow
@pytest.mark.parametrize("delay", [0.0, 0.2, 0.45])
def test_sigint_at_any_moment_resumes_to_the_requested_timesteps(tmp_path: Path, delay: float,
                                                                uninterrupted: dict[str, object]) -> None:
    proc, _ = _start_run(tmp_path, 0)
    time.sleep(delay)  # somewhere inside a rollout or an update
    os.kill(proc.pid, signal.SIGINT)
    proc.wait(timeout=120)
    run = _run_dir(tmp_path / "runs")
    # the 15 rollouts left after the first checkpoint cannot run in 0.45 s: an ignored SIGINT would finish
    assert proc.returncode == 130 and not (run / "model.zip").exists(), "the run did not stop at the interrupt"
    saved = json.loads((run / "latest.json").read_text())["num_timesteps"]
    assert saved % 512 == 0  # a whole number of rollouts: nothing counted that was not learned from
    res = subprocess.run([sys.executable, "-m", "train.cli", "train", "--resume", str(run)], cwd=ROOT,
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    from stable_baselines3 import PPO

    assert json.loads((run / "latest.json").read_text())["num_timesteps"] == 8192
    assert PPO.load(run / "model.zip", device="cpu").num_timesteps == 8192
    _assert_same(_final_state(run), uninterrupted)  # the interrupted rollout repeated exactly


@pytest.mark.parametrize("path", sorted((ROOT / "train" / "configs").glob("*.json")), ids=lambda p: p.name)
def test_every_config_of_the_repo_is_a_recipe_agv_train_accepts(path: Path) -> None:
    """Each file of ``train/configs/`` parses as ``agv train --config FILE`` and validates, its env
    options included (shipped or not, a recipe in the repo is one a user can run)."""
    from train.cli import build_parser
    from train.learn import args_from_namespace

    args = args_from_namespace(build_parser().parse_args(["train", "--config", str(path)]))
    assert args.total_timesteps > 0 and "random_road" in args.scenario
