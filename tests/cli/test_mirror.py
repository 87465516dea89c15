"""`mirror` (train/mirror.py): the signs it flips are the env's own left-right symmetry (a path
and its reflection, driven with reflected actions, give reflected observations and the same
rewards, in every action mode, at full steering too), and the wrapper reflects whole episodes,
redrawn at each start, with the actions reflected before the env sees them."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest

import agv_env  # noqa: F401
from agv_env import OBS_FIELDS

ROOT = Path(__file__).resolve().parents[2]
# a path that bends both ways, with a tightening left turn
POINTS = np.array([[0, 0], [20, 0], [40, 5], [60, 15], [75, 30], [85, 50], [100, 60], [120, 55], [140, 40]], float)


def _drive(points: np.ndarray, mode: str, actions: np.ndarray, lateral: float,
           heading: float) -> tuple[np.ndarray, ...]:
    env = gym.make("agv_env/Tracking-v0", scenario="waypoints", points=points, speed=12.0, action_mode=mode,
                   params="thesis_perturbed", initial_noise=0.0, horizon=6.0)
    obs, _ = env.reset(seed=0, options={"lateral_offset": lateral, "heading_offset": heading})
    seen, rewards, terms = [obs], [], []
    for a in actions:
        obs, r, terminated, truncated, info = env.step(a)
        seen.append(obs)
        rewards.append(r)
        terms.append(sorted(info["rewards"].items()))
        if terminated or truncated:
            break
    env.close()
    return np.array(seen), np.array(rewards), np.array([[v for _, v in t] for t in terms])


@pytest.mark.parametrize("mode", ["voltage", "setpoint", "ideal"])
@pytest.mark.parametrize("kind", ["random", "full steering"])
def test_a_reflected_path_driven_with_reflected_actions_gives_reflected_observations(mode: str, kind: str) -> None:
    from train.mirror import ACTION_MIRROR, EVEN_FIELDS, OBS_MIRROR

    assert EVEN_FIELDS < set(OBS_FIELDS) and OBS_MIRROR.shape == (len(OBS_FIELDS),)
    rng = np.random.default_rng(3)
    n = 600
    if kind == "random":
        actions = rng.uniform(-1, 1, (n, 2)).astype(np.float32)
        actions[:, 0] *= 0.3
    else:  # full steering one way, then the other, from the start; full drive
        actions = np.ones((n, 2), np.float32)
        actions[n // 8:, 0] = -1.0
    seen, rewards, terms = _drive(POINTS, mode, actions, 0.4, 0.05)
    mirrored, m_rewards, m_terms = _drive(POINTS * [1, -1], mode, actions * ACTION_MIRROR, -0.4, -0.05)
    assert len(seen) > 50 and len(seen) == len(mirrored)  # the same step ends both (or neither)
    np.testing.assert_allclose(mirrored, seen * OBS_MIRROR, rtol=1e-4, atol=1e-4)
    np.testing.assert_allclose(m_rewards, rewards, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(m_terms, terms, rtol=1e-5, atol=1e-6)
    odd = OBS_MIRROR < 0
    assert np.abs(seen[:, odd]).max(axis=0).min() > 1e-3  # every sign-flipped field was exercised


def test_wrapper_reflects_whole_episodes_and_the_actions_before_the_env() -> None:
    from agv_env.sb3 import TrackingVecEnv
    from train.mirror import ACTION_MIRROR, OBS_MIRROR, MirrorVecEnv

    def env() -> TrackingVecEnv:
        return TrackingVecEnv(4, full_info=False, scenario=["circle", "double_lane_change"], horizon=0.3)

    wrapped, raw = MirrorVecEnv(env(), 0.5, seed=7), env()
    wrapped.seed(2)
    raw.seed(2)
    obs, raw_obs = wrapped.reset(), raw.reset()
    flips = [wrapped.flipped.copy()]
    rng = np.random.default_rng(0)
    ended = 0
    for _ in range(150):  # five 30-step episodes per sub-env
        f = wrapped.flipped.copy()
        np.testing.assert_array_equal(obs, np.where(f[:, None], raw_obs * OBS_MIRROR, raw_obs))
        a = rng.uniform(-1, 1, (4, 2)).astype(np.float32)
        obs, r, done, infos = wrapped.step(a)
        raw_obs, raw_r, raw_done, raw_infos = raw.step(np.where(f[:, None], a * ACTION_MIRROR, a))
        np.testing.assert_array_equal(r, raw_r)
        np.testing.assert_array_equal(done, raw_done)
        for i in np.flatnonzero(done):
            ended += 1
            want = raw_infos[i]["terminal_observation"] * (OBS_MIRROR if f[i] else 1.0)
            np.testing.assert_array_equal(infos[i]["terminal_observation"], want)
        keep = ~done
        assert np.array_equal(wrapped.flipped[keep], f[keep])  # a reflection lasts its episode
        flips.append(wrapped.flipped.copy())
    assert ended == 20
    per_episode = np.array(flips)[::30]  # one row per episode start
    assert 0 < per_episode.mean() < 1 and len({tuple(row) for row in per_episode}) > 1


def test_wrapper_state_pickles_and_draws_on_where_it_stopped() -> None:
    import pickle

    from agv_env.sb3 import TrackingVecEnv
    from train.mirror import MirrorVecEnv

    venv = MirrorVecEnv(TrackingVecEnv(2, full_info=False, scenario="circle", horizon=0.1), 0.5, seed=1)
    venv.reset()
    copy = pickle.loads(pickle.dumps(venv))
    a = np.zeros((2, 2), np.float32)
    for _ in range(40):
        venv.step(a)
        copy.step(a)
        np.testing.assert_array_equal(venv.flipped, copy.flipped)


@pytest.mark.parametrize("value", [1.5, -0.1, float("nan"), True, "0.5"])
def test_bad_probabilities_are_refused(value: object) -> None:
    from train.mirror import validate_mirror

    with pytest.raises(ValueError, match=r"mirror must be a probability in \[0, 1\]"):
        validate_mirror(value)


def test_wrapper_refuses_an_env_it_cannot_reflect() -> None:
    from stable_baselines3.common.vec_env import DummyVecEnv

    from train.mirror import MirrorVecEnv

    with pytest.raises(ValueError, match="mirror needs a core id's observation"):
        MirrorVecEnv(DummyVecEnv([lambda: gym.make("Pendulum-v1")]), 0.5)


@pytest.mark.parametrize("extra, match", [
    (["--mirror", "2"], r"mirror must be a probability in \[0, 1\]"),
    (["--scenario", "agv_env/Highway-v0", "--mirror", "0.5"], "cannot reflect: leave mirror"),
    (["--scenario", "agv_env/Highway-v0", "--symmetrize"], "and symmetrize off"),
])
def test_agv_train_refuses_a_bad_mirror_before_making_a_run(tmp_path: Path, extra: list[str], match: str) -> None:
    out = tmp_path / "runs"
    proc = subprocess.run([sys.executable, "-m", "train.cli", "train", "--out", str(out), *extra], cwd=ROOT,
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2, proc.stderr
    assert re.search(match, proc.stderr), proc.stderr
    assert not out.exists() or not any(out.iterdir())


def _untrained(tmp: Path, lowpass: dict[str, float] | None, fine: dict[str, float] | None = None) -> Path:
    """A SAC model with random weights and observation statistics from random steps, saved as a
    run folder (model.zip, vecnormalize.pkl, args.json): an asymmetric policy, as any network is."""
    import json

    from stable_baselines3 import SAC
    from stable_baselines3.common.vec_env import VecNormalize

    from agv_env.sb3 import TrackingVecEnv
    from train.fine import FineVecEnv
    from train.lowpass import LowPassVecEnv

    venv: Any = TrackingVecEnv(4, full_info=False, scenario="circle", horizon=1.0)
    venv = LowPassVecEnv(venv, lowpass) if lowpass else venv
    norm = VecNormalize(FineVecEnv(venv, fine) if fine else venv, norm_reward=False)
    norm.seed(0)
    norm.reset()
    rng = np.random.default_rng(0)
    for _ in range(100):
        norm.step(rng.uniform(-1, 1, (4, 2)).astype(np.float32))
    model = SAC("MlpPolicy", norm, seed=0, policy_kwargs={"net_arch": [32, 32]})
    run = tmp / "run"
    run.mkdir()
    model.save(run / "model.zip")
    norm.save(str(run / "vecnormalize.pkl"))
    (run / "args.json").write_text(json.dumps({"algo": "sac", "action_mode": "voltage", "symmetrize": True,
                                               **({"obs_lowpass": lowpass} if lowpass else {}),
                                               **({"obs_fine": fine} if fine else {})}))
    return run


def _observations(n: int, seed: int) -> np.ndarray:
    from agv_env.sb3 import TrackingVecEnv

    venv = TrackingVecEnv(n, full_info=False, scenario="random_road", horizon=5.0)
    venv.seed(seed)
    obs = venv.reset()
    for _ in range(20):
        obs = venv.step(np.random.default_rng(seed).uniform(-1, 1, (n, 2)).astype(np.float32))[0]
    return np.asarray(obs)


@pytest.mark.parametrize("lowpass, fine", [(None, None), ({"lateral_error": 0.5, "speed_error": 1.0}, None),
                                           ({"lateral_error": 0.5}, {"lateral_error": 0.05, "speed_error": 0.5})])
def test_a_symmetrized_policy_steers_reflected_on_a_reflected_observation(
        tmp_path: Path, lowpass: dict[str, float] | None, fine: dict[str, float] | None) -> None:
    from train.mirror import ACTION_MIRROR, OBS_MIRROR
    from train.trained import load_policy

    run = _untrained(tmp_path, lowpass, fine)
    obs = _observations(8, 1)
    sym, ref = load_policy(run), load_policy(run)  # args.json says symmetrize
    assert sym.symmetrize and not load_policy(run, symmetrize=False).symmetrize
    a, _ = sym.predict(obs)
    b, _ = ref.predict(obs * OBS_MIRROR)
    np.testing.assert_allclose(b, a * ACTION_MIRROR, rtol=1e-6, atol=1e-7)
    # by definition: the mean of the plain policy and its reflection, each with its own filter
    plain, plain_m = load_policy(run, symmetrize=False), load_policy(run, symmetrize=False)
    start = np.ones(8, bool)
    for k in range(3):  # a filtered run keeps state across calls: a few steps, a restart in row 0
        o = obs + 0.01 * k
        got, _ = sym.predict(o, episode_start=start)
        want = (plain.predict(o, episode_start=start)[0]
                + plain_m.predict(o * OBS_MIRROR, episode_start=start)[0] * ACTION_MIRROR) / 2
        np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-6)
        start = np.arange(8) == 0
    flat = obs.copy()
    flat[:, OBS_MIRROR < 0] = 0.0  # a symmetric observation: on a straight path, errors zero
    fresh = load_policy(run)
    assert np.all(fresh.predict(flat)[0][:, 0] == 0.0)
    assert np.abs(load_policy(run, symmetrize=False).predict(flat)[0][:, 0]).max() > 1e-3  # the net alone does not
    single, _ = fresh.predict(obs[0])
    assert single.shape == (2,)


def test_symmetrize_refuses_a_policy_it_cannot_reflect(tmp_path: Path) -> None:
    from stable_baselines3 import SAC

    from train.trained import TrainedPolicy

    model = SAC("MlpPolicy", gym.make("agv_env/Highway-v0"), policy_kwargs={"net_arch": [8]})
    with pytest.raises(ValueError, match="symmetrize reflects a core id's 19 observation fields"):
        TrainedPolicy(model, None, "voltage", symmetrize=True)


def test_agv_export_symmetrize_sets_the_copy_and_nothing_else(tmp_path: Path) -> None:
    import json

    from train.trained import load_policy

    run = _untrained(tmp_path, None)
    args = json.loads((run / "args.json").read_text())
    args.pop("symmetrize")
    (run / "args.json").write_text(json.dumps(args))
    (run / "training.json").write_text("{}")
    (run / "curve.png").write_bytes(b"png")
    for flag, want in (("--symmetrize", True), ("--no-symmetrize", False)):
        out = tmp_path / flag
        proc = subprocess.run([sys.executable, "-m", "train.cli", "export", str(run), str(out), flag], cwd=ROOT,
                              capture_output=True, text=True, timeout=300)
        assert proc.returncode == 0, proc.stderr
        assert json.loads((out / "args.json").read_text()) == {**args, "symmetrize": want}
        assert load_policy(out).symmetrize is want and not load_policy(run).symmetrize
        assert (out / "training.json").read_text() == "{}"
