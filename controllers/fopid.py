"""Fractional-order PID (thesis sec. 3.7.3, eqs. 3.90-3.91) and the integer-order PID."""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np
from scipy import signal

from controllers import _kernels as K
from controllers.base import ScriptedController
from controllers.fractional import discrete_operator, grunwald_weights

_IDENTITY = np.array([1.0, 0.0, 0.0, 1.0, 0.0, 0.0])
DERIVATIVES = ("oustaloup", "grunwald")


class FOPID(ScriptedController):
    r"""u = Kp e + Ki D^-lam e + Kd D^mu e on both channels (heading error -> steering angle
    [rad], speed error -> acceleration [m/s^2], times the model mass for the force demand), with
    one gain set shared by the channels as in the thesis (Table 4.2).

    D^-lam is realized as a true integrator followed by s^(1-lam), so no steady-state error is
    left; s^(1-lam) and s^mu are refined Oustaloup filters on ``band`` of order ``order``,
    discretized by Tustin's rule (or, with ``derivative="grunwald"``, D^mu is the
    Grünwald-Letnikov sum over the last ``memory`` samples). With lam = mu = 1 this is exactly
    :class:`PID`. The default band stops at 100 rad/s, below the 314 rad/s Nyquist limit of
    100 Hz control (FOMCON's default is 1e-3 .. 1e3 rad/s).

    :param gains: Kp, Ki, Kd, lam, mu (dict, sequence, or one row per env); lam, mu in [0, 1]
    :param band: approximation band (wb, wh) [rad/s]
    :param order: Oustaloup order N
    :param refined: refined (default) or plain Oustaloup filter
    :param derivative: ``"oustaloup"`` or ``"grunwald"``
    :param memory: Grünwald-Letnikov memory [samples]
    """

    GAIN_NAMES: ClassVar[tuple[str, ...]] = ("Kp", "Ki", "Kd", "lam", "mu")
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
        orders = gains[:, 3:5]
        if np.any(orders < 0) or np.any(orders > 1):
            raise ValueError(f"FOPID orders lam and mu must be in [0, 1], got {orders.tolist()}")

    def _design(self) -> None:
        """Discretize s^(1-lam) and s^mu for every gain row (padded to a common section count)."""
        ints = [discrete_operator(1.0 - lam, self.dt, self.band, self.order, self.refined) for lam in self.gains[:, 3]]
        ders = [discrete_operator(mu, self.dt, self.band, self.order, self.refined) for mu in self.gains[:, 4]]
        self._sos_int = _stack(ints)
        self._sos_der = _stack(ders)
        self._zi_der = np.stack([signal.sosfilt_zi(s) for s in self._sos_der])
        self._gl = np.stack([grunwald_weights(mu, self.memory) for mu in self.gains[:, 4]])

    def _allocate(self, n: int) -> None:
        self._integ = np.zeros((n, 2))
        self._st_int = np.zeros((n, 2, self._sos_int.shape[1], 2))
        self._st_der = np.zeros((n, 2, self._sos_der.shape[1], 2))
        self._hist = np.zeros((n, 2, self.memory))
        self._hpos = np.zeros(n, dtype=np.int64)

    def _step(self, obs: np.ndarray, reset: np.ndarray, act: np.ndarray, dem: np.ndarray) -> None:
        K.fopid_step(obs, self.gains, self._sos_int, self._sos_der, self._zi_der, self._gl, self._model, self._mode,
                     self.dt, self.lateral_gain, self.derivative == "grunwald", self._integ, self._st_int,
                     self._st_der, self._hist, self._hpos, reset, act, dem)


def _stack(sections: list[np.ndarray]) -> np.ndarray:
    n = max(s.shape[0] for s in sections)
    out = np.tile(_IDENTITY, (len(sections), n, 1))
    for k, s in enumerate(sections):
        out[k, : s.shape[0]] = s
    return out


class PID(ScriptedController):
    """Integer-order PID on both channels, gains Kp, Ki, Kd shared as in :class:`FOPID`:
    u = Kp e + Ki int e + Kd (e_k - e_k-1)/dt, with the same channels and anti-windup."""

    GAIN_NAMES: ClassVar[tuple[str, ...]] = ("Kp", "Ki", "Kd")
    PRESET_FILE: ClassVar[str] = "pid.json"

    def _allocate(self, n: int) -> None:
        self._mem = np.zeros((n, 4))

    def _step(self, obs: np.ndarray, reset: np.ndarray, act: np.ndarray, dem: np.ndarray) -> None:
        K.pid_step(obs, self.gains, self._model, self._mode, self.dt, self.lateral_gain, self._mem, reset, act, dem)
