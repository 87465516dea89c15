"""The Gymnasium/SB3 contract: checkers, spaces, info, bad input, reset options, seeding."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import agv_env
from agv_env import INFO_FIELDS, OBS_FIELDS, OBS_INDEX, REWARD_TERMS, VehicleParams

IDS = list(agv_env.ENV_IDS)


@pytest.mark.parametrize("env_id", IDS)
def test_gymnasium_check_env_no_warnings(env_id: str) -> None:
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        env = gym.make(env_id)
        gym_check_env(env.unwrapped)
        env.close()
    assert [str(w.message) for w in caught] == []


@pytest.mark.parametrize("env_id", IDS)
def test_sb3_check_env_no_warnings(env_id: str) -> None:
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        env = gym.make(env_id)
        sb3_check_env(env, warn=True)
        env.close()
    assert [str(w.message) for w in caught] == []


@pytest.mark.parametrize("mode", ["voltage", "setpoint", "ideal"])
def test_check_env_every_action_mode(mode: str) -> None:
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        gym_check_env(gym.make("agv_env/Tracking-v0", action_mode=mode).unwrapped)
    assert [str(w.message) for w in caught] == []


def test_spaces_and_field_maps() -> None:
    env = gym.make("agv_env/SineHeading-v0")
    assert env.action_space == gym.spaces.Box(-1, 1, (2,), np.float32)
    box = env.observation_space
    assert isinstance(box, gym.spaces.Box) and box.dtype == np.float32
    assert np.all(np.isfinite(box.low)) and np.all(np.isfinite(box.high))
    assert box.shape == (len(OBS_FIELDS),)
    required = ["heading_error", "heading_error_rate", "speed_error", "lateral_error", "lateral_error_rate",
                "yaw_rate", "lateral_velocity", "speed", "steer_angle", "ref_yaw_rate", "ref_yaw_accel",
                "ref_speed", "ref_accel", "curvature_preview_0"]
    assert all(name in OBS_INDEX for name in required)
    assert [OBS_FIELDS[OBS_INDEX[n]] for n in required] == required
    obs, info = env.reset(seed=3)
    assert set(INFO_FIELDS) <= set(info)
    assert all(type(info[k]) is float for k in INFO_FIELDS)
    obs, reward, terminated, truncated, info = env.step(np.zeros(2, np.float32))
    assert type(reward) is float and type(terminated) is bool and type(truncated) is bool
    assert set(info["rewards"]) == set(REWARD_TERMS)
    assert reward == pytest.approx(sum(info["rewards"].values()))
    assert env.unwrapped.params == VehicleParams.preset("thesis")


def test_observation_matches_info_and_sign_convention() -> None:
    env = gym.make("agv_env/ConstantHeading-v0", initial_noise=0.0)
    obs, info = env.reset(seed=0)
    # thesis Test Case 2: psi(0) = 0, theta_d = pi/8 -> heading error +pi/8 (reference minus actual)
    assert obs[OBS_INDEX["heading_error"]] == pytest.approx(np.pi / 8, rel=1e-6)
    assert info["heading_error"] == pytest.approx(np.pi / 8)
    assert obs[OBS_INDEX["speed"]] == pytest.approx(30.0)
    # a vehicle 1 m right of the path sees the path on its left: positive lateral error
    obs, info = env.reset(options={"lateral_offset": -1.0})
    assert info["lateral_error"] == pytest.approx(1.0, abs=1e-9)


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_action_raises_and_steps_nothing(bad: float) -> None:
    env = gym.make("agv_env/SineHeading-v0")
    env.reset(seed=0)
    before = env.unwrapped.core.S.copy()
    with pytest.raises(ValueError, match="not finite"):
        env.step(np.array([bad, 0.0], np.float32))
    np.testing.assert_array_equal(env.unwrapped.core.S, before)


@pytest.mark.parametrize("obs_noise", [None, {"speed": 0.1}])
def test_vector_env_never_writes_what_it_returned(obs_noise: dict | None) -> None:
    """The vector env hands out its observations and info arrays without a copy (the core writes
    each step into new arrays): what a step or reset returned stays as it was through later
    steps, autoresets, a failed step and a new reset, and the failed step keeps the outputs."""
    n = 12
    envs = gym.make_vec("agv_env/SineHeading-v0", num_envs=n, horizon=0.3, obs_noise=obs_noise)

    def snapshot(obs: np.ndarray, info: dict) -> tuple[np.ndarray, dict]:
        return obs.copy(), {key: v.copy() for key, v in info.items() if key != "rewards"}

    kept = [envs.reset(seed=1)]
    frozen = [snapshot(*kept[0])]
    actions = np.random.default_rng(0).uniform(-1, 1, (80, n, 2)).astype(np.float32)
    ends = 0
    for k, a in enumerate(actions):
        obs, _, te, tr, info = envs.step(a)
        ends += int(np.sum(te | tr))
        if k % 7 == 0 or k == len(actions) - 1:
            kept.append((obs, info))
            frozen.append(snapshot(obs, info))
    assert ends >= 2 * n  # the 0.3 s episodes ended and reset along the way
    core = envs.unwrapped.core
    before = core.obs.copy(), core.out.copy()
    bad = actions[0].copy()
    bad[3, 1] = np.nan
    with pytest.raises(ValueError, match="not finite"):
        envs.step(bad)
    np.testing.assert_array_equal(core.obs, before[0])
    np.testing.assert_array_equal(core.out, before[1])
    envs.reset(seed=2)
    envs.step(actions[0])
    for (obs, info), (obs0, info0) in zip(kept, frozen):
        np.testing.assert_array_equal(obs, obs0)
        for key, v in info0.items():
            np.testing.assert_array_equal(info[key], v, err_msg=key)


def test_out_of_range_action_is_clipped() -> None:
    a = gym.make("agv_env/SineHeading-v0", action_mode="ideal")
    b = gym.make("agv_env/SineHeading-v0", action_mode="ideal")
    a.reset(seed=0)
    b.reset(seed=0)
    oa = a.step(np.array([5.0, -7.0], np.float32))[0]
    ob = b.step(np.array([1.0, -1.0], np.float32))[0]
    np.testing.assert_array_equal(oa, ob)


def test_wrong_action_shape_raises() -> None:
    env = gym.make("agv_env/SineHeading-v0")
    env.reset(seed=0)
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros(3))


@pytest.mark.parametrize(("kwargs", "needle"), [
    ({"scenario": "spiral"}, "valid scenarios: sine_heading"),
    ({"action_mode": "torque"}, "valid choices: voltage, setpoint, ideal"),
    ({"tyre_model": "pacejka"}, "valid choices: atan, linear, saturated"),
    ({"params": "heavy"}, "valid presets: thesis, thesis_perturbed"),
    ({"params": 3}, "preset name"),
    ({"colour": "red"}, "unknown keyword 'colour'; valid keywords: scenario"),
    ({"radius": 5.0}, "options of scenario 'sine_heading': amplitude"),
    ({"control_frequency": -1}, "control_frequency must be"),
    ({"horizon": float("nan")}, "horizon must be"),
    ({"randomize": {"mass_kg": (1, 2)}}, "valid fields: mass"),
    ({"randomize": {"mass": (2, 1)}}, "low <= high"),
    ({"obs_noise": {"heading": 0.1}}, "valid fields: heading_error"),
    ({"reward_weights": {"comfort": 1.0}}, "valid terms: lateral"),
    ({"reward_scales": {"effort": 1.0}}, "valid terms: lateral, heading, speed"),
    ({"reward_scales": {"lateral": 0.0}}, "'lateral'. must be a finite number > 0"),
    ({"reward_scales": 1.0}, "reward_scales must be a dict"),
    ({"reward_shapes": {"lateral": "cubic"}}, "valid choices: squared, absolute, sqrt"),
    ({"reward_shapes": {"rate": "absolute"}}, "valid terms: lateral, heading, speed"),
    ({"render_mode": "ascii"}, "valid choices: None, human, rgb_array"),
])
@pytest.mark.filterwarnings("ignore:.*render_mode='ascii'")
def test_bad_keywords_name_valid_choices(kwargs: dict, needle: str) -> None:
    with pytest.raises(ValueError, match=needle.replace("(", r"\(")):
        gym.make("agv_env/Tracking-v0", **kwargs)


def test_scenario_option_keywords() -> None:
    env = gym.make("agv_env/Circle-v0", radius=80.0, speed=12.0)
    table = env.unwrapped.reference.table
    assert np.hypot(table[:, 0], table[:, 1] - 80.0).max() == pytest.approx(80.0, rel=1e-4)
    with pytest.raises(ValueError, match="amplitude"):
        gym.make("agv_env/SineHeading-v0", amplitude=0.1, thesis_literal=True)


def test_params_object_and_replace() -> None:
    import dataclasses

    heavy = dataclasses.replace(VehicleParams.preset("thesis"), mass=2000.0)
    env = gym.make("agv_env/SineHeading-v0", params=heavy)
    assert env.unwrapped.params.mass == 2000.0
    perturbed = gym.make("agv_env/SineHeading-v0", params="thesis_perturbed").unwrapped.params
    assert perturbed.cornering_stiffness_front == 40000.0
    with pytest.raises(ValueError, match="mass must be"):
        VehicleParams(mass=-1.0)


def test_reset_options() -> None:
    env = gym.make("agv_env/Circle-v0")
    obs, info = env.reset(seed=0, options={"lateral_offset": 0.5, "heading_offset": 0.1, "speed": 10.0})
    assert info["lateral_error"] == pytest.approx(-0.5, abs=1e-5)  # polyline chord of the arc
    assert info["speed"] == 10.0
    assert info["heading_error"] == pytest.approx(-0.1, abs=1e-4)
    env.reset(options={})
    with pytest.raises(ValueError, match="valid options: lateral_offset"):
        env.reset(options={"lateral": 1.0})


def test_seeding_same_seed_same_start_different_seed_differs() -> None:
    env = gym.make("agv_env/SineHeading-v0")
    o1, _ = env.reset(seed=42)
    o2, _ = env.reset(seed=42)
    o3, _ = env.reset(seed=43)
    np.testing.assert_array_equal(o1, o2)
    assert not np.array_equal(o1, o3)


def test_randomize_draws_from_np_random() -> None:
    ranges = {"mass": (1400.0, 1700.0), "cornering_stiffness_front": (40000.0, 80000.0)}
    env = gym.make("agv_env/SineHeading-v0", randomize=ranges)
    masses = []
    for seed in (1, 2, 1):
        env.reset(seed=seed)
        p = env.unwrapped.core.env_params[0]
        assert 1400.0 <= p.mass <= 1700.0 and 40000 <= p.cornering_stiffness_front <= 80000
        masses.append(p.mass)
    assert masses[0] == masses[2] != masses[1]
    # drawn from the env's generator (fields in sorted order): replay them from one seeded alike
    rng = gym.utils.seeding.np_random(1)[0]
    rng.uniform(40000.0, 80000.0)
    assert masses[0] == rng.uniform(1400.0, 1700.0)
    env_default = gym.make("agv_env/SineHeading-v0", randomize=True)
    env_default.reset(seed=0)
    assert env_default.unwrapped.core.env_params[0].cornering_stiffness_rear <= 80000.0


def test_obs_noise_is_seeded_and_bounded() -> None:
    env = gym.make("agv_env/SineHeading-v0", obs_noise={"heading_error": 0.01, "speed": 0.1})
    clean = gym.make("agv_env/SineHeading-v0")
    o1, _ = env.reset(seed=5)
    o2, _ = env.reset(seed=5)
    oc, _ = clean.reset(seed=5)
    np.testing.assert_array_equal(o1, o2)
    diff = o1 - oc
    assert diff[OBS_INDEX["heading_error"]] != 0 and diff[OBS_INDEX["speed"]] != 0
    assert np.count_nonzero(diff) == 2
    assert env.observation_space.contains(o1)


def test_terminates_on_leaving_the_corridor() -> None:
    env = gym.make("agv_env/Tracking-v0", scenario="circle", action_mode="ideal", max_lateral_error=1.0)
    env.reset(seed=0)
    for _ in range(500):
        obs, reward, terminated, truncated, info = env.step(np.array([-1.0, 0.0], np.float32))
        if terminated:
            break
    assert terminated and abs(info["lateral_error"]) > 1.0
    assert abs(obs[OBS_INDEX["lateral_error"]]) == pytest.approx(1.0)  # clipped to the bound
    assert env.observation_space.contains(obs)


def test_truncates_at_horizon() -> None:
    env = gym.make("agv_env/Tracking-v0", scenario="constant_heading", action_mode="ideal", horizon=0.5,
                   heading=0.0)
    env.reset(seed=0)
    steps = 0
    truncated = False
    while not truncated:
        _, _, terminated, truncated, info = env.step(np.zeros(2, np.float32))
        steps += 1
        assert not terminated
    assert steps == 50 and info["t"] == pytest.approx(0.5)


def test_non_finite_state_terminates_without_nan_in_obs() -> None:
    env = gym.make("agv_env/SineHeading-v0")
    env.reset(seed=0)
    env.unwrapped.core.S[0, 3] = np.nan  # corrupt the lateral velocity
    obs, reward, terminated, truncated, info = env.step(np.zeros(2, np.float32))
    assert terminated
    assert np.all(np.isfinite(obs)) and np.isfinite(reward)


def test_close_twice_and_registration_idempotent() -> None:
    env = gym.make("agv_env/SineHeading-v0")
    env.close()
    env.close()
    import importlib

    importlib.reload(agv_env)
    assert gym.make("agv_env:agv_env/Circle-v0").spec.id == "agv_env/Circle-v0"
    for env_id in IDS:
        spec = gym.spec(env_id)
        # no registered step limit: horizon is the one source of the episode length
        assert spec.max_episode_steps is None and spec.vector_entry_point is not None


def test_reward_terms_are_bounded_and_a_step_on_the_path_beats_leaving_it() -> None:
    """Every term in [-weight, 0] (alive: +weight) at the extremes: full voltage flipping sign
    every step, far off the path, at rest and at speed; so the reward of any step kept in the
    corridor exceeds 0, what terminating earns from then on."""
    from agv_env import default_config

    weights = default_config()["reward_weights"]
    penalties = sum(w for k, w in weights.items() if k != "alive")
    assert penalties < weights["alive"]
    for scenario, options in (("circle", {"lateral_offset": 3.9, "heading_offset": 0.6, "speed": 0.0}),
                              ("constant_heading", {"lateral_offset": -20.0, "heading_offset": -1.5, "speed": 40.0}),
                              ("random_road", {})):
        env = gym.make("agv_env/Tracking-v0", scenario=scenario, horizon=3.0)
        env.reset(seed=1, options=options)
        for k in range(300):
            sign = 1.0 if k % 2 else -1.0
            obs, reward, terminated, truncated, info = env.step(np.array([sign, -sign], np.float32))
            for name, value in info["rewards"].items():
                lo, hi = (0.0, weights[name]) if name == "alive" else (-weights[name], 0.0)
                assert lo - 1e-12 <= value <= hi + 1e-12, (scenario, name, value)
            if terminated or truncated:
                break
            assert reward >= weights["alive"] - penalties - 1e-12 > 0
        env.close()
    # the rate term is the total variation of the action: a full flip of both channels costs the whole weight
    env = gym.make("agv_env/Circle-v0")
    env.reset(seed=0)
    env.step(np.array([1.0, 1.0], np.float32))
    info = env.step(np.array([-1.0, -1.0], np.float32))[4]
    assert info["rewards"]["rate"] == pytest.approx(-weights["rate"])
