"""The path-tracking baselines that vehicle control judges against: pure pursuit, Stanley and
LQR on the lateral error model (docs/controllers.md#baselines). Their steering laws read the path
ahead from the observation's curvature preview; their drive channel is one shared speed PI
(acceleration a = a_ref + Kp e_v + Ki int e_v, times the model mass), and every action mode goes
through agv_env's actuator inverse, as for the thesis's laws."""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np
from scipy.linalg import expm, solve_discrete_are

from agv_env.config import default_config
from agv_env.dynamics import error_model
from agv_env.params import VehicleParams
from controllers import _kernels as K
from controllers.base import ScriptedController

__all__ = ["LQR", "SPEED_GRID", "PathTracker", "PurePursuit", "Stanley", "discrete_error_model", "lqr_gain",
           "lqr_schedule"]

#: the speeds LQR's gains are computed at [m/s] (interpolated linearly between, held beyond)
SPEED_GRID = np.arange(1.0, 51.0, 1.0)


class PathTracker(ScriptedController):
    """Base of the three: the preview times of the env, the speed integral, one kernel.

    :param preview_times: the env's ``preview_times`` [s] (what the observation's
        curvature_preview_0..4 look ahead); :meth:`for_env` takes them from the env
    """

    KIND: ClassVar[int] = -1
    NONNEGATIVE: ClassVar[tuple[str, ...]] = ()
    POSITIVE: ClassVar[tuple[str, ...]] = ()

    def __init__(self, gains: Any, *, preview_times: Any = None, **kwargs: Any) -> None:
        times = default_config()["preview_times"] if preview_times is None else preview_times
        self.preview_times = np.array([float(t) for t in times])
        if self.preview_times.shape != (5,) or np.any(np.diff(self.preview_times) <= 0) or self.preview_times[0] < 0:
            raise ValueError(f"preview_times must be 5 increasing times >= 0 s, got {preview_times!r}")
        super().__init__(gains, **kwargs)
        self._grid = SPEED_GRID
        self._k = np.zeros((self.gains.shape[0], 4, len(SPEED_GRID)))
        self._ff = np.zeros((self.gains.shape[0], len(SPEED_GRID)))

    @classmethod
    def for_env(cls, env: Any, gains: Any = None, preset: str | None = None, **kwargs: Any) -> ScriptedController:
        cfg = env.unwrapped.config if hasattr(env, "unwrapped") else env.config
        kwargs.setdefault("preview_times", cfg["preview_times"])
        return super().for_env(env, gains, preset, **kwargs)

    def _check_gains(self, gains: np.ndarray) -> None:
        for name in (*self.NONNEGATIVE, *K.SPEED_GAINS):
            col = gains[:, self.GAIN_NAMES.index(name)]
            if np.any(col < 0):
                raise ValueError(f"{type(self).__name__} gain {name} must be >= 0, got {col.tolist()}")
        for name in self.POSITIVE:
            col = gains[:, self.GAIN_NAMES.index(name)]
            if np.any(col <= 0):
                raise ValueError(f"{type(self).__name__} gain {name} must be > 0, got {col.tolist()}")

    def _allocate(self, n: int) -> None:
        self._integ = np.zeros(n)

    def _step(self, obs: np.ndarray, reset: np.ndarray, act: np.ndarray, dem: np.ndarray) -> None:
        K.tracking_step(self.KIND, obs, self.gains, self._model, self._mode, self.dt, self.preview_times, self._grid,
                        self._k, self._ff, self._integ, reset, act, dem)


class PurePursuit(PathTracker):
    """Pure pursuit (Coulter 1992): steer the rear axle onto the arc through the path point at
    the look-ahead distance l_d = k_ld v + l_min from it; delta = atan(2 L sin(alpha) / l_d),
    alpha that point's angle to the vehicle's axis. The path ahead is rebuilt from the lateral and
    heading errors and the curvature preview (held beyond its last time).

    :param gains: k_ld [s], l_min [m], Kp_speed [1/s], Ki_speed [1/s^2]
    """

    KIND: ClassVar[int] = 0
    GAIN_NAMES: ClassVar[tuple[str, ...]] = K.PURE_PURSUIT_GAINS
    PRESET_FILE: ClassVar[str] = "pure_pursuit.json"
    NONNEGATIVE: ClassVar[tuple[str, ...]] = ("k_ld",)
    POSITIVE: ClassVar[tuple[str, ...]] = ("l_min",)


class Stanley(PathTracker):
    """Stanley (Hoffmann, Tomlin, Montemerlo and Thrun 2007): delta = e_psi +
    atan(k e_fa / (k_soft + v)) + k_yaw (psi_d' - r): the heading error, the front axle's
    cross-track error e_fa = e_lat + lf sin(e_psi) through the softened arctangent, and the
    paper's yaw-rate damping.

    :param gains: k [1/s], k_soft [m/s], k_yaw [s], Kp_speed [1/s], Ki_speed [1/s^2]
    """

    KIND: ClassVar[int] = 1
    GAIN_NAMES: ClassVar[tuple[str, ...]] = K.STANLEY_GAINS
    PRESET_FILE: ClassVar[str] = "stanley.json"
    NONNEGATIVE: ClassVar[tuple[str, ...]] = ("k", "k_yaw")
    POSITIVE: ClassVar[tuple[str, ...]] = ("k_soft",)


def discrete_error_model(params: VehicleParams, v: float, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The lateral error model (Rajamani eq. 2.45, :func:`agv_env.error_model`) at speed ``v``,
    discretized by zero-order hold over ``dt``: Ad (4, 4), Bd (4,) for delta, Ed (4,) for psi'_des."""
    a, b1, b2 = error_model(params, float(v))
    big = np.zeros((6, 6))
    big[:4, :4], big[:4, 4], big[:4, 5] = a, b1, b2
    zoh = expm(big * dt)
    return zoh[:4, :4], zoh[:4, 4], zoh[:4, 5]


def lqr_gain(ad: np.ndarray, bd: np.ndarray, ed: np.ndarray, q: np.ndarray, r: float,
             v: float) -> tuple[np.ndarray, float, np.ndarray]:
    """Discrete LQR of one discretized error model: the gain K of delta = -K x from the discrete
    Riccati equation with Q = diag(q), R = r; the steady-state feedforward per unit curvature that
    zeroes e1 on a constant-curvature road for that closed loop (Rajamani sec. 3.2's feedforward,
    computed for the discrete loop); and the Riccati solution P.

    :return: K (4,), feedforward [rad m], P (4, 4)
    """
    b = bd[:, None]
    p = solve_discrete_are(ad, b, np.diag(q), np.array([[r]]))
    k = np.linalg.solve(np.array([[r]]) + b.T @ p @ b, b.T @ p @ ad)[0]
    c = np.array([1.0, 0.0, 0.0, 0.0])
    m = np.linalg.inv(np.eye(4) - (ad - b @ k[None, :]))
    return k, float(-(c @ m @ ed) * v / (c @ m @ bd)), p


def lqr_schedule(params: VehicleParams, dt: float, q: np.ndarray, r: float,
                 grid: np.ndarray = SPEED_GRID) -> tuple[np.ndarray, np.ndarray]:
    """:func:`lqr_gain` of the :func:`discrete_error_model` at each speed of ``grid``.

    :return: gains (4, nodes) for delta = -K x, and feedforward (nodes,) [rad m]
    """
    gains = np.zeros((4, len(grid)))
    ff = np.zeros(len(grid))
    for j, v in enumerate(grid):
        ad, bd, ed = discrete_error_model(params, float(v), dt)
        gains[:, j], ff[j], _ = lqr_gain(ad, bd, ed, q, r, float(v))
    return gains, ff


class LQR(PathTracker):
    """Discrete LQR on the lateral error model x = (e1, e1', e2, e2') of the controller's
    vehicle, gains scheduled over speed (computed on :data:`SPEED_GRID`, interpolated linearly),
    delta = -K(v) x + ff(v) kappa with the curvature of the preview's first field; e1 = -e_lat,
    e2 = -e_psi (Rajamani's vehicle-minus-road signs).

    :param gains: q_e1 [1/m^2], q_e1_rate [s^2/m^2], q_e2 [1/rad^2], q_e2_rate [s^2/rad^2],
        r_delta [1/rad^2] (the weights of x'Qx + r delta^2), Kp_speed [1/s], Ki_speed [1/s^2]
    """

    KIND: ClassVar[int] = 2
    GAIN_NAMES: ClassVar[tuple[str, ...]] = K.LQR_GAINS
    PRESET_FILE: ClassVar[str] = "lqr.json"
    NONNEGATIVE: ClassVar[tuple[str, ...]] = ("q_e1", "q_e1_rate", "q_e2", "q_e2_rate")
    POSITIVE: ClassVar[tuple[str, ...]] = ("r_delta",)

    def __init__(self, gains: Any, **kwargs: Any) -> None:
        super().__init__(gains, **kwargs)
        for row in range(self.gains.shape[0]):
            self._k[row], self._ff[row] = lqr_schedule(self.params, self.dt, self.gains[row, :4], self.gains[row, 4])
