"""The highway-env scenarios: checkers, determinism, collisions, the vehicle interface, the
lane centrelines, rendering, and STSMC and the shipped PPO driving each scenario."""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

pytest.importorskip("highway_env")

import agv_env
from agv_env import layout as L
from agv_env.highway import GAP_RANGE, TRAFFIC_FIELDS, AGVVehicle, centreline, sample_lane

IDS = tuple(agv_env.HIGHWAY_IDS)


@pytest.mark.parametrize("env_id", IDS)
def test_both_checkers_pass_without_warnings(env_id: str) -> None:
    from gymnasium.utils.env_checker import check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(gym.make(env_id).unwrapped)
        sb3_check_env(gym.make(env_id), warn=True)
    assert [str(w.message) for w in caught] == []


@pytest.mark.parametrize("env_id", IDS)
def test_same_seed_same_episode_traffic_included(env_id: str) -> None:
    rng = np.random.default_rng(0)
    actions = rng.uniform(-0.3, 0.3, size=(300, 2)).astype(np.float32)

    def run() -> tuple[list[np.ndarray], list[dict], list[np.ndarray]]:
        env = gym.make(env_id, horizon=3.0)
        obs, info = env.reset(seed=7)
        observations, infos, traffic = [obs], [info], []
        for a in actions:
            obs, _, terminated, truncated, info = env.step(a)
            observations.append(obs)
            infos.append(info)
            traffic.append(np.array([v.position for v in env.unwrapped.road.vehicles]))
            if terminated or truncated:
                break
        return observations, infos, traffic

    a, b = run(), run()
    assert len(a[0]) == len(b[0])
    for x, y in zip(a[0], b[0]):
        np.testing.assert_array_equal(x, y)
    assert a[1] == b[1]
    for x, y in zip(a[2], b[2]):
        np.testing.assert_array_equal(x, y)
    env = gym.make(env_id)
    o1, _ = env.reset(seed=3)
    env.step(np.zeros(2, np.float32))
    o2, _ = env.reset(seed=3)
    np.testing.assert_array_equal(o1, o2)


def _neighbour_alongside(env: gym.Env) -> None:
    """Put one of the IDM cars in the lane left of the AGV, level with it, at its speed."""
    u = env.unwrapped
    ego = u.vehicle
    other = next(v for v in u.road.vehicles if v is not ego)
    lane_index = (*ego.lane_index[:2], ego.lane_index[2] + 1)
    lane = u.road.network.get_lane(lane_index)
    s, _ = lane.local_coordinates(ego.position)
    other.position = lane.position(s, 0.0)
    other.heading = lane.heading_at(s)
    other.speed = other.target_speed = ego.speed
    other.lane_index = other.target_lane_index = lane_index
    other.lane = lane


def test_steering_into_a_neighbour_ends_the_episode_as_a_collision() -> None:
    env = gym.make("agv_env/Highway-v0", initial_lane_id=0)
    env.reset(seed=0)
    _neighbour_alongside(env)
    for _ in range(500):  # full left steering voltage, drive held
        obs, reward, terminated, truncated, info = env.step(np.array([1.0, 0.2], np.float32))
        if terminated or truncated:
            break
    assert terminated and not truncated
    assert info["termination"] == "collision" and info["crashed"] is True
    assert abs(info["lateral_error"]) < 4.0  # the car, not the corridor, ended it
    assert info["rewards"]["alive"] == 0.0
    assert reward == pytest.approx(sum(info["rewards"].values()))
    assert np.all(np.isfinite(obs))


def test_driving_straight_past_nobody_is_no_collision() -> None:
    env = gym.make("agv_env/Highway-v0", vehicles_count=0, horizon=2.0)
    env.reset(seed=0)
    for _ in range(200):
        _, _, terminated, truncated, info = env.step(np.zeros(2, np.float32))
        if terminated or truncated:
            break
    assert truncated and not terminated and info["termination"] == "" and info["gap"] == GAP_RANGE


@pytest.mark.slow
@pytest.mark.parametrize("env_id", IDS)
@pytest.mark.parametrize("policy", ["stsmc", "ppo"])
def test_stsmc_default_and_shipped_ppo_drive_20_s(env_id: str, policy: str) -> None:
    from controllers import STSMC

    if policy == "ppo":
        from train import load_default_policy

        pol = load_default_policy("voltage")
    else:
        pol = STSMC.from_preset("default")
    for seed in range(3):
        env = gym.make(env_id)
        obs, info = env.reset(seed=seed)
        steps = 0
        while True:
            action, _ = pol.predict(obs)
            obs, _, terminated, truncated, info = env.step(action)
            steps += 1
            if terminated or truncated:
                break
        assert not terminated, (seed, info["termination"], info["t"])
        assert steps == 2000 and info["t"] == pytest.approx(20.0)
        assert abs(info["lateral_error"]) < 1.5


def test_observation_layout_and_gap_to_the_car_ahead() -> None:
    env = gym.make("agv_env/Highway-v0")
    obs, info = env.reset(seed=1)
    u = env.unwrapped
    assert u.obs_fields == (*agv_env.OBS_FIELDS, *TRAFFIC_FIELDS) and obs.shape == (21,)
    assert obs[L.N_OBS] == pytest.approx(info["gap"]) and 0 < info["gap"] <= GAP_RANGE
    ego = u.vehicle
    front, _ = u.road.neighbour_vehicles(ego, ego.lane_index)
    expected = ego.lane.local_coordinates(front.position)[0] - ego.lane.local_coordinates(ego.position)[0]
    expected -= 0.5 * (ego.LENGTH + front.LENGTH)
    assert info["gap"] == pytest.approx(min(expected, GAP_RANGE), abs=1e-5)
    assert info["closing_speed"] == pytest.approx(ego.speed - front.speed if expected <= GAP_RANGE else 0.0)


def test_the_agv_is_a_highway_env_vehicle_whose_state_is_the_core() -> None:
    from highway_env.vehicle.kinematics import Vehicle

    env = gym.make("agv_env/Racetrack-v0")
    env.reset(seed=0)
    u = env.unwrapped
    ego = u.vehicle
    assert isinstance(ego, AGVVehicle) and isinstance(ego, Vehicle) and ego.attached
    for _ in range(30):
        _, _, _, _, info = env.step(np.array([0.1, 0.3], np.float32))
    np.testing.assert_array_equal(ego.position, [info["x"], info["y"]])
    assert ego.heading == info["heading"] and ego.speed == info["speed"]
    assert ego.LENGTH == pytest.approx(u.params.wheelbase + 2.0) and ego.WIDTH == u.params.width
    poly = ego.polygon()
    assert poly.shape == (5, 2)
    with pytest.raises(AttributeError, match="batch core"):
        ego.position = np.zeros(2)
    t0 = info["t"]
    ego.act(np.zeros(2))
    ego.step(0.05)  # highway-env's interface: whole control periods of the core
    assert u.core.info[0, L.I_T] == pytest.approx(t0 + 0.05)
    lane = u.road.network.get_lane(ego.lane_index)
    assert abs(lane.local_coordinates(ego.position)[1]) < 2.5  # its own lane, found without a search


def test_sample_lane_matches_highway_env_lanes() -> None:
    from highway_env.road.lane import CircularLane, SineLane, StraightLane

    lanes = [StraightLane([0, 0], [100, 30]), SineLane([0, 0], [300, 0], amplitude=5, pulsation=0.06, phase=0.3),
             CircularLane([10, -5], 20, 0.5, -2.0, clockwise=False), CircularLane([0, 0], 15, 0, 2.5)]
    s = np.linspace(0, 40, 17)
    for lane in lanes:
        pts, heads = sample_lane(lane, s)
        np.testing.assert_allclose(pts, [lane.position(v, 0) for v in s], atol=1e-9)
        np.testing.assert_allclose(heads, [lane.heading_at(v) for v in s], atol=1e-9)


def test_racetrack_centreline_is_continuous_and_within_its_bends() -> None:
    env = gym.make("agv_env/Racetrack-v0")
    env.reset(seed=0)
    net = env.unwrapped.road.network
    for lane_id in (0, 1):
        line = centreline(net, ("a", "b", lane_id), 10.0, 1500.0)  # about three laps
        steps = np.hypot(np.diff(line.x), np.diff(line.y))
        assert line.s[-1] >= 1500.0 and steps.max() < 1.0  # no jump at a lane join
        # the tightest bend has a 15 m radius; highway-env's joins have kinks of about a degree,
        # spread over the 5 m curvature smoothing
        assert np.abs(line.kappa).max() < 1 / 12.0
        assert np.all(np.isfinite(line.psi)) and len(set(line.lanes)) > 5


@pytest.mark.parametrize("env_id", IDS)
def test_rgb_frames_show_the_road_and_the_reference(env_id: str) -> None:
    env = gym.make(env_id, render_mode="rgb_array")
    env.reset(seed=0)
    env.step(np.zeros(2, np.float32))
    frame = env.render()
    assert frame.ndim == 3 and frame.shape[2] == 3 and frame.dtype == np.uint8
    blue = (frame[..., 0] < 30) & (frame[..., 1] > 120) & (frame[..., 1] < 180) & (frame[..., 2] > 220)
    assert blue.sum() > 50  # the reference line
    assert len(np.unique(frame.reshape(-1, 3), axis=0)) > 4  # road, markings, cars
    env.close()
    env.close()


def test_bad_keywords_name_the_key_and_the_choices() -> None:
    with pytest.raises(ValueError, match="scenario is 'highway'"):
        gym.make("agv_env/Highway-v0", scenario="circle")
    with pytest.raises(ValueError, match=r"unknown keyword 'lanes'.*lanes_count"):
        gym.make("agv_env/Highway-v0", lanes=2)
    with pytest.raises(ValueError, match="traffic_frequency must be <= control_frequency"):
        gym.make("agv_env/Highway-v0", traffic_frequency=500)
    with pytest.raises(ValueError, match="vehicles_count must be an integer >= 0"):
        gym.make("agv_env/Racetrack-v0", vehicles_count=-1)
    with pytest.raises(ValueError, match=r"highway_config: 'action'.*valid keys"):
        gym.make("agv_env/HighwayLaneKeeping-v0", highway_config={"action": {}})
    with pytest.raises(ValueError, match="initial_lane_id must be an integer in \\[0, 2\\]"):
        gym.make("agv_env/Highway-v0", initial_lane_id=3)
    with pytest.raises(ValueError, match="unknown speed_profile"):
        gym.make("agv_env/Racetrack-v0", speed_profile="fast")
    env = gym.make("agv_env/Racetrack-v0")
    env.reset(seed=0)
    with pytest.raises(ValueError, match="not finite"):
        env.step(np.array([np.nan, 0.0]))
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros(3))


def test_lane_keeping_starts_where_highway_env_starts_its_car() -> None:
    env = gym.make("agv_env/HighwayLaneKeeping-v0")
    _, info = env.reset(seed=0)
    assert info["lateral_error"] == pytest.approx(4.0)  # highway-env's start: 4 m right of the centre
    _, info = env.reset(seed=0, options={"lateral_offset": 0.0})
    assert info["lateral_error"] == pytest.approx(0.0, abs=1e-9)


def test_curvature_profile_slows_for_the_bends_and_sync_vectorization_works() -> None:
    env = gym.make("agv_env/Racetrack-v0")
    env.reset(seed=0)
    ref = env.unwrapped.reference
    v, kappa = ref.table[:, L.R_V], ref.table[:, L.R_KAPPA]
    assert v.max() <= 10.0 + 1e-9 and np.all(v[np.abs(kappa) > 0.05] < 9.0)
    assert np.all(v**2 * np.abs(kappa) <= 4.0 + 1e-6)
    envs = gym.make_vec("agv_env/Highway-v0", num_envs=2, vectorization_mode="sync")
    obs, _ = envs.reset(seed=0)
    assert obs.shape == (2, 21)
    obs, _, _, _, info = envs.step(np.zeros((2, 2), np.float32))
    assert info["gap"].shape == (2,)


# -- the CLI verbs accept the highway-env ids ------------------------------------------------------
def test_agv_train_bench_and_play_accept_highway_ids(tmp_path: Path) -> None:
    import csv

    from train.cli import main
    from train.trained import load_policy

    out = tmp_path / "runs"
    assert main(["train", "--scenario", "agv_env/Highway-v0", "--total-timesteps", "256", "--n-envs", "2",
                 "--n-steps", "64", "--batch-size", "64", "--n-epochs", "1", "--horizon", "1", "--eval-episodes", "1",
                 "--eval-every", "128", "--checkpoint-every", "128", "--out", str(out), "--no-progress-bar"]) == 0
    (run,) = [p for p in out.iterdir() if p.is_dir()]
    assert run.name.startswith("agv_env-Highway-v0__voltage__ppo__s0__")
    assert json.loads((run / "latest.json").read_text())["num_timesteps"] == 256
    policy = load_policy(run)
    assert policy.model.observation_space.shape == (21,)  # it reads gap and closing speed
    env = gym.make("agv_env/Highway-v0")
    obs, _ = env.reset(seed=0)
    action, _ = policy.predict(obs)
    assert action.shape == (2,) and np.all(np.isfinite(action))
    with pytest.raises(ValueError, match="reads 21 observation fields, got 19"):
        policy.predict(obs[:19])
    assert main(["train", "--scenario", "agv_env/Highway-v0", "circle", "--out", str(out)]) == 2  # not in a list

    bench_out = tmp_path / "bench"
    assert main(["bench", "--controllers", "stsmc-default", "ppo", "--scenarios", "agv_env/Racetrack-v0",
                 "--params", "thesis", "randomized", "--seeds", "2", "--horizon", "2", "--no-heatmap", "--no-plots",
                 "--out", str(bench_out), "--no-progress"]) == 0
    rows = list(csv.DictReader((bench_out / "results.csv").open()))
    from train.trained import shipped_seeds

    # stsmc-default's 4 episodes, then the same 4 for every shipped PPO training seed
    assert len(rows) == 4 * (1 + len(shipped_seeds("ppo", "voltage")))
    assert {r["scenario"] for r in rows} == {"agv_env/Racetrack-v0"}
    assert all(r["success"] == "True" for r in rows)

    video = tmp_path / "highway.gif"
    assert main(["play", "--controller", "stsmc-default", "--scenario", "agv_env/Highway-v0", "--horizon", "1",
                 "--video", str(video)]) == 0
    from PIL import Image

    with Image.open(video) as im:
        assert im.n_frames > 20
    assert main(["play", "--controller", "ppo", "--scenario", "agv_env/Nowhere-v0", "--video", str(video)]) == 2


def test_human_mode_draws_a_window_each_step() -> None:
    env = gym.make("agv_env/Racetrack-v0", render_mode="human", horizon=0.05)
    env.reset(seed=0)  # under SDL's dummy driver in the test run: a window nobody sees
    for _ in range(5):
        _, _, terminated, truncated, _ = env.step(np.zeros(2, np.float32))
        if terminated or truncated:
            break
    assert env.unwrapped._viewer is not None and not env.unwrapped._viewer.offscreen
    assert env.render() is None
    import pygame

    window = pygame.surfarray.array3d(pygame.display.get_surface()).swapaxes(0, 1)
    assert np.all(window == [0, 150, 255], axis=-1).sum() > 100  # the reference drawn over the road
    env.close()


@pytest.mark.parametrize("env_id", ["agv_env/Racetrack-v0", "agv_env/HighwayLaneKeeping-v0"])
def test_driving_into_an_obstacle_ends_the_episode_as_a_collision(env_id: str) -> None:
    from highway_env.vehicle.objects import Obstacle

    env = gym.make(env_id)
    env.reset(seed=0)
    u = env.unwrapped
    ego = u.vehicle
    ahead = ego.position + 8.0 * np.array([np.cos(ego.heading), np.sin(ego.heading)])
    u.road.objects.append(Obstacle(u.road, ahead))
    for _ in range(400):  # straight on, drive held
        obs, reward, terminated, truncated, info = env.step(np.array([0.0, 0.1], np.float32))
        if terminated or truncated:
            break
    assert terminated and not truncated
    assert info["termination"] == "collision" and info["crashed"] is True
    assert info["rewards"]["alive"] == 0.0 and reward == pytest.approx(sum(info["rewards"].values()))
    assert np.hypot(*(ego.position - ahead)) < 5.0  # it ended at the obstacle, not at the corridor
