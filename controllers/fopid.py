"""Fractional-order PID (thesis sec. 3.7.3, eqs. 3.90-3.91) and the integer-order PID."""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np

from controllers import _kernels as K
from controllers.base import ScriptedController
from controllers.fractional import discrete_operators, grunwald_weights, sos_steady_state

DERIVATIVES = ("oustaloup", "grunwald")


def per_channel(names: tuple[str, ...]) -> tuple[str, ...]:
    """Gain names for a set per channel: the heading channel's, then the speed channel's."""
    return tuple(f"{n}_{c}" for c in ("heading", "speed") for n in names)


class FOPID(ScriptedController):
    r"""u = Kp e + Ki D^-lam e + Kd D^mu e on both channels (heading error -> steering angle
    [rad], speed error -> acceleration [m/s^2], times the model mass for the force demand). The
    thesis (Table 4.2) shares one gain set between the channels; pass five values for that, or ten
    for a set per channel (heading first), which is what the shipped tuned presets use: one set
    cannot suit a rad -> rad and an m/s -> m/s^2 loop at once.

    D^-lam is realized as a true integrator followed by s^(1-lam), so no steady-state error is
    left; s^(1-lam) and s^mu are refined Oustaloup filters on ``band`` of order ``order``,
    discretized by Tustin's rule (or, with ``derivative="grunwald"``, D^mu is the
    Grünwald-Letnikov sum over the last ``memory`` samples). With lam = mu = 1 this is exactly
    :class:`PID`. The default band stops at 100 rad/s, below the 314 rad/s Nyquist limit of
    100 Hz control (FOMCON's default is 1e-3 .. 1e3 rad/s).

    :param gains: per channel Kp, Ki, Kd, lam, mu (dict, sequence, or one row per env), or one
        shared set of five; lam, mu in [0, 1]
    :param band: approximation band (wb, wh) [rad/s]
    :param order: Oustaloup order N
    :param refined: refined (default) or plain Oustaloup filter
    :param derivative: ``"oustaloup"`` or ``"grunwald"``
    :param memory: Grünwald-Letnikov memory [samples]
    """

    SHARED_NAMES: ClassVar[tuple[str, ...]] = ("Kp", "Ki", "Kd", "lam", "mu")
    GAIN_NAMES: ClassVar[tuple[str, ...]] = per_channel(SHARED_NAMES)
    PRESET_FILE: ClassVar[str] = "fopid.json"

    def __init__(self, gains: Any, *, band: tuple[float, float] = (1e-3, 1e2), order: int = 5, refined: bool = True,
                 derivative: str = "oustaloup", memory: int = 100, **kwargs: Any) -> None:
        if derivative not in DERIVATIVES:
            raise ValueError(f"unknown derivative {derivative!r}; valid choices: {', '.join(DERIVATIVES)}")
        self.band, self.order, self.refined = (float(band[0]), float(band[1])), int(order), bool(refined)
        self.derivative, self.memory = derivative, int(memory)
        super().__init__(gains, **kwargs)
        self._design()

    def _check_gains(self, gains: np.ndarray) -> None:
        orders = gains[:, [3, 4, 8, 9]]
        if np.any(orders < 0) or np.any(orders > 1):
            raise ValueError(f"FOPID orders lam and mu must be in [0, 1], got {orders.tolist()}")

    def _design(self) -> None:
        """Discretize s^(1-lam) and s^mu for every gain row (padded to a common section count)."""
        lams, mus = self.gains[:, [3, 8]], self.gains[:, [4, 9]]
        self._sos_int = discrete_operators(1.0 - lams, self.dt, self.band, self.order, self.refined)
        self._sos_der = discrete_operators(mus, self.dt, self.band, self.order, self.refined)
        self._zi_der = sos_steady_state(self._sos_der)
        self._gl = np.array([[grunwald_weights(mu, self.memory) for mu in row] for row in mus])

    def _allocate(self, n: int) -> None:
        self._integ = np.zeros((n, 2))
        self._st_int = np.zeros((n, 2, self._sos_int.shape[2], 2))
        self._st_der = np.zeros((n, 2, self._sos_der.shape[2], 2))
        self._hist = np.zeros((n, 2, self.memory))
        self._hpos = np.zeros(n, dtype=np.int64)

    def _step(self, obs: np.ndarray, reset: np.ndarray, act: np.ndarray, dem: np.ndarray) -> None:
        K.fopid_step(obs, self.gains, self._sos_int, self._sos_der, self._zi_der, self._gl, self._model, self._mode,
                     self.dt, self.lateral_gain, self.derivative == "grunwald", self._integ, self._st_int,
                     self._st_der, self._hist, self._hpos, reset, act, dem)


class PID(ScriptedController):
    """Integer-order PID on both channels, u = Kp e + Ki int e + Kd (e_k - e_k-1)/dt, with the
    channels and anti-windup of :class:`FOPID`; gains per channel (six) or one shared set (three)."""

    SHARED_NAMES: ClassVar[tuple[str, ...]] = ("Kp", "Ki", "Kd")
    GAIN_NAMES: ClassVar[tuple[str, ...]] = per_channel(SHARED_NAMES)
    PRESET_FILE: ClassVar[str] = "pid.json"

    def _allocate(self, n: int) -> None:
        self._mem = np.zeros((n, 4))

    def _step(self, obs: np.ndarray, reset: np.ndarray, act: np.ndarray, dem: np.ndarray) -> None:
        K.pid_step(obs, self.gains, self._model, self._mode, self.dt, self.lateral_gain, self._mem, reset, act, dem)
