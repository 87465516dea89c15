"""Fractional-order PID (thesis sec. 3.7.3, eqs. 3.90-3.91) and the integer-order PID."""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np

from controllers import _kernels as K
from controllers.base import ScriptedController
from controllers.fractional import discrete_operators, grunwald_weights

DERIVATIVES = ("oustaloup", "grunwald")


def per_channel(names: tuple[str, ...]) -> tuple[str, ...]:
    """Gain names for a set per channel: the heading channel's, then the speed channel's."""
    return tuple(f"{n}_{c}" for c in ("heading", "speed") for n in names)


#: approximation band of the fractional filters [rad/s]: two decades beyond the accuracy band
#: on either side, where the plain Oustaloup filter's edge errors stay
DEFAULT_BAND = (1e-5, 1e3)
#: where the default discrete operators at 100 Hz stay within 1 dB / 5 deg of (jw)^alpha [rad/s]
#: (measured: 0.05 dB, 2.9 deg, the backward difference's half-sample lag at 10 rad/s)
ACCURACY_BAND = (1e-3, 10.0)


class FOPID(ScriptedController):
    r"""u = Kp e + Ki D^-lam e + Kd D^mu e on both channels (heading error -> steering angle
    [rad], speed error -> acceleration [m/s^2], times the model mass for the force demand). The
    thesis (Table 4.2) shares one gain set between the channels; pass five values for that, or ten
    for a set per channel (heading first), which is what the shipped tuned presets use: one set
    cannot suit a rad -> rad and an m/s -> m/s^2 loop at once.

    Both fractional operators keep their integer part exact and approximate only the remainder:
    D^-lam = (1/s) s^(1-lam), a true integrator followed by s^(1-lam), and D^mu = s s^(mu-1), the
    backward difference followed by s^(mu-1). The remainders are Oustaloup filters (FOMCON's
    formula, order ``order`` on ``band``) discretized by Tustin's rule; their DC gain is finite and
    non-zero, so the integrator still rejects constant disturbances (a refined Oustaloup filter's
    zero at s = 0 would cancel it), and s^0 is the identity, so D^mu is continuous in mu up to 1
    and lam = mu = 1 is exactly :class:`PID`. With the default band and order the discrete
    operators at 100 Hz stay within 1 dB / 5 deg of (jw)^alpha on :data:`ACCURACY_BAND`.
    ``derivative="grunwald"`` uses the Grünwald-Letnikov sum over the last ``memory`` samples for
    D^mu instead.

    :param gains: per channel Kp, Ki, Kd, lam, mu (dict, sequence, or one row per env), or one
        shared set of five; lam, mu in [0, 1]
    :param band: approximation band (wb, wh) of the Oustaloup filters [rad/s]
    :param order: Oustaloup order N (2N + 1 pole-zero pairs)
    :param derivative: ``"oustaloup"`` or ``"grunwald"``
    :param memory: Grünwald-Letnikov memory [samples]
    """

    SHARED_NAMES: ClassVar[tuple[str, ...]] = K.FOPID_GAINS
    GAIN_NAMES: ClassVar[tuple[str, ...]] = per_channel(SHARED_NAMES)
    _LAM: ClassVar[list[int]] = [GAIN_NAMES.index("lam_heading"), GAIN_NAMES.index("lam_speed")]
    _MU: ClassVar[list[int]] = [GAIN_NAMES.index("mu_heading"), GAIN_NAMES.index("mu_speed")]
    PRESET_FILE: ClassVar[str] = "fopid.json"

    def __init__(self, gains: Any, *, band: tuple[float, float] = DEFAULT_BAND, order: int = 5,
                 derivative: str = "oustaloup", memory: int = 100, **kwargs: Any) -> None:
        if derivative not in DERIVATIVES:
            raise ValueError(f"unknown derivative {derivative!r}; valid choices: {', '.join(DERIVATIVES)}")
        self.band, self.order = (float(band[0]), float(band[1])), int(order)
        self.derivative, self.memory = derivative, int(memory)
        super().__init__(gains, **kwargs)
        self._design()

    def _check_gains(self, gains: np.ndarray) -> None:
        orders = gains[:, [*self._LAM, *self._MU]]
        if np.any(orders < 0) or np.any(orders > 1):
            raise ValueError(f"FOPID orders lam and mu must be in [0, 1], got {orders.tolist()}")

    def _design(self) -> None:
        """Discretize s^(1-lam) and s^(mu-1) for every gain row (padded to a common section count)."""
        lams, mus = self.gains[:, self._LAM], self.gains[:, self._MU]
        self._sos_int = discrete_operators(1.0 - lams, self.dt, self.band, self.order, refined=False)
        self._sos_der = discrete_operators(mus - 1.0, self.dt, self.band, self.order, refined=False)
        self._gl = np.array([[grunwald_weights(mu, self.memory) for mu in row] for row in mus])

    def frequency_response(self, w: np.ndarray, row: int = 0) -> dict[str, np.ndarray]:
        """Frequency responses of the discrete operators of gain row ``row`` at ``w`` [rad/s]:
        ``integral`` D^-lam (integrator included), ``integral_fraction`` s^(1-lam) and
        ``derivative`` D^mu (Oustaloup form), each (2, len(w)) complex, heading channel first."""
        w = np.asarray(w, dtype=float)
        z = np.exp(1j * w * self.dt)
        out: dict[str, np.ndarray] = {}
        frac_i = np.array([_sos_response(self._sos_int[row, c], z) for c in range(2)])
        frac_d = np.array([_sos_response(self._sos_der[row, c], z) for c in range(2)])
        out["integral_fraction"] = frac_i
        out["integral"] = frac_i * self.dt / (z - 1.0)  # the left Riemann sum: dt z^-1 / (1 - z^-1)
        out["derivative"] = frac_d * (1.0 - 1.0 / z) / self.dt
        return out

    def _allocate(self, n: int) -> None:
        self._integ = np.zeros((n, 2))
        self._prev = np.zeros((n, 2))
        self._st_int = np.zeros((n, 2, self._sos_int.shape[2], 2))
        self._st_der = np.zeros((n, 2, self._sos_der.shape[2], 2))
        self._hist = np.zeros((n, 2, self.memory))
        self._hpos = np.zeros(n, dtype=np.int64)

    def _step(self, obs: np.ndarray, reset: np.ndarray, act: np.ndarray, dem: np.ndarray) -> None:
        K.fopid_step(obs, self.gains, self._sos_int, self._sos_der, self._gl, self._model, self._mode,
                     self.dt, self.lateral_gain, self.derivative == "grunwald", self._integ, self._prev,
                     self._st_int, self._st_der, self._hist, self._hpos, reset, act, dem)


def _sos_response(sos: np.ndarray, z: np.ndarray) -> np.ndarray:
    zi = 1.0 / z
    h = np.ones_like(z)
    for b0, b1, b2, _, a1, a2 in sos:
        h = h * (b0 + b1 * zi + b2 * zi * zi) / (1.0 + a1 * zi + a2 * zi * zi)
    return h


class PID(ScriptedController):
    """Integer-order PID on both channels, u = Kp e + Ki int e + Kd (e_k - e_k-1)/dt, with the
    channels and anti-windup of :class:`FOPID`; gains per channel (six) or one shared set (three)."""

    SHARED_NAMES: ClassVar[tuple[str, ...]] = K.PID_GAINS
    GAIN_NAMES: ClassVar[tuple[str, ...]] = per_channel(SHARED_NAMES)
    PRESET_FILE: ClassVar[str] = "pid.json"

    def _allocate(self, n: int) -> None:
        self._mem = np.zeros((n, 4))

    def _step(self, obs: np.ndarray, reset: np.ndarray, act: np.ndarray, dem: np.ndarray) -> None:
        K.pid_step(obs, self.gains, self._model, self._mode, self.dt, self.lateral_gain, self._mem, reset, act, dem)
