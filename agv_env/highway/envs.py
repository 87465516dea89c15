"""The highway-env scenarios: the AGV's own dynamics and motors on highway-env roads, with
highway-env's traffic.

Each env owns a highway-env env (its road, its traffic, its viewer), in which the ego vehicle is
an :class:`agv_env.highway.vehicle.AGVVehicle` (installed through its action type, nothing of
highway-env patched), and a batch core of one vehicle whose reference is the ego lane's
centreline, loaded at every reset. The AGV steps at ``control_frequency`` (100 Hz); the other
vehicles act and step, and collisions are checked, at ``traffic_frequency`` (highway-env's own
simulation rate of the scenario by default), so the traffic costs what it costs in highway-env.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, ClassVar, SupportsFloat

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from highway_env.envs.highway_env import HighwayEnvFast
from highway_env.envs.lane_keeping_env import LaneKeepingEnv
from highway_env.envs.racetrack_env import ConnectedLaneRacetrackEnv

from agv_env import layout as L
from agv_env.config import make_config
from agv_env.core import TERMINATION_REASONS, TrackingCore, info_dict
from agv_env.highway.lanes import centreline, speed_profile
from agv_env.highway.vehicle import AGVSpaces, AGVVehicle
from agv_env.validation import choice, integer, positive

#: the observation fields the highway ids add after agv_env.OBS_FIELDS
TRAFFIC_FIELDS: tuple[str, ...] = ("gap", "closing_speed")
GAP_RANGE = 200.0  # gap reported when no vehicle is ahead in the ego's lane within it [m]
# info["termination"]: why an episode ended
TERMINATIONS = ("", "collision", *TERMINATION_REASONS)
SPEED_PROFILES = ("constant", "curvature")
# the highway-env config keys these envs set themselves (not through highway_config)
_OWNED_KEYS = ("action", "observation", "simulation_frequency", "policy_frequency", "lanes_count",
               "vehicles_count", "other_vehicles", "offscreen_rendering", "controlled_vehicles")


class _LaneKeepingRoad(AGVSpaces, LaneKeepingEnv):
    """highway-env's lane-keeping-v0 road and start, with the AGV as its vehicle."""


class _RacetrackRoad(AGVSpaces, ConnectedLaneRacetrackEnv):
    """highway-env's racetrack-v1 road, with the AGV as its ego vehicle."""


class _HighwayRoad(AGVSpaces, HighwayEnvFast):
    """highway-env's highway-fast-v0 road and IDM traffic, with the AGV as its ego vehicle."""


class RoadTrackingEnv(gym.Env[np.ndarray, np.ndarray]):
    """Base of the highway-env scenarios (see the subclasses for each one's spec)."""

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 100}  # noqa: RUF012
    SCENARIO: ClassVar[str] = ""
    ROAD: ClassVar[Any] = LaneKeepingEnv

    @classmethod
    def default_config(cls) -> dict[str, Any]:
        """The keys these envs add to :func:`agv_env.config.default_config` (or whose defaults they
        change), with units; subclasses update them (highway-env's ``default_config`` pattern)."""
        return {
            "speed": 20.0,  # reference speed; the cap of the curvature profile [m/s]
            "speed_profile": "constant",  # constant | curvature (lateral-acceleration limited)
            "max_lateral_accel": 4.0,  # lateral-acceleration limit of the curvature profile [m/s^2]
            "max_longitudinal_accel": 2.0,  # acceleration limit between its speeds [m/s^2]
            "traffic_frequency": 10.0,  # rate of the other vehicles and the collision checks [Hz]
            "max_lateral_error": 4.0,  # corridor half-width around the lane centre [m]
            "highway_config": {},  # merged into the highway-env env's config (its own keys, e.g. screen_width)
        }

    def __init__(self, render_mode: str | None = None, **kwargs: Any) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"unknown render_mode {render_mode!r}; valid choices: None, human, rgb_array")
        extra = self.default_config()
        self.config = cfg = make_config(kwargs, external=self.SCENARIO, defaults=extra,
                                        validate_extras=lambda c: _validate(c, extra, self.ROAD))
        self.render_mode = render_mode
        self.core = TrackingCore(1, cfg)
        self.params = cfg["params"]
        self.dt = self.core.dt
        self._ticks = max(1, round(cfg["control_frequency"] / cfg["traffic_frequency"]))
        self.traffic_dt = self._ticks * self.dt  # [s]: whole control periods
        self.metadata = {**self.metadata, "render_fps": round(cfg["control_frequency"])}
        hw_config = {**self._road_config(cfg), **cfg["highway_config"],
                     "simulation_frequency": 1.0 / self.traffic_dt, "policy_frequency": 1.0 / self.traffic_dt,
                     "offscreen_rendering": render_mode != "human"}
        self._hw = self.ROAD(config=hw_config)
        low, high = self.core.obs_low, self.core.obs_high
        v_max = float(high[L.O_SPEED])
        self._obs_low = np.concatenate([low, np.array([0.0, -2 * v_max], dtype=np.float32)])
        self._obs_high = np.concatenate([high, np.array([GAP_RANGE, 2 * v_max], dtype=np.float32)])
        self.observation_space = spaces.Box(self._obs_low, self._obs_high, dtype=np.float32)
        self._closing_range = (float(self._obs_low[-1]), float(self._obs_high[-1]))
        self.action_space = spaces.Box(-1.0, 1.0, (2,), np.float32)
        self.obs_fields: tuple[str, ...] = (*L.OBS_FIELDS, *TRAFFIC_FIELDS)
        self._noise = cfg["obs_noise"]
        self._ego: Any = None  # the AGVVehicle, from the first reset on
        self._leader: Any = None
        self._leader_lane: Any = None
        self._leader_s = self._leader_speed = 0.0
        self._gap, self._closing = GAP_RANGE, 0.0
        self._k = 0
        self._viewer: Any = None

    def _road_config(self, cfg: Mapping[str, Any]) -> dict[str, Any]:
        """The highway-env config keys this scenario sets from its own keys."""
        return {}

    # -- reset ----------------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None,
              options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        hw = self._hw
        hw.reset(seed=int(self.np_random.integers(2**31 - 1)))  # the road and its traffic
        ego = hw.vehicle
        if not isinstance(ego, AGVVehicle):  # pragma: no cover - the action type guarantees it
            raise RuntimeError("the highway-env env did not create an AGVVehicle ego")
        core, cfg = self.core, self.config
        lane_index = ego.lane_index
        s0, lat0 = ego.lane.local_coordinates(ego.position)
        length = cfg["speed"] * core.duration * 1.05 + 50.0
        line = centreline(hw.road.network, lane_index, s0, length)
        v = speed_profile(line.kappa, line.s, cfg["speed"], cfg["speed_profile"], cfg["max_lateral_accel"],
                          cfg["max_longitudinal_accel"])
        s_rows = core.load_path(0, line.s, line.x, line.y, line.psi, line.kappa, v)
        lane_rows = line.lane[np.minimum(np.searchsorted(line.s, s_rows), len(line.s) - 1)]
        opts = dict(options or {})
        if abs(lat0) > 1e-6 and "lateral_offset" not in opts:  # the scenario starts off the centre
            opts["lateral_offset"] = float(lat0)
        core.reset_rows([0], [self.np_random], opts)
        ego.attach(core, 0, line.lanes, lane_rows)
        self._ego = ego
        self._k = 0
        self._find_leader()
        if self.render_mode == "human":
            self.render()
        return self._observation(), self._info(terminated=False)

    # -- step -----------------------------------------------------------------------------------
    def step(self, action: Any) -> tuple[np.ndarray, SupportsFloat, bool, bool, dict[str, Any]]:
        ego = self._ego
        if ego is None:
            raise gym.error.ResetNeeded("call reset() before step()")
        if np.size(action) != 2:
            raise ValueError(f"action must have shape (2,), got {np.shape(action)}")
        ego.act(action)
        ego.step(self.dt)
        self._k += 1
        if self._k % self._ticks == 0:
            self._traffic_step()
        else:
            self._update_traffic()
        core = self.core
        terminated = bool(core.flags[0, 0]) or ego.crashed
        truncated = bool(core.flags[0, 1]) and not terminated
        reward = float(core.reward[0])
        if ego.crashed and not core.flags[0, 0]:  # the crash step earns no alive bonus
            reward -= float(core.rew[0, L.W_ALIVE])
            core.reward[0] = reward
            core.rew[0, L.W_ALIVE] = 0.0
        info = self._info(terminated)
        if self.render_mode == "human":
            self.render()
        return self._observation(), reward, terminated, truncated, info

    def _traffic_step(self) -> None:
        """One step of highway-env's traffic (``Road.act`` and ``Road.step`` with the AGV, which
        has already moved, left out), its collision checks, and the leader's search."""
        road = self._hw.road
        ego = self._ego
        dt = self.traffic_dt
        road.act()  # the ego's act() keeps its action
        vehicles = road.vehicles
        for v in vehicles:
            if v is not ego:
                v.step(dt)
        if any(v.check_collisions for v in vehicles if v is not ego):
            for i, v in enumerate(vehicles):
                for other in vehicles[i + 1:]:
                    v.handle_collisions(other, dt)
                for other in road.objects:
                    v.handle_collisions(other, dt)
        else:  # as highway-fast-v0: only the ego's collisions (pairs of others would be skipped)
            for other in vehicles:
                ego.handle_collisions(other, dt)
            for other in road.objects:
                ego.handle_collisions(other, dt)
        self._find_leader()

    def _find_leader(self) -> None:
        """The vehicle ahead in the ego's lane (at the traffic rate: the others move only then)."""
        ego = self._ego
        lane = ego.lane
        front, _ = self._hw.road.neighbour_vehicles(ego, ego.lane_index)
        self._leader = front
        self._leader_lane = lane
        if front is not None:
            self._leader_s = lane.local_coordinates(front.position)[0] - 0.5 * (ego.LENGTH + front.LENGTH)
            self._leader_speed = front.speed
        self._update_traffic()

    def _update_traffic(self) -> None:
        """Gap [m] (bumper to bumper, along the ego's lane) and closing speed [m/s] to the vehicle
        ahead in the ego's lane; ``GAP_RANGE`` and 0 when there is none within it."""
        gap, closing = GAP_RANGE, 0.0
        if self._leader is not None:
            ego = self._ego
            gap = self._leader_s - self._leader_lane.local_coordinates(ego.position)[0]
            if gap <= GAP_RANGE:
                closing = ego.speed - self._leader_speed
            gap = min(max(gap, 0.0), GAP_RANGE)
        self._gap, self._closing = gap, closing

    def _observation(self) -> np.ndarray:
        gap, closing = self._gap, self._closing
        obs = np.empty(L.N_OBS + 2, dtype=np.float32)
        obs[:L.N_OBS] = self.core.obs[0]  # inside its bounds already
        obs[L.N_OBS] = gap  # in [0, GAP_RANGE]
        obs[L.N_OBS + 1] = min(max(closing, self._closing_range[0]), self._closing_range[1])
        if self._noise is not None:
            obs[:L.N_OBS] += self.np_random.normal(0.0, self._noise).astype(np.float32)
            np.clip(obs, self._obs_low, self._obs_high, out=obs)
        return obs

    def _info(self, terminated: bool) -> dict[str, Any]:
        core, ego = self.core, self._ego
        values = core.out[0].tolist()
        info = info_dict(values)
        info["gap"], info["closing_speed"] = self._gap, self._closing
        crashed = bool(ego.crashed) if ego is not None else False
        info["crashed"] = crashed
        reason = ""
        if terminated:  # a crash, else the core's reason (its corridor or a non-finite state)
            reason = "collision" if crashed else core.termination(0)
        info["termination"] = reason
        return info

    # -- what the core envs also have ---------------------------------------------------------
    @property
    def reference(self) -> Any:
        """The :class:`agv_env.references.Reference` the AGV tracks now (the lane centreline)."""
        return self.core.reference

    @property
    def scenario(self) -> str:
        return self.SCENARIO

    @property
    def road(self) -> Any:
        """highway-env's ``Road`` of the current episode (its network and vehicles)."""
        return self._hw.road

    @property
    def vehicle(self) -> AGVVehicle | None:
        """The AGV, as a highway-env vehicle."""
        return self._ego

    # -- rendering ------------------------------------------------------------------------------
    def render(self) -> np.ndarray | None:
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode='rgb_array' or 'human' to make")
            return None
        from highway_env.envs.common.graphics import EnvViewer

        if self._viewer is None:
            self._viewer = EnvViewer(self._hw)
            self._viewer.enabled = True  # highway-env skips drawing under SDL's dummy driver; offscreen works
        viewer = self._viewer
        viewer.display()
        self._draw_reference(viewer.sim_surface)
        if self.render_mode == "human":
            import pygame

            viewer.screen.blit(viewer.sim_surface, (0, 0))
            pygame.display.flip()
            viewer.handle_events()
            return None
        return viewer.get_image()

    def _draw_reference(self, surface: Any) -> None:
        """The reference (the lane centreline the AGV tracks) over the next seconds."""
        import pygame

        core = self.core
        table = core.table(0)
        j = int(core.S[0, L.S_IDX])
        rows = table[max(j - 40, 0):j + 300:2, :2]
        if len(rows) > 1:
            pts = [surface.vec2pix(p) for p in rows]
            pygame.draw.lines(surface, (0, 150, 255), False, pts, max(1, surface.pix(0.3)))

    def close(self) -> None:
        if self._viewer is not None:
            self._viewer.close()
            self._viewer = None


class HighwayLaneKeepingEnv(RoadTrackingEnv):
    r"""Lane keeping on highway-env's lane-keeping road, with this project's vehicle.

    ## Description
    highway-env's ``lane-keeping-v0`` road: a 74 m straight, a 20 m link, then a sine lane of
    5 m amplitude and 100 m period (10 m wide lanes). The AGV (the dynamic bicycle with its DC
    motors of :class:`agv_env.envs.TrackingEnv`, as a highway-env vehicle) starts where
    highway-env starts its car, 4 m right of the lane centre, and tracks the centreline at
    ``speed`` (8.3 m/s, highway-env's). No traffic.

    ## Action Space
    ``Box(-1, 1, (2,), float32)`` with the ``action_mode`` of the core envs (voltage, setpoint,
    ideal); see :class:`agv_env.envs.TrackingEnv`.

    ## Observation Space
    ``Box`` float32 of 21 fields: the 19 of ``agv_env.OBS_FIELDS`` (same order, units and bounds
    as the core envs), then ``gap`` [m] in [0, 200] (bumper to bumper, to the vehicle ahead in
    the AGV's lane; 200 when there is none within 200 m) and ``closing_speed`` [m/s] (AGV speed
    minus its speed; 0 when there is none). ``env.obs_fields`` names them.

    ## Rewards
    The core envs' named terms (``info["rewards"]``): lateral, heading, speed, effort, rate,
    alive. A step that ends in a collision earns no alive bonus.

    ## Starting State
    At highway-env's start (lateral offset -4 m; ``reset(options={"lateral_offset": 0})`` starts
    on the centre), with the core envs' heading and speed noise.

    ## Episode End
    Terminated on a collision, beyond ``max_lateral_error`` (5 m: out of the lane) or a
    non-finite state, with the reason in ``info["termination"]``; truncated after ``horizon``.

    ## Arguments
    Every core env keyword (``action_mode``, ``params``, ``tyre_model``, ``horizon``,
    ``randomize``, ``obs_noise``, ...) except the scenario's, and ``speed`` [m/s],
    ``speed_profile``, ``max_lateral_accel`` [m/s^2], ``max_longitudinal_accel`` [m/s^2],
    ``traffic_frequency`` [Hz], ``highway_config`` (passed to highway-env).

    ## Version History
    * v0: Initial version.

    ## Example
    >>> import gymnasium as gym
    >>> import agv_env
    >>> env = gym.make("agv_env/HighwayLaneKeeping-v0")
    >>> obs, info = env.reset(seed=0)
    >>> obs.shape, round(info["lateral_error"], 2)
    ((21,), 4.0)
    """

    SCENARIO = "highway_lane_keeping"
    ROAD = _LaneKeepingRoad

    @classmethod
    def default_config(cls) -> dict[str, Any]:
        cfg = super().default_config()
        cfg.update({"speed": 8.3, "max_lateral_error": 5.0, "traffic_frequency": 10.0})
        return cfg


class RacetrackTrackingEnv(RoadTrackingEnv):
    r"""Racetrack: highway-env's racetrack-v1 circuit, at a curvature-limited speed.

    ## Description
    highway-env's ``racetrack-v1`` road (a closed circuit of two 5 m lanes, bends of 15 to 25 m
    radius). The AGV starts on one of its lanes where highway-env starts its car, and tracks that
    lane's centreline round the circuit at a speed capped at ``speed`` (10 m/s, the track's
    speed limit) and at sqrt(``max_lateral_accel`` / |kappa|) in the bends (4 m/s^2), changing at
    most ``max_longitudinal_accel`` (2 m/s^2). ``vehicles_count`` (0) is highway-env's
    ``other_vehicles``: when > 0, an IDM car ahead and up to ``vehicles_count`` - 1 more.

    ## Action Space, Observation Space, Rewards
    As :class:`HighwayLaneKeepingEnv`: the core envs' actions; 21 fields (the core's 19, gap,
    closing speed); the core's reward terms.

    ## Starting State
    On the lane centre, with the core envs' initial noise.

    ## Episode End
    Terminated on a collision, beyond ``max_lateral_error`` (5 m: one lane width) or a
    non-finite state (``info["termination"]``); truncated after ``horizon``.

    ## Arguments
    As :class:`HighwayLaneKeepingEnv`, plus ``vehicles_count``.

    ## Version History
    * v0: Initial version.

    ## Example
    >>> import gymnasium as gym
    >>> import agv_env
    >>> env = gym.make("agv_env/Racetrack-v0")
    >>> obs, info = env.reset(seed=0)
    >>> obs, reward, terminated, truncated, info = env.step([0.0, 0.0])
    >>> info["termination"], round(info["t"], 2)
    ('', 0.01)
    """

    SCENARIO = "racetrack"
    ROAD = _RacetrackRoad

    @classmethod
    def default_config(cls) -> dict[str, Any]:
        cfg = super().default_config()
        cfg.update({"speed": 10.0, "speed_profile": "curvature", "max_lateral_error": 5.0,
                    "traffic_frequency": 15.0, "vehicles_count": 0})
        return cfg

    def _road_config(self, cfg: Mapping[str, Any]) -> dict[str, Any]:
        return {"other_vehicles": cfg["vehicles_count"]}


class HighwayTrackingEnv(RoadTrackingEnv):
    r"""Highway: keep the lane at the reference speed in highway-env's IDM traffic, without
    colliding.

    ## Description
    highway-env's ``highway-fast-v0`` scene: ``lanes_count`` (3) straight 4 m lanes and
    ``vehicles_count`` (20) IDM/MOBIL cars (desired speeds 21-24 m/s, spawned ahead of the ego,
    changing lanes, slowing in queues), stepped at ``traffic_frequency`` (5 Hz, highway-fast-v0's
    rate; as there, only the ego's collisions are checked). The AGV tracks its lane's centreline
    at ``speed`` (20 m/s). At that speed STSMC ``default`` and the shipped PPO policy, which
    never brake for traffic, finished 50 of 50 seeded 20 s episodes; at 22 m/s they rear-end a
    slowed car in 6 and 3 of 30: there a policy must read ``gap`` and ``closing_speed``.

    ## Action Space, Observation Space, Rewards
    As :class:`HighwayLaneKeepingEnv`. ``gap`` and ``closing_speed`` are updated every step from
    the vehicle ahead found at the last traffic step.

    ## Starting State
    On the centre of a random lane (``initial_lane_id`` None) or lane ``initial_lane_id``, with
    the core envs' initial noise.

    ## Episode End
    Terminated on a collision (``info["termination"] == "collision"``, ``info["crashed"]``),
    beyond ``max_lateral_error`` (4 m: the next lane's centre) or a non-finite state; truncated
    after ``horizon``.

    ## Arguments
    As :class:`HighwayLaneKeepingEnv`, plus ``lanes_count``, ``vehicles_count`` and
    ``initial_lane_id``.

    ## Version History
    * v0: Initial version.

    ## Example
    >>> import gymnasium as gym
    >>> import agv_env
    >>> env = gym.make("agv_env/Highway-v0")
    >>> obs, info = env.reset(seed=0)
    >>> len(env.unwrapped.road.vehicles), info["gap"] > 0
    (21, True)
    """

    SCENARIO = "highway"
    ROAD = _HighwayRoad

    @classmethod
    def default_config(cls) -> dict[str, Any]:
        cfg = super().default_config()
        cfg.update({"speed": 20.0, "max_lateral_error": 4.0, "traffic_frequency": 5.0,
                    "lanes_count": 3, "vehicles_count": 20, "initial_lane_id": None})
        return cfg

    def _road_config(self, cfg: Mapping[str, Any]) -> dict[str, Any]:
        return {"lanes_count": cfg["lanes_count"], "vehicles_count": cfg["vehicles_count"],
                "initial_lane_id": cfg["initial_lane_id"]}


def _validate(cfg: dict[str, Any], extra: Mapping[str, Any], road: Any) -> None:
    """Check the keys the highway-env scenarios add (ValueError naming the key and the valid range)."""
    for key in ("speed", "max_lateral_accel", "max_longitudinal_accel", "traffic_frequency"):
        cfg[key] = positive(key, cfg[key])
    if cfg["traffic_frequency"] > cfg["control_frequency"]:
        raise ValueError(f"traffic_frequency must be <= control_frequency ({cfg['control_frequency']} Hz), "
                         f"got {cfg['traffic_frequency']}")
    choice("speed_profile", cfg["speed_profile"], SPEED_PROFILES)
    for key, low in (("vehicles_count", 0), ("lanes_count", 1)):
        if key in extra:
            cfg[key] = integer(key, cfg[key], low)
    if "initial_lane_id" in extra and cfg["initial_lane_id"] is not None:
        cfg["initial_lane_id"] = integer("initial_lane_id", cfg["initial_lane_id"], 0, cfg["lanes_count"] - 1)
    given = cfg["highway_config"]
    if not isinstance(given, Mapping):
        raise ValueError(f"highway_config must be a dict of highway-env config keys, got {given!r}")
    valid = set(road.default_config()) - set(_OWNED_KEYS)
    for key in given:
        if key not in valid:
            raise ValueError(f"highway_config: {key!r} is not a highway-env key this env passes on; "
                             f"valid keys: {', '.join(sorted(valid))}")
    cfg["highway_config"] = dict(given)
