"""`obs_lowpass` (train/lowpass.py): the filtered fields a policy sees in training are the
first-order filter of the raw field, restarted at each episode, and a trained policy's `predict`
sees the same ones in any rollout."""

from __future__ import annotations

import math
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from agv_env import OBS_INDEX

SPEC = {"lateral_error": 0.3, "heading_error": 0.05}


def _filtered(raw: np.ndarray, starts: np.ndarray, tau: float, dt: float = 0.01) -> np.ndarray:
    """The filter written out step by step: m = x at a start, else m + (1 - a) (x - m)."""
    a, out, m = math.exp(-dt / tau), np.empty_like(raw, dtype=np.float64), 0.0
    for k, (x, s) in enumerate(zip(raw, starts)):
        m = float(x) if s else a * m + (1.0 - a) * float(x)
        out[k] = m
    return out


def test_wrapper_appends_the_filter_of_each_field_restarted_at_each_episode() -> None:
    from agv_env.sb3 import TrackingVecEnv
    from train.lowpass import LowPassVecEnv

    venv = LowPassVecEnv(TrackingVecEnv(3, full_info=False, scenario="sine_heading", horizon=0.3), SPEC)
    assert venv.observation_space.shape == (21,)
    venv.seed(4)
    rng = np.random.default_rng(0)
    obs, starts, ends = [venv.reset()], [np.ones(3, bool)], []
    for _ in range(95):  # three episodes of 30 steps each, ended by the horizon, and a fourth begun
        o, _, done, infos = venv.step(rng.uniform(-1, 1, (3, 2)).astype(np.float32))
        ends.append({int(i): infos[i]["terminal_observation"] for i in np.flatnonzero(done)})
        obs.append(o)
        starts.append(done)
    assert sum(len(e) for e in ends) == 9
    seq, start = np.array(obs), np.array(starts)
    for j, (name, tau) in enumerate(SPEC.items()):
        raw = seq[:, :, OBS_INDEX[name]]
        for i in range(3):
            want = _filtered(raw[:, i], start[:, i], tau)
            np.testing.assert_allclose(seq[:, i, 19 + j], want, rtol=1e-5, atol=1e-6)
            for k, end in enumerate(ends):  # the ended episode's last observation: its own filter advanced
                if i in end:
                    m = _filtered(np.append(raw[: k + 1, i], end[i][OBS_INDEX[name]]),
                                  np.append(start[: k + 1, i], False), tau)[-1]
                    assert end[i].shape == (21,) and np.isclose(end[i][19 + j], m, rtol=1e-5, atol=1e-6)
    assert not np.allclose(seq[:, :, 19], seq[:, :, OBS_INDEX["lateral_error"]])  # it is a filter, not a copy


def test_filter_restarts_each_row_where_told_and_every_row_on_a_new_batch() -> None:
    from train.lowpass import LowPass

    f = LowPass({"speed_error": 1.0}, control_frequency=50.0)
    obs = np.zeros((2, 19), np.float32)
    obs[:, OBS_INDEX["speed_error"]] = [1.0, -2.0]
    np.testing.assert_allclose(f(obs, None)[:, 19], [1.0, -2.0])  # first call: every row starts at its value
    zero = np.zeros((2, 19), np.float32)
    a = math.exp(-1 / 50.0)
    np.testing.assert_allclose(f(zero, np.array([False, True]))[:, 19], [a, 0.0], rtol=1e-6)
    np.testing.assert_allclose(f(obs[:1], None)[:, 19], [1.0])  # a batch of another size: a new episode
    assert f(obs[:1], None).dtype == np.float32


@pytest.mark.parametrize("spec, match", [
    ({"lateral_eror": 1.0}, "unknown observation field 'lateral_eror'; valid choices: heading_error"),
    ({"lateral_error": 0.0}, "finite time constant > 0"),
    ({"lateral_error": float("inf")}, "finite time constant > 0"),
    ({"lateral_error": True}, "finite time constant > 0"),
    ({"lateral_error": "2"}, "finite time constant > 0"),
    (["lateral_error"], "JSON object"),
])
def test_bad_specs_are_refused_naming_the_problem(spec: object, match: str) -> None:
    from train.lowpass import validate_lowpass

    with pytest.raises(ValueError, match=match):
        validate_lowpass(spec)


@pytest.mark.slow
def test_trained_policy_sees_in_a_rollout_what_training_saw(tmp_path: Path) -> None:
    """A short SAC run with the filter: ``load_policy`` applies the run's filter inside
    ``predict``, so its actions on raw observations are the model's on the training env's
    (wrapped, normalized) observations, episode restarts included."""
    policy = assert_predict_sees_what_training_saw(tmp_path, SPEC, {})
    assert policy.lowpass.fields == tuple(SPEC)


def assert_predict_sees_what_training_saw(tmp: Path, lowpass: dict[str, float], fine: dict[str, float]) -> Any:
    """Train a short SAC run with ``obs_lowpass`` and ``obs_fine``, check that ``load_policy``
    refuses the model without its args.json and that its ``predict`` on raw observations acts as
    the model does on the training env's wrapped, normalized observations; the loaded policy."""
    from stable_baselines3.common.vec_env import VecNormalize

    from agv_env.sb3 import TrackingVecEnv
    from train.fine import FineVecEnv
    from train.learn import TrainArgs, train, validate
    from train.lowpass import LowPassVecEnv
    from train.trained import load_policy

    args = TrainArgs(algo="sac", scenario=["circle"], total_timesteps=400, n_envs=2, learning_starts=100,
                     batch_size=32, net_arch=[16, 16], horizon=1.0, checkpoint_every=400, eval_every=400,
                     eval_episodes=2, obs_lowpass=lowpass, obs_fine=fine, progress_bar=False, out=str(tmp / "runs"))
    validate(args)
    run = train(args)
    policy = load_policy(run)
    dim = 19 + len(lowpass) + len(fine)
    assert policy.model.observation_space.shape == (dim,)
    bare = tmp / "bare"  # the model and statistics without the args.json that names the appended fields
    bare.mkdir()
    for name in ("model.zip", "vecnormalize.pkl"):
        shutil.copy(run / name, bare / name)
    with pytest.raises(ValueError, match=rf"reads {dim} observation fields, got 19 \(a run trained with obs_lowpass"):
        load_policy(bare).predict(np.zeros((1, 19), np.float32))

    wrapped: Any = TrackingVecEnv(2, full_info=False, scenario="circle", horizon=0.2, params="thesis_perturbed")
    if lowpass:
        wrapped = LowPassVecEnv(wrapped, lowpass)
    if fine:
        wrapped = FineVecEnv(wrapped, fine)
    norm = VecNormalize(wrapped, training=False, norm_reward=False)
    norm.obs_rms = policy.normalization.obs_rms
    wrapped.seed(1)
    obs = np.asarray(norm.reset())
    start = np.ones(2, bool)
    for _ in range(50):  # 20 steps an episode: two restarts
        act, _ = policy.predict(np.asarray(norm.get_original_obs())[:, :19], episode_start=start)
        want, _ = policy.model.predict(obs, deterministic=True)
        np.testing.assert_allclose(act, want, rtol=1e-5, atol=1e-6)
        step = norm.step(act)
        obs, start = np.asarray(step[0]), step[2]
    return policy


def test_wrapper_reads_the_control_rate_of_the_env_it_wraps() -> None:
    import gymnasium as gym
    from stable_baselines3.common.vec_env import DummyVecEnv

    from agv_env.sb3 import TrackingVecEnv
    from train.lowpass import LowPassVecEnv

    core = LowPassVecEnv(TrackingVecEnv(1, scenario="circle", control_frequency=50), {"lateral_error": 1.0})
    road = LowPassVecEnv(DummyVecEnv([lambda: gym.make("agv_env/Highway-v0", control_frequency=20)]),
                         {"lateral_error": 1.0})
    np.testing.assert_allclose(core.lowpass.decay, [math.exp(-1 / 50)])
    np.testing.assert_allclose(road.lowpass.decay, [math.exp(-1 / 20)])
    assert road.reset().shape == (1, 22)  # the highway id's 21 fields and the filtered one
