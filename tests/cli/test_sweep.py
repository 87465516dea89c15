"""`agv sweep`: Ray Tune trials that are ordinary `agv train` run folders, from a fresh checkout with
no Ray set-up (a local Ray started in-process); a killed sweep resumes and every trial ends at
exactly its requested steps; a trial that raises is reported and the others finish."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytest.importorskip("ray.tune")

ROOT = Path(__file__).resolve().parents[2]
TINY = {"total_timesteps": 2048, "n_envs": 4, "n_steps": 64, "batch_size": 128, "n_epochs": 1, "horizon": 2.0,
        "checkpoint_every": 256, "eval_every": 1024, "eval_episodes": 2, "learning_starts": 200,
        "buffer_size": 4000, "net_arch": [16, 16]}


def _sweep(tmp: Path, *extra: str, config: dict | None = None) -> subprocess.Popen[str]:
    cfg = tmp / "tiny.json"
    cfg.write_text(json.dumps({**TINY, **(config or {})}))
    cmd = [sys.executable, "-m", "train.cli", "sweep", "--config", str(cfg), "--out", str(tmp / "sweep"), *extra]
    return subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)


def _steps(run: Path) -> int:
    return int(json.loads((run / "training.json").read_text())["num_timesteps"])


@pytest.mark.slow
def test_a_sweep_of_two_configurations_by_two_seeds_is_four_train_runs(tmp_path: Path) -> None:
    proc = _sweep(tmp_path, "--algos", "ppo", "sac", "--seeds", "0", "1")
    out, err = proc.communicate(timeout=900)
    assert proc.returncode == 0, err[-3000:]
    summary = json.loads((tmp_path / "sweep" / "sweep.json").read_text())
    assert sorted(t["name"] for t in summary["trials"]) == ["ppo__s0", "ppo__s1", "sac__s0", "sac__s1"]
    for t in summary["trials"]:
        run = Path(t["run_dir"])
        assert t["status"] == "done" and t["num_timesteps"] == 2048 == _steps(run)
        args = json.loads((run / "args.json").read_text())
        assert args["algo"] == t["algo"] and args["seed"] == t["seed"]
        assert (run / "model.zip").is_file() and (run / "vecnormalize.pkl").is_file()  # an agv train run folder
        record = json.loads((run / "training.json").read_text())
        assert record["machine"]["torch_threads"] == 1 and record["command"].startswith("agv sweep")
    assert "4 trials (0 failed)" in out


@pytest.mark.slow
def test_a_killed_sweep_resumes_and_each_trial_ends_at_its_steps(tmp_path: Path) -> None:
    proc = _sweep(tmp_path, "--algos", "ppo", "--seeds", "0", "1", config={"total_timesteps": 8192})
    runs = tmp_path / "sweep" / "runs"
    deadline = time.time() + 300
    while time.time() < deadline:  # kill once a trial has a checkpoint and none has finished
        if any((r / "latest.json").exists() for r in runs.glob("*")) if runs.exists() else False:
            break
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)  # the driver and the Ray processes it started
    proc.wait()
    assert not all((r / "training.json").exists() for r in runs.glob("*")), "the sweep ended before the kill"
    resumed = subprocess.run([sys.executable, "-m", "train.cli", "sweep", "--resume", "--out", str(tmp_path / "sweep")],
                             cwd=ROOT, capture_output=True, text=True, timeout=900)
    assert resumed.returncode == 0, resumed.stderr[-3000:]
    summary = json.loads((tmp_path / "sweep" / "sweep.json").read_text())
    assert summary["resumed"] and len(summary["trials"]) == 2
    for t in summary["trials"]:
        assert t["status"] == "done" and _steps(Path(t["run_dir"])) == 8192
    assert any(json.loads((Path(t["run_dir"]) / "training.json").read_text())["resumed"] for t in summary["trials"])


@pytest.mark.slow
def test_a_trial_that_raises_is_reported_and_the_others_finish(tmp_path: Path) -> None:
    # both trials start from the shipped PPO policy (64 x 64), which passes the sweep's checks; the
    # second trial's networks do not fit its weights, found when its run loads them
    shipped = str(ROOT / "train" / "policies" / "ppo" / "voltage" / "s0")
    proc = _sweep(tmp_path, "--algos", "ppo", "--seeds", "0", "--grid", '{"net_arch": [[64, 64], [16, 16]]}',
                  config={"init_from": shipped})
    out, err = proc.communicate(timeout=900)
    assert proc.returncode == 1, err[-3000:]
    trials = {t["name"]: t for t in json.loads((tmp_path / "sweep" / "sweep.json").read_text())["trials"]}
    assert trials["ppo__s0__g0"]["status"] == "done" and trials["ppo__s0__g0"]["num_timesteps"] == 2048
    failed = trials["ppo__s0__g1"]
    assert failed["status"] == "error" and "do not match this run's net_arch" in failed["error"]
    assert "2 trials (1 failed)" in out


def test_bad_sweeps_are_refused_before_any_trial_starts(tmp_path: Path) -> None:
    from train.sweep import SweepArgs, trial_configs

    with pytest.raises(ValueError, match="unknown algorithm 'dqn'"):
        trial_configs(SweepArgs(algos=["dqn"], out=str(tmp_path)))
    with pytest.raises(ValueError, match="unknown TrainArgs field"):
        trial_configs(SweepArgs(grid={"learning_rat": [1e-3]}, out=str(tmp_path)))
    with pytest.raises(ValueError, match="non-empty list"):
        trial_configs(SweepArgs(grid={"learning_rate": 1e-3}, out=str(tmp_path)))
    with pytest.raises(ValueError, match=r"trial ppo__s0__g0: .*action_mode"):
        trial_configs(SweepArgs(grid={"action_mode": ["warp"]}, out=str(tmp_path)))
    names = [t["name"] for t in trial_configs(SweepArgs(algos=["ppo", "td3"], seeds=[0, 1],
                                                        grid={"gamma": [0.98, 0.99]}, out=str(tmp_path)))]
    assert len(names) == 8 and "td3__s1__g1" in names
