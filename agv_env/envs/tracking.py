"""Gymnasium environments: the single ``TrackingEnv`` and the native ``TrackingVectorEnv``."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from agv_env import layout as L
from agv_env.config import make_config
from agv_env.core import TrackingCore, info_dict
from agv_env.params import VehicleParams

RENDER_MODES = ("human", "rgb_array")


def _check_render_mode(render_mode: str | None, valid: tuple[str, ...]) -> None:
    if render_mode is not None and render_mode not in valid:
        raise ValueError(f"unknown render_mode {render_mode!r}; valid choices: None, {', '.join(valid)}")


def batch_rngs(seed: int | Sequence[int | None] | None, n: int,
               current: list[np.random.Generator] | None) -> list[np.random.Generator]:
    """One generator per sub-env: sub-env i gets ``seed + i`` (the Gymnasium and SB3
    convention); ``seed=None`` keeps existing generators or draws fresh entropy."""
    if seed is None:
        return current if current is not None else [seeding.np_random(None)[0] for _ in range(n)]
    if isinstance(seed, (int, np.integer)):
        return [seeding.np_random(int(seed) + i)[0] for i in range(n)]
    seeds = list(seed)
    if len(seeds) != n:
        raise ValueError(f"seed list must have one seed per env ({n}), got {len(seeds)}")
    old = current or [seeding.np_random(None)[0] for _ in range(n)]
    return [old[i] if s is None else seeding.np_random(int(s))[0] for i, s in enumerate(seeds)]


class _CoreOwner:
    """What the single and the vector env share: the config, the batch core, the renderer."""

    metadata: dict[str, Any]
    render_mode: str | None

    def _own_core(self, num_envs: int, render_mode: str | None, valid_modes: tuple[str, ...],
                  kwargs: dict[str, Any]) -> None:
        _check_render_mode(render_mode, valid_modes)
        self.config = make_config(kwargs)
        self.core = TrackingCore(num_envs, self.config)
        self.params: VehicleParams = self.config["params"]
        self.render_mode = render_mode
        self.metadata = {**self.metadata, "render_fps": round(self.config["control_frequency"])}
        self._noise = self.config["obs_noise"]
        self._renderer: Any = None
        self._trail: list[tuple[float, ...]] = []

    @property
    def reference(self) -> Any:
        """The :class:`agv_env.references.Reference` sub-env 0 tracks now (its ``table``: columns
        of :mod:`agv_env.layout` ``R_*`` on its time grid)."""
        return self.core.reference

    @property
    def scenario(self) -> str:
        """The scenario sub-env 0 tracks now (one of ``config["scenarios"]``)."""
        return self.core.scenario_of(0)

    def _record(self) -> None:
        """Remember sub-env 0's position and errors for the trail and the error strip."""
        row = self.core.info[0]
        self._trail.append((row[L.I_X], row[L.I_Y], row[L.I_HEADING_ERROR], row[L.I_SPEED_ERROR]))

    def _draw(self, mode: str) -> np.ndarray | None:
        from agv_env.rendering import Renderer

        if self._renderer is None:
            self._renderer = Renderer(self.params, mode, self.metadata["render_fps"])
        return self._renderer.draw(self.core.S[0], self._trail, self.core.table(0))

    def _close_renderer(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None


class TrackingEnv(_CoreOwner, gym.Env[np.ndarray, np.ndarray]):
    r"""An autonomous ground vehicle tracking a reference: dynamic bicycle plus DC motors.

    ## Description
    The vehicle is the body-frame 2-DOF dynamic bicycle of Rajamani ch. 2 (linear tyres with atan
    slip angles by default) with a kinematic blend below 1.5 m/s, driven through a steering DC motor
    (gearbox to the road-wheel angle, mechanical stops) and a drive DC motor (reduction to the
    wheels, the vehicle mass reflected, rolling and aerodynamic load). The motors' linear parts are
    discretized exactly (zero-order hold) and the body is integrated by RK4 at
    ``physics_frequency``; the policy acts at ``control_frequency``. The reference is one of the
    scenarios of :mod:`agv_env.references` (the thesis's sine heading and heading step, a circle,
    the ISO 3888-2 double lane change, a figure eight, or user waypoints), a procedural road of
    :mod:`agv_env.roads` drawn anew at every reset (``random_road``), or a list of these from
    which every reset draws one. The motor drivers limit the current inside the integration
    (:mod:`agv_env.actuators`).

    ## Action Space
    ``Box(-1, 1, (2,), float32)``: [steering channel, drive channel]. Finite values outside
    [-1, 1] are clipped; NaN or inf raises ``ValueError``. Their meaning depends on
    ``action_mode``:

    | mode       | steering channel (x1)                     | drive channel (x1)                  |
    |------------|-------------------------------------------|-------------------------------------|
    | `voltage`  | steering motor voltage / Vmax (12 V)      | drive motor voltage / Vmax (360 V)  |
    | `setpoint` | road-wheel angle setpoint / delta_max     | drive torque command / (kb Imax)    |
    | `ideal`    | road-wheel angle / delta_max, applied now | longitudinal accel. / max_accel     |

    ## Observation Space
    ``Box`` float32 of 19 fields in SI units; the index of each is ``agv_env.OBS_INDEX[name]``.
    Errors are reference minus actual; the lateral error is positive when the path lies to the
    vehicle's left. Values are clipped to the bounds (reached only at a terminating step).

    | index | name                   | unit    | bound                          |
    |-------|------------------------|---------|--------------------------------|
    | 0     | heading_error          | rad     | +-pi (wrapped)                 |
    | 1     | heading_error_rate     | rad/s   | +-20                           |
    | 2     | speed_error            | m/s     | +-2 v_max                      |
    | 3     | lateral_error          | m       | +-max_lateral_error            |
    | 4     | lateral_error_rate     | m/s     | +-v_max                        |
    | 5     | yaw_rate               | rad/s   | +-10                           |
    | 6     | lateral_velocity       | m/s     | +-v_max                        |
    | 7     | speed                  | m/s     | +-v_max                        |
    | 8     | steer_angle            | rad     | +-delta_max                    |
    | 9     | steer_rate             | rad/s   | +-max(2 x no-load rate, 10)    |
    | 10    | ref_yaw_rate           | rad/s   | +-10                           |
    | 11    | ref_yaw_accel          | rad/s^2 | +-100                          |
    | 12    | ref_speed              | m/s     | +-v_max                        |
    | 13    | ref_accel              | m/s^2   | +-50                           |
    | 14-18 | curvature_preview_0..4 | 1/m     | +-2; at ``preview_times`` ahead |

    v_max is 1.5 x the drive motor's no-load vehicle speed (69 m/s with the shipped motor).

    ## Rewards
    A weighted sum of named terms, each reported in ``info["rewards"]``, each a number in [-1, 0]
    times its weight of ``reward_weights`` (default in parentheses): ``lateral``
    -min(1, |e_lat| / 2 m)^2 (0.6), ``heading`` -(e_psi / pi)^2 (0.1), ``speed``
    -min(1, |e_v| / 5 m/s)^2 (0.1), ``effort`` -|a|^2 / 2 (0.01), ``rate`` -|a - a_prev|_1 / 4,
    the total variation of the normalized action (0.1), and ``alive`` +1 per step (1).
    ``reward_scales`` sets the three tracking terms' scales (``lateral`` 2 m, ``heading`` pi rad,
    ``speed`` 5 m/s by default): a smaller scale asks for more precision and saturates sooner;
    ``reward_shapes`` makes a tracking term ``"absolute"`` (its capped error ratio, not squared:
    a slope that does not vanish on the path) or ``"sqrt"`` (the ratio's square root: a slope that
    grows without bound near the path).
    Why: the return of the lateral term is the episode's lateral mean square error, the
    quantity the benchmark ranks; the rate term is its steering total variation; and as the
    alive bonus exceeds the sum of the penalties, every step kept inside the corridor earns more
    than terminating, so no policy gains by leaving the path (a policy under unbounded quadratic
    penalties learns to leave when far off).

    ## Starting State
    On the reference's start point with the scenario's initial heading and the reference speed,
    the drive motor in its steady state for that speed, plus uniform noise of
    ``initial_noise`` (+-0.1 m lateral, +-0.02 rad heading, +-0.5 m/s speed by default).
    ``reset(options=...)`` accepts ``lateral_offset`` [m], ``heading_offset`` [rad] and
    ``speed`` [m/s] to set them exactly.

    ## Episode End
    Terminated when |lateral_error| exceeds ``max_lateral_error`` (4 m; 25 m for the heading step),
    on a loss of control (|heading_error| > ``max_heading_error``, pi/2 rad, or a body slip angle
    |atan(vy / vx)| > ``max_slip_angle``, 0.6 rad, above 1 m/s), on a stall if
    ``min_speed_ratio`` is set (speed below that fraction of the reference speed; off by default)
    or when the state is not finite, with the reason in ``info["termination"]`` (``"corridor"``,
    ``"loss_of_control"``, ``"stall"`` or ``"non_finite"``; ``""`` otherwise); the terminating step
    earns no alive bonus. Truncated after ``horizon`` seconds (20 s, 2000 steps at 100 Hz).

    ## Arguments
    ``scenario``, ``action_mode`` (voltage | setpoint | ideal), ``tyre_model`` (atan | linear |
    saturated), ``params`` (``"thesis"``, ``"thesis_perturbed"`` or a ``VehicleParams``; in the
    vector env also a list of them, one vehicle per sub-env),
    ``control_frequency`` [Hz], ``physics_frequency`` [Hz], ``horizon`` [s],
    ``max_lateral_error`` [m], ``max_heading_error`` [rad], ``max_slip_angle`` [rad],
    ``min_speed_ratio`` [-],
    ``randomize`` (None, True, or ``{field: (low, high)}`` sampled
    from ``self.np_random`` at each reset), ``obs_noise`` (std, or ``{field: std}``),
    ``initial_noise``, ``preview_times``, ``reward_weights``, ``reward_scales``, ``reward_shapes``,
    ``render_mode`` and the scenario's own options (e.g. ``amplitude``, ``radius``, ``speed``,
    ``points``). ``scenario`` may be a list of names: each reset then draws one
    (``scenario_weights``; options per name in ``scenario_options={name: {...}}``). See
    :func:`agv_env.config.default_config` for every key with its unit. Unknown keys or values
    raise ``ValueError`` naming the valid choices.

    Episode length has one source: ``horizon`` [s] (``max_episode_steps`` may shorten it). The ids
    register no step limit of their own, so ``gym.make(id, horizon=30)`` runs 30 s; a
    ``max_episode_steps`` given to ``gym.make`` adds Gymnasium's ``TimeLimit``, given to
    ``gym.make_vec`` or the SB3 adapter it is this keyword: either way the episode ends at the
    earlier of the two.

    ## Version History
    * v0: Initial version. Since 0.1.0 of the core v2: a reference per vehicle (``random_road``,
      scenario lists), no registered step limit (``horizon`` is the episode length), the current
      limit held inside the integration; bounded reward terms (each in [-weight, 0], the same
      scales on every path, the rate term the action's total variation). Since 0.2.0: loss of
      control terminates (``max_heading_error``, ``max_slip_angle``); a terminating step earns
      no alive bonus; an optional stall limit (``min_speed_ratio``, off by default).

    ## Example
    >>> import gymnasium as gym
    >>> import agv_env
    >>> env = gym.make("agv_env/SineHeading-v0", action_mode="ideal")
    >>> obs, info = env.reset(seed=0)
    >>> obs.shape, obs.dtype
    ((19,), dtype('float32'))
    >>> obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
    >>> sorted(info["rewards"])
    ['alive', 'effort', 'heading', 'lateral', 'rate', 'speed']
    >>> round(info["t"], 2)
    0.01
    """

    metadata = {"render_modes": list(RENDER_MODES), "render_fps": 100}  # noqa: RUF012

    def __init__(self, render_mode: str | None = None, **kwargs: Any) -> None:
        self._own_core(1, render_mode, RENDER_MODES, kwargs)
        self.action_space = spaces.Box(-1.0, 1.0, (2,), np.float32)
        self.observation_space = spaces.Box(self.core.obs_low, self.core.obs_high, dtype=np.float32)

    def reset(self, *, seed: int | None = None,
              options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        core = self.core
        core.reset_rows([0], [self.np_random], options)
        self._trail = []
        if self.render_mode is not None:
            self._record()
        if self.render_mode == "human":
            self.render()
        info = info_dict(core.out[0].tolist())  # reward terms are 0 at reset
        info["termination"] = ""
        return self._observation(), info

    def step(self, action: Any) -> tuple[np.ndarray, SupportsFloat, bool, bool, dict[str, Any]]:
        core = self.core
        core.step(action)
        values = core.out[0].tolist()
        info = info_dict(values)
        terminated, truncated = core.flags[0].tolist()
        info["termination"] = core.termination(0) if terminated else ""  # the code is 0 unless terminated
        if self.render_mode is not None:
            self._record()
            if self.render_mode == "human":
                self.render()
        return self._observation(), values[L.OUT_REWARD], terminated, truncated, info

    def _observation(self) -> np.ndarray:
        obs = self.core.obs[0].copy()
        if self._noise is not None:
            obs = np.clip(obs + self.np_random.normal(0.0, self._noise).astype(np.float32),
                          self.core.obs_low, self.core.obs_high)
        return obs


    def render(self) -> np.ndarray | None:
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode='rgb_array' or 'human' to make")
            return None
        return self._draw(self.render_mode)

    def close(self) -> None:
        self._close_renderer()


class TrackingVectorEnv(_CoreOwner, VectorEnv[np.ndarray, np.ndarray, np.ndarray]):
    """``num_envs`` vehicles stepped together by one compiled kernel (no loop over sub-envs).

    The same contract as :class:`TrackingEnv` per sub-env, batched: observations (N, 19)
    float32, rewards (N,) float64, flags (N,) bool, ``info`` a dict of (N,) arrays with a ``_key``
    mask each and ``info["rewards"]`` a dict of (N,) arrays. Autoreset is ``NEXT_STEP``: the
    step after a sub-env ends resets it (its action is ignored, reward 0). Sub-env i reset with
    seed s follows the single env reset with seed s + i bit for bit (with ``obs_noise``, the
    noise comes from the vector env's own generator). ``render`` draws sub-env 0.

    >>> import gymnasium as gym
    >>> import agv_env
    >>> envs = gym.make_vec("agv_env/Circle-v0", num_envs=8)
    >>> obs, info = envs.reset(seed=1)
    >>> obs.shape
    (8, 19)
    >>> obs, rewards, terminated, truncated, info = envs.step(envs.action_space.sample())
    >>> info["lateral_error"].shape
    (8,)
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 100,  # noqa: RUF012
                "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(self, num_envs: int = 1, render_mode: str | None = None, **kwargs: Any) -> None:
        self._own_core(num_envs, render_mode, ("rgb_array",), kwargs)
        self.num_envs = self.core.num_envs
        self.single_action_space = spaces.Box(-1.0, 1.0, (2,), np.float32)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.single_observation_space = spaces.Box(self.core.obs_low, self.core.obs_high, dtype=np.float32)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self._rngs: list[np.random.Generator] | None = None
        self._autoreset = np.zeros(self.num_envs, dtype=np.bool_)
        self._mask = np.ones(self.num_envs, dtype=np.bool_)

    def reset(self, *, seed: int | Sequence[int | None] | None = None,
              options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed if isinstance(seed, (int, np.integer)) else None)
        self._rngs = batch_rngs(seed, self.num_envs, self._rngs)
        self.core.detach_outputs()  # the arrays returned before stay as they were
        self.core.reset_rows(np.arange(self.num_envs), self._rngs, options)
        self._autoreset[:] = False
        self._trail = []
        if self.render_mode is not None:  # the start of sub-env 0's trail, as the single env records it
            self._record()
        return self._observations(), self._infos()

    def step(self, actions: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        if self._rngs is None:
            raise gym.error.ResetNeeded("call reset() before step()")
        core = self.core
        done = self._autoreset
        core.step(actions, done, fresh=True)  # new output arrays: returned below without a copy
        if done.any():
            rows = np.flatnonzero(done)
            core.reset_rows(rows, [self._rngs[i] for i in rows.tolist()])
        rewards = core.reward.copy()
        terminated = core.flags[:, 0].copy()
        truncated = core.flags[:, 1].copy()
        self._autoreset = terminated | truncated
        if self.render_mode is not None:
            if done[0]:
                self._trail = []
            self._record()
        infos = self._infos()
        if terminated.any():  # why, for the sub-envs that terminated (masked like any key)
            infos["termination"] = core.terminations()
            infos["_termination"] = terminated
        return self._observations(), rewards, terminated, truncated, infos

    def _observations(self) -> np.ndarray:
        # the core writes its next step into new arrays (step(fresh=True), detach_outputs): these
        # are never written again, so they go out without a copy
        obs = self.core.obs
        if self._noise is not None:
            obs = obs + self.np_random.normal(0.0, self._noise, size=obs.shape).astype(np.float32)
            np.clip(obs, self.core.obs_low, self.core.obs_high, out=obs)
        return obs

    def _infos(self) -> dict[str, Any]:
        snap = self.core.out  # never written again (see _observations); the fields are views into it
        infos: dict[str, Any] = {}
        for k, name in enumerate(L.INFO_FIELDS):
            infos[name] = snap[:, k]
            infos["_" + name] = self._mask
        infos["rewards"] = {name: snap[:, L.N_INFO + k] for k, name in enumerate(L.REWARD_TERMS)}
        infos["_rewards"] = self._mask
        return infos

    def render(self) -> np.ndarray | None:  # type: ignore[override]
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode='rgb_array'")
            return None
        return self._draw("rgb_array")

    def close_extras(self, **kwargs: Any) -> None:
        self._close_renderer()
