"""The batch core: N vehicles, each on its own reference, stepped by one compiled kernel.

The single env is this core with N = 1, the Gymnasium vector env and the SB3 VecEnv adapter are
the same core with N > 1; none of them loops over sub-envs in Python when stepping.

References live in one bank (a float64 array of table rows): the fixed scenarios' tables, built
once at construction, then one slot per vehicle for procedural roads, redrawn at its resets. A
per-vehicle meta row (:mod:`agv_env.layout` ``M_*``) says which rows are its table.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from agv_env import _backend
from agv_env import layout as L
from agv_env.config import ACTION_MODES, INITIAL_NOISE_KEYS, ROAD, ROAD_CORRIDOR, TYRE_MODELS, EnvConfig
from agv_env.dynamics import V_KIN_HIGH, lateral_stiffness_bound, pack_params
from agv_env.params import VehicleParams
from agv_env.references import Reference, build_reference, resample_path
from agv_env.roads import DT_ROAD, N_DRAWS, road_arguments, road_options
from agv_env.validation import finite

RESET_OPTION_KEYS = ("lateral_offset", "heading_offset", "speed")


def observation_bounds(cfg: EnvConfig, corridor: float) -> tuple[np.ndarray, np.ndarray]:
    """Finite bounds of every observation field, from the termination limit ``corridor`` [m] and
    physical limits; observations are clipped to them (only the lateral error at a terminating
    step reaches them in normal driving)."""
    highs = []
    for p in cfg.params_per_env or (cfg.params,):  # the widest over every sub-env's vehicle
        v_max = 1.5 * p.drive.no_load_speed * p.wheel_radius / p.drive.gear_ratio  # [m/s]
        rate_max = 2.0 * p.steering.no_load_speed / p.steering.gear_ratio  # road wheel [rad/s]
        hi = {
            "heading_error": np.pi, "heading_error_rate": 20.0, "speed_error": 2 * v_max,
            "lateral_error": corridor, "lateral_error_rate": v_max, "yaw_rate": 10.0,
            "lateral_velocity": v_max, "speed": v_max, "steer_angle": p.max_steer_angle,
            "steer_rate": max(rate_max, 10.0), "ref_yaw_rate": 10.0, "ref_yaw_accel": 100.0,
            "ref_speed": v_max, "ref_accel": 50.0,
        }
        highs.append([hi.get(name, 2.0) for name in L.OBS_FIELDS])  # curvature [1/m]
    high = np.max(np.array(highs, dtype=np.float32), axis=0)
    return -high, high


#: why the core ends an episode (``info["termination"]``; ``""`` while it goes on)
TERMINATION_REASONS: tuple[str, ...] = L.TERMINATIONS[1:]
_REASONS = np.array(L.TERMINATIONS, dtype=object)  # by the kernel's code


class TrackingCore:
    """State, parameters, references and buffers of ``num_envs`` vehicles.

    :param num_envs: number of vehicles N
    :param cfg: a configuration from :func:`make_config`
    """

    def __init__(self, num_envs: int, cfg: EnvConfig) -> None:
        if not isinstance(num_envs, (int, np.integer)) or isinstance(num_envs, bool) or num_envs < 1:
            raise ValueError(f"num_envs must be an integer >= 1, got {num_envs!r}")
        self.num_envs = n = int(num_envs)
        self.cfg = cfg
        self.params: VehicleParams = cfg["params"]
        per_env = cfg.get("params_per_env")
        if per_env is not None and len(per_env) != n:
            raise ValueError(f"params lists {len(per_env)} vehicles but there are {n} sub-envs; give one per "
                             "sub-env, or one preset name or VehicleParams for all")
        # each vehicle's nominal parameters (randomize draws around them)
        self.nominal: list[VehicleParams] = list(per_env) if per_env is not None else [self.params] * n
        dt_ctrl = 1.0 / cfg["control_frequency"]
        nsub = max(1, math.ceil(cfg["physics_frequency"] / cfg["control_frequency"] - 1e-9))
        # RK4 is stable for |lambda| dt < 2.78: keep |lambda| dt <= 2 at the fastest lateral mode
        # (the low-speed end of the dynamic model) over the params in use.
        stiff = max(lateral_stiffness_bound(p, V_KIN_HIGH) for p in self._extreme_params())
        nsub = max(nsub, math.ceil(stiff * dt_ctrl / 2.0))
        self.dt = dt_ctrl
        self.dt_sim = dt_ctrl / nsub
        horizon_steps = max(1, round(cfg["horizon"] * cfg["control_frequency"]))
        if cfg["max_episode_steps"] is not None:
            horizon_steps = min(horizon_steps, int(cfg["max_episode_steps"]))
        self.horizon_steps = horizon_steps
        self.duration = duration = 1.5 * cfg["horizon"] + max(cfg["preview_times"]) + 2.0
        # the reference bank: fixed tables first, then a road slot per vehicle
        self.scenarios: tuple[str, ...] = cfg["scenarios"]
        self._cum_weights = np.cumsum(cfg["scenario_weights"])
        self._cum_weights[-1] = 1.0
        user_corridor = cfg["max_lateral_error"]
        tables: list[np.ndarray] = []
        entries: list[np.ndarray | None] = []  # meta row of each fixed scenario; None: a road slot
        corridors: list[float] = []
        offset = 0
        self.road_args: np.ndarray | None = None
        for k, name in enumerate(self.scenarios):
            opts = cfg["options_by_scenario"][name]
            if name == ROAD or cfg.get("external"):  # a slot per vehicle, filled at its resets
                if name == ROAD:
                    self.road_args = road_arguments(road_options(opts), self.params)
                corridors.append(ROAD_CORRIDOR)
                entries.append(None)
                continue
            ref = build_reference(name, duration, **opts)
            corridor = ref.corridor if user_corridor is None else user_corridor
            corridors.append(ref.corridor)
            timing = L.TIMING_TIME if ref.timing == "time" else L.TIMING_PATH
            entries.append(_meta_row(offset, len(ref.table), ref.dt, timing, corridor, k, ref.initial_heading))
            tables.append(ref.table)
            offset += len(ref.table)
        self.road_rows = math.ceil(duration / DT_ROAD) + 1
        self._road_base = offset
        if any(e is None for e in entries):
            tables.append(np.zeros((n * self.road_rows, L.N_REF)))
        self.bank = np.concatenate(tables, axis=0) if len(tables) > 1 else tables[0]
        self._entries = entries
        self._road_corridor = ROAD_CORRIDOR if user_corridor is None else user_corridor
        #: the corridor half-width in force [m]: as configured, else the widest of the scenarios'
        self.max_lateral_error: float = max(corridors) if user_corridor is None else user_corridor
        self.meta = np.zeros((n, L.N_META))
        self.meta[:] = self._entry(0, 0)
        if entries[0] is None:  # each vehicle its own road slot
            self.meta[:, L.M_OFF] = self._road_base + np.arange(n) * self.road_rows
        c = np.zeros(L.N_CONFIG)
        c[L.C_MODE] = ACTION_MODES[cfg["action_mode"]]
        c[L.C_TYRE] = TYRE_MODELS[cfg["tyre_model"]]
        c[L.C_NSUB] = nsub
        c[L.C_DTSIM] = self.dt_sim
        c[L.C_DTCTRL] = dt_ctrl
        c[L.C_HSTEPS] = horizon_steps
        c[L.C_WINDOW] = 200
        c[L.C_WARM] = 1.0 if any(e is None for e in entries) else 0.0
        for k, name in enumerate(L.REWARD_TERMS):
            c[L.C_W0 + k] = cfg["reward_weights"][name]
        for k, name in enumerate(L.SCALED_TERMS):
            c[L.C_SCALE0 + k] = cfg["reward_scales"][name]
            c[L.C_SHAPE0 + k] = L.REWARD_SHAPES.index(cfg["reward_shapes"][name])
        self.obs_low, self.obs_high = observation_bounds(cfg, self.max_lateral_error)
        c[L.C_PREVIEW:L.C_PREVIEW + L.N_PREVIEW] = cfg["preview_times"]
        c[L.C_LO:L.C_LO + L.N_OBS] = self.obs_low
        c[L.C_HI:L.C_HI + L.N_OBS] = self.obs_high
        c[L.C_MAX_HEADING] = math.inf if cfg["max_heading_error"] is None else cfg["max_heading_error"]
        c[L.C_SLIP_TAN] = math.inf if cfg["max_slip_angle"] is None else math.tan(cfg["max_slip_angle"])
        c[L.C_MIN_SPEED] = -math.inf if cfg["min_speed_ratio"] is None else cfg["min_speed_ratio"]
        #: the kernel's configuration row (agv_env.layout ``C_*``): mode, tyre model, rates, reward
        #: weights, scales and shapes, preview times, observation bounds, loss-of-control and stall limits
        self.kernel_config = c
        self.P = np.tile(pack_params([self.params], self.dt_sim)[0], (n, 1)) if per_env is None \
            else pack_params(self.nominal, self.dt_sim)
        self.env_params: list[VehicleParams] = list(self.nominal)
        self.S = np.zeros((n, L.N_STATE))
        # info fields, reward terms, reward and termination code: out; obs, the observations
        self._use_outputs(np.zeros((n, L.N_OBS), dtype=np.float32), np.zeros((n, L.N_OUT)))
        self.flags = np.zeros((n, 2), dtype=np.bool_)
        self.no_skip = np.zeros(n, dtype=np.bool_)
        self.kernels = core_kernels(n)
        c[L.C_LANES] = lanes_per_block(n)
        noise = cfg["initial_noise"]
        #: amplitudes of the initial-state noise, the kernel's order: lateral, heading, speed
        self.initial_noise = np.array([noise[k] for k in INITIAL_NOISE_KEYS])
        self._no_options = np.full(3, np.nan)
        self._plain = len(self.scenarios) == 1 and entries[0] is not None and not cfg["randomize"]

    def __getstate__(self) -> dict[str, Any]:
        state = dict(self.__dict__)
        for name in ("info", "rew", "reward"):  # views into out: pickling would copy them apart
            state.pop(name)
        state.pop("kernels")  # chosen again where it is unpickled
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self.kernels = core_kernels(self.num_envs)
        self._use_outputs(self.obs, self.out)

    def _use_outputs(self, obs: np.ndarray, out: np.ndarray) -> None:
        """Make ``obs`` and ``out`` the core's output arrays (``info``, ``rew`` and ``reward``
        are views into ``out``)."""
        self.obs, self.out = obs, out
        self.info = out[:, :L.N_INFO]
        self.rew = out[:, L.OUT_REWARD0:L.OUT_REWARD]
        self.reward = out[:, L.OUT_REWARD]

    def detach_outputs(self) -> None:
        """Give the core copies of its output arrays to write from now on, so that the arrays
        handed out so far are never written again (a vector env returns them without copying)."""
        self._use_outputs(self.obs.copy(), self.out.copy())

    def _entry(self, k: int, row: int) -> np.ndarray:
        """Meta row of scenario k for vehicle ``row`` (its road slot for procedural roads)."""
        e = self._entries[k]
        if e is not None:
            return e
        return _meta_row(self._road_base + row * self.road_rows, self.road_rows, DT_ROAD, L.TIMING_PATH,
                         self._road_corridor, k, 0.0)

    def load_path(self, row: int, s: np.ndarray, x: np.ndarray, y: np.ndarray, psi: np.ndarray,
                  kappa: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Give vehicle ``row`` a path of its own (``external`` scenarios), before its reset.

        The path is given on an arc-length grid ``s`` [m] with its position [m], heading [rad],
        curvature [1/m] and speed profile [m/s]; it is resampled onto the vehicle's slot of the
        bank (time grid ``DT_ROAD``) and must be long enough for the slot's duration of travel.
        Returns the arc length [m] of every row of its table.
        """
        if not self.cfg.get("external"):
            raise ValueError("load_path is for envs built with an external scenario (make_config(external=...))")
        out = self.table_slot(row)
        sk = resample_path(s, x, y, psi, kappa, v, DT_ROAD, out)
        self.meta[row] = self._entry(0, row)
        self.meta[row, L.M_PSI0] = out[0, L.R_PSI]
        return sk

    def table_slot(self, row: int) -> np.ndarray:
        """Vehicle ``row``'s slot of the bank for roads and external paths, (road_rows, N_REF)."""
        off = self._road_base + row * self.road_rows
        return self.bank[off:off + self.road_rows]

    def _extreme_params(self) -> list[VehicleParams]:
        ranges = self.cfg["randomize"]
        nominal = list(dict.fromkeys(self.cfg.get("params_per_env") or (self.params,)))
        if not ranges:
            return nominal
        out = []
        for p in nominal:
            for pick in (0, 1):
                values: dict[str, Any] = {k: v[pick] for k, v in ranges.items()}
                out.append(dataclasses.replace(p, **values))
        return out

    def table(self, row: int) -> np.ndarray:
        """The reference table vehicle ``row`` tracks now, (K, N_REF) (a view into the bank)."""
        off, length = int(self.meta[row, L.M_OFF]), int(self.meta[row, L.M_LEN])
        return self.bank[off:off + length]

    @property
    def reference(self) -> Reference:
        """The :class:`agv_env.references.Reference` vehicle 0 tracks now."""
        m = self.meta[0]
        timing = "time" if m[L.M_TIMING] == L.TIMING_TIME else "path"
        return Reference(self.scenario_of(0), self.table(0), float(m[L.M_DT]), timing, float(m[L.M_PSI0]),
                         float(m[L.M_CORRIDOR]))

    def corridors(self) -> np.ndarray:
        """Each vehicle's corridor half-width on its current reference [m], (N,)."""
        return self.meta[:, L.M_CORRIDOR].copy()

    def scenario_of(self, row: int) -> str:
        """The scenario vehicle ``row`` tracks now."""
        return self.scenarios[int(self.meta[row, L.M_SCEN])]

    # -- reset ----------------------------------------------------------------------------------
    def reset_rows(self, rows: Sequence[int] | np.ndarray, rngs: Sequence[np.random.Generator],
                   options: Mapping[str, Any] | None = None) -> None:
        """Reset vehicles ``rows``, drawing from ``rngs[k]`` for row ``rows[k]``, then observe them.

        Per vehicle and in this order: its scenario (from a jumped copy of its generator, so the
        choice consumes nothing: a vehicle of a list then draws exactly what an env of the chosen
        scenario alone draws), its road (``random_road``), its parameters (``randomize``), its
        initial-state noise.
        """
        rows = np.asarray(rows, dtype=np.int64)
        fixed = self._no_options if options is None else _reset_options(options)
        ranges = self.cfg["randomize"]
        unit = np.empty((len(rows), 3))
        if self._plain:  # one fixed scenario, no randomization: only the initial noise is drawn
            for k, rng in enumerate(rngs):
                rng.random(out=unit[k])
        else:
            multi = len(self.scenarios) > 1
            new_params: list[VehicleParams] = []
            road_draws = np.empty((len(rows), N_DRAWS))
            road_rows: list[int] = []  # the vehicles that draw a new road, built together below
            for k, rng in enumerate(rngs):  # each vehicle draws from its own generator only
                row = int(rows[k])
                if multi:
                    pick = np.random.Generator(rng.bit_generator.jumped()).random()  # type: ignore[attr-defined]
                    scen = int(np.searchsorted(self._cum_weights, pick, side="right"))
                    self.meta[row] = self._entry(min(scen, len(self.scenarios) - 1), row)
                if self.road_args is not None and self._entries[int(self.meta[row, L.M_SCEN])] is None:  # a new road
                    rng.random(out=road_draws[len(road_rows)])
                    road_rows.append(row)
                if ranges:
                    draws: dict[str, Any] = {key: float(rng.uniform(lo, hi)) for key, (lo, hi) in ranges.items()}
                    p = dataclasses.replace(self.nominal[row], **draws)
                    new_params.append(p)
                    self.env_params[row] = p
                rng.random(out=unit[k])
            if ranges:
                self.P[rows] = pack_params(new_params, self.dt_sim)
            if road_rows:
                offsets = self.meta[road_rows, L.M_OFF].astype(np.int64)
                self.kernels.build_roads(road_draws[:len(road_rows)], self.road_args, self.duration, self.bank,
                                         offsets, self.road_rows)
        self.kernels.init(self.S, self.P, self.bank, self.meta, self.kernel_config, rows, unit, self.initial_noise,
                          fixed, self.obs, self.out, self.flags)

    def terminations(self, rows: np.ndarray | None = None) -> np.ndarray:
        """Why each vehicle of ``rows`` (default: all) terminated at the last step, as an object
        array: ``"non_finite"`` (its state is not finite), ``"corridor"`` (beyond its corridor),
        ``"loss_of_control"`` (heading error or body slip angle beyond its limit), ``"stall"`` (speed
        below ``min_speed_ratio`` of the reference speed), or ``""`` (it did not): the first of the
        kernel's tests, in that order, that ended the episode, as the kernel recorded it."""
        codes = self.out[:, L.OUT_TERMINATION] if rows is None else self.out[np.asarray(rows, dtype=np.int64),
                                                                               L.OUT_TERMINATION]
        return _REASONS.take(codes.astype(np.intp))

    def termination(self, row: int) -> str:
        """:meth:`terminations` of one vehicle."""
        return str(_REASONS[int(self.out[row, L.OUT_TERMINATION])])

    # -- step -----------------------------------------------------------------------------------
    def step(self, actions: np.ndarray, skip: np.ndarray | None = None, fresh: bool = False) -> None:
        """Advance every vehicle not in ``skip`` by one control period.

        :param actions: (N, 2) normalized actions; finite values outside [-1, 1] are clipped
        :param fresh: write the step's outputs into new ``obs`` and ``out`` arrays (the rows of
            ``skip`` carried over), as :meth:`detach_outputs` would but without copying the rows
            the step writes anyway; the old arrays are kept if the step raises
        :raises ValueError: on a wrong shape or a non-finite action (nothing is stepped)
        """
        a = np.asarray(actions, dtype=np.float64)
        if a.shape != (self.num_envs, 2):
            if a.size != 2 * self.num_envs:
                raise ValueError(f"action must have shape {(self.num_envs, 2) if self.num_envs > 1 else (2,)}, "
                                 f"got {np.shape(actions)}")
            a = a.reshape(self.num_envs, 2)
        obs, out = self.obs, self.out
        if fresh:  # the kernel writes every row it steps: only the skipped rows are carried over
            obs, out = np.empty_like(obs), np.empty_like(out)
            if skip is not None and skip.any():
                rows = np.flatnonzero(skip)
                obs[rows], out[rows] = self.obs[rows], self.out[rows]
        bad = self.kernels.step(self.S, self.P, self.bank, self.meta, self.kernel_config, a,
                                self.no_skip if skip is None else skip, obs, out, self.flags)
        if bad >= 0:
            raise ValueError(f"action {a[bad].tolist()} of env {bad} is not finite; actions must be "
                             "finite (values outside [-1, 1] are clipped); nothing was stepped")
        if fresh:
            self._use_outputs(obs, out)


def core_kernels(num_envs: int) -> _backend.Kernels:
    """The kernels of a core of ``num_envs`` vehicles: the serial ones (ahead of time where built)
    up to ``_backend.SERIAL_MAX_ENVS``, else numba's parallel JIT."""
    return _backend.kernels(parallel=num_envs > _backend.SERIAL_MAX_ENVS)


def lanes_per_block(num_envs: int) -> int:
    """Vehicles per block of the kernel's step: full blocks (agv_env.layout ``BLOCK``, the
    vectorized width) when there are enough vehicles, else as many blocks as numba has threads,
    so that a vector env of a few dozen vehicles still uses every core; one block for the serial
    kernel (up to ``_backend.SERIAL_MAX_ENVS`` vehicles). Results do not depend on it."""
    if num_envs <= _backend.SERIAL_MAX_ENVS:
        return max(1, num_envs)
    import numba  # the vector envs run numba's parallel kernel: already imported

    threads = max(1, int(numba.get_num_threads()))
    return min(L.BLOCK, -(-num_envs // threads))


def _meta_row(offset: int, length: int, dt: float, timing: int, corridor: float, scenario: int,
              heading: float) -> np.ndarray:
    """A vehicle's reference meta row (agv_env.layout ``M_*``)."""
    m = np.zeros(L.N_META)
    m[L.M_OFF], m[L.M_LEN], m[L.M_DT], m[L.M_TIMING] = offset, length, dt, timing
    m[L.M_CORRIDOR], m[L.M_SCEN], m[L.M_PSI0] = corridor, scenario, heading
    return m


def info_dict(values: list[float]) -> dict[str, Any]:
    """One vehicle's ``info`` from its row of :attr:`TrackingCore.out` (as a list): the info
    fields as plain floats and ``rewards``, the named reward terms."""
    info: dict[str, Any] = dict(zip(L.INFO_FIELDS, values))  # zip stops after the info fields
    info["rewards"] = dict(zip(L.REWARD_TERMS, values[L.N_INFO:]))
    return info


def _reset_options(options: Mapping[str, Any]) -> np.ndarray:
    """Reset options -> (lateral offset, heading offset, speed), NaN where not given."""
    if not isinstance(options, Mapping):
        raise ValueError(f"reset options must be a dict, got {type(options).__name__}")
    out = np.full(3, np.nan)
    for key, value in options.items():
        if key not in RESET_OPTION_KEYS:
            raise ValueError(f"unknown reset option {key!r}; valid options: {', '.join(RESET_OPTION_KEYS)}")
        out[RESET_OPTION_KEYS.index(key)] = finite(f"reset option {key!r}", value)
    return out
