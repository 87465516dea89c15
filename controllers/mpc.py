"""Model predictive control of the lateral error model, solved every step by OSQP
(docs/controllers.md#mpc).

The QP is condensed (the states eliminated, the steering blocks the only variables), so it is
small (20 variables over the default 1 s). At a constant reference speed its Hessian depends
only on the speed and the weights: it is built once per speed (quantized to 0.1 m/s) and weight
row, and each step updates only the linear term and the bounds, warm-started from the last
solution; while the reference speed changes along the horizon the time-varying QP is condensed
each step (compiled) and its Hessian updated in place. A step whose
QP OSQP does not solve falls back to the LQR law of the same model and weights, and is counted
in :attr:`MPC.failures`.
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np
from scipy import sparse

from agv_env import OBS_INDEX
from agv_env import layout as L
from controllers import _kernels as K
from controllers.tracking import PathTracker, discrete_error_model, lqr_gain

__all__ = ["MPC", "condensed_qp"]

SPEED_STEP = 0.1  # quantization of the speed the QP is built at [m/s]
SOLVED = (1, 2)  # OSQP_SOLVED, OSQP_SOLVED_INACCURATE
SOLVER_SETTINGS = {"verbose": False, "warm_starting": True, "polishing": False, "eps_abs": 1e-6, "eps_rel": 1e-6,
                   "max_iter": 2000}


def upper_csc(h: np.ndarray) -> sparse.csc_matrix:
    """The upper triangle of a dense symmetric matrix as CSC with every entry kept (the pattern
    OSQP is set up with stays the same whatever the values, so a new Hessian is an update)."""
    n = h.shape[0]
    indptr = np.concatenate([[0], np.cumsum(np.arange(1, n + 1))])
    indices = np.concatenate([np.arange(j + 1) for j in range(n)])
    data = np.concatenate([h[: j + 1, j] for j in range(n)])
    return sparse.csc_matrix((data, indices, indptr), shape=(n, n))


def condensed_qp(ad: np.ndarray, bd: np.ndarray, ed: np.ndarray, q: np.ndarray, r: float, r_rate: float,
                 steps: int, block: int) -> dict[str, np.ndarray]:
    """The condensed QP of the horizon: x_{k+1} = Ad x_k + Bd u_k + Ed w_k for ``steps`` steps,
    u held over blocks of ``block`` steps (U the block values), cost sum_{k=1}^{N-1} x'Qx +
    x_N' P x_N + r sum u_k^2 + r_rate sum (U_j - U_{j-1})^2 with U_{-1} the measured angle and P
    the discrete Riccati solution (the infinite-horizon tail).

    :return: ``H`` (M, M) and the linear term's parts, q = Fx x0 + Fw w + Fd delta_meas, for
        0.5 U'HU + q'U; ``P`` the terminal weight
    """
    n_blocks = -(-steps // block)
    s = np.zeros((steps, n_blocks))
    s[np.arange(steps), np.arange(steps) // block] = 1.0
    p = lqr_gain(ad, bd, ed, q, r, 1.0)[2]
    phi = np.zeros((steps, 4, 4))
    g = np.zeros((steps, 4, n_blocks))
    e = np.zeros((steps, 4, steps))
    x_phi, x_g, x_e = np.eye(4), np.zeros((4, n_blocks)), np.zeros((4, steps))
    for k in range(steps):  # x_{k+1} = Phi x0 + G U + E w
        x_phi = ad @ x_phi
        x_g = ad @ x_g + np.outer(bd, s[k])
        x_e = ad @ x_e
        x_e[:, k] += ed
        phi[k], g[k], e[k] = x_phi, x_g, x_e
    weights = np.repeat(np.diag(q)[None], steps, axis=0)
    weights[-1] = p
    gq = np.einsum("kim,kij->kmj", g, weights)  # G_k' W_k
    h = 2.0 * np.einsum("kmj,kjn->mn", gq, g) + 2.0 * r * (s.T @ s)
    d = np.eye(n_blocks) - np.eye(n_blocks, k=-1)
    h += 2.0 * r_rate * (d.T @ d)
    fx = 2.0 * np.einsum("kmj,kjn->mn", gq, phi)
    fw = 2.0 * np.einsum("kmj,kjn->mn", gq, e)
    fd = -2.0 * r_rate * d.T[:, 0]
    return {"H": 0.5 * (h + h.T), "Fx": fx, "Fw": fw, "Fd": fd, "P": p, "S": s}


class MPC(PathTracker):
    """Linear MPC of the lateral error model x = (e1, e1', e2, e2') (the model of
    :class:`~controllers.tracking.LQR`, discretized at the control rate), over ``horizon``
    seconds with the steering held over blocks of ``block`` control periods. The road's yaw
    rate along the horizon comes from the curvature preview at the reference speed, and the model
    is time-varying along it: at each step the reference speed then (v_ref + a_ref t, at 0.1 m/s
    resolution; a constant speed gives the cached time-invariant QP). Constraints: the road-wheel angle
    inside its stops; its change over the first control period from the last command (at an
    episode's start, the measured angle), and between blocks, within ``rate_limit`` [rad/s] (by
    default 0.8 x the steering motor's no-load road-wheel rate). The drive demand is the shared
    speed PI's, bounded by the drive's force limit.

    :param gains: q_e1, q_e1_rate, q_e2, q_e2_rate, r_delta (the LQR weights, per control
        period), r_rate (on the squared change between blocks) [1/rad^2], Kp_speed, Ki_speed
    :param horizon: prediction horizon [s] (>= 1 s of the issue; the preview covers 1 s and is
        held beyond)
    :param block: control periods per steering block
    :param rate_limit: steering rate limit [rad/s]
    """

    KIND: ClassVar[int] = 3
    GAIN_NAMES: ClassVar[tuple[str, ...]] = K.MPC_GAINS
    PRESET_FILE: ClassVar[str] = "mpc.json"
    NONNEGATIVE: ClassVar[tuple[str, ...]] = ("q_e1", "q_e1_rate", "q_e2", "q_e2_rate", "r_rate")
    POSITIVE: ClassVar[tuple[str, ...]] = ("r_delta",)

    def __init__(self, gains: Any, *, horizon: float = 1.0, block: int = 5, rate_limit: float | None = None,
                 **kwargs: Any) -> None:
        super().__init__(gains, **kwargs)
        if not (np.isfinite(horizon) and horizon >= self.dt):
            raise ValueError(f"horizon must be a finite number >= one control period, got {horizon!r}")
        if isinstance(block, bool) or not isinstance(block, (int, np.integer)) or block < 1:
            raise ValueError(f"block must be an integer >= 1, got {block!r}")
        steer = self.params.steering
        default_rate = 0.8 * steer.no_load_speed / steer.gear_ratio
        self.rate_limit = default_rate if rate_limit is None else float(rate_limit)
        if not (np.isfinite(self.rate_limit) and self.rate_limit > 0):
            raise ValueError(f"rate_limit must be a finite number > 0 rad/s, got {rate_limit!r}")
        self.horizon, self.block = float(horizon), int(block)
        self.steps = max(1, round(self.horizon / self.dt))
        self.n_blocks = -(-self.steps // self.block)
        self._t = self.dt * np.arange(self.steps)  # the disturbance times of the horizon [s]
        # the constraints: U inside the stops, then the first move and the block-to-block changes
        # within the rate; only the first move's bounds (around the last command) change per step
        d = np.eye(self.n_blocks) - np.eye(self.n_blocks, k=-1)
        self._a = sparse.csc_matrix(np.vstack([np.eye(self.n_blocks), d]))
        dmax = float(self._model[L.P_DMAX])
        rate_block = self.rate_limit * self.dt * self.block
        self._upper = np.concatenate([np.full(self.n_blocks, dmax), [0.0], np.full(self.n_blocks - 1, rate_block)])
        self._qp: dict[tuple[int, float], dict[str, Any]] = {}
        self._models: dict[float, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}  # per quantized speed
        self.failures = np.zeros(0, dtype=np.int64)  #: per env, QPs not solved (the LQR law acted)

    def _allocate(self, n: int) -> None:
        super()._allocate(n)
        self._last = np.zeros(n)  # the steering each env was last commanded [rad]
        self._solvers: list[Any] = [None] * n
        self._keys: list[Any] = [None] * n
        self.failures = np.zeros(n, dtype=np.int64)

    def _model_at(self, v: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        if v not in self._models:
            self._models[v] = discrete_error_model(self.params, v, self.dt)
        return self._models[v]

    def _problem(self, row: int, v: float) -> dict[str, Any]:
        key = (row, v)
        if key not in self._qp:
            ad, bd, ed = self._model_at(v)
            g = self.gains[row]
            qp: dict[str, Any] = dict(condensed_qp(ad, bd, ed, g[:4], float(g[4]), float(g[5]), self.steps,
                                                   self.block))
            qp["K"], qp["ff"], _ = lqr_gain(ad, bd, ed, g[:4], float(g[4]), v)  # the fallback: LQR
            qp["Hcsc"] = upper_csc(qp["H"])
            qp["key"] = key
            self._qp[key] = qp
        return self._qp[key]

    def _step(self, obs: np.ndarray, reset: np.ndarray, act: np.ndarray, dem: np.ndarray) -> None:
        import osqp

        i_prev = OBS_INDEX["curvature_preview_0"]
        dmax = float(self._model[L.P_DMAX])
        rate_first = self.rate_limit * self.dt
        first = self.n_blocks  # the row of the first move in the constraints
        n = obs.shape[0]
        delta = np.zeros(n)
        kappa = np.array([np.interp(self._t, self.preview_times, o[i_prev:i_prev + 5]) for o in obs])
        for i in range(n):
            o = obs[i]
            row = i if self.gains.shape[0] > 1 else 0
            speeds = np.clip(np.round((o[K.O_REFV] + o[K.O_AREF] * self._t) / SPEED_STEP) * SPEED_STEP, 1.0, 50.0)
            qp = self._problem(row, float(speeds[-1]))  # the terminal weight and the fallback: the last speed
            x0 = np.array([-o[K.O_LAT], -o[K.O_LATR], -o[K.O_HE], -o[K.O_HER]])
            w = np.maximum(o[K.O_REFV] + o[K.O_AREF] * self._t, 0.0) * kappa[i]
            if reset[i]:  # the plan's rate starts from the angle the wheels are at
                self._last[i] = float(o[K.O_DELTA])
            d_meas = self._last[i]
            varying = speeds[0] != speeds[-1]
            if varying:  # the speed changes along the horizon: the model does too (LTV)
                g = self.gains[row]
                models = [self._model_at(float(v)) for v in speeds]
                hess, q = K.condense_ltv(np.array([m[0] for m in models]), np.array([m[1] for m in models]),
                                         np.array([m[2] for m in models]), g[:4].copy(), qp["P"], float(g[4]),
                                         float(g[5]), self.block, x0, w, d_meas)
                key: Any = ("ltv", row)
            else:
                q = qp["Fx"] @ x0 + qp["Fw"] @ w + qp["Fd"] * d_meas
                key = qp["key"]
            upper = self._upper.copy()
            upper[first] = d_meas + rate_first
            lower = -upper
            lower[first] = d_meas - rate_first
            solver = self._solvers[i]
            res = None
            try:
                if solver is None or self._keys[i] != key or reset[i]:
                    solver = osqp.OSQP()
                    solver.setup(upper_csc(hess) if varying else qp["Hcsc"], q, self._a, lower, upper,
                                 **SOLVER_SETTINGS)
                    self._solvers[i], self._keys[i] = solver, key
                elif varying:  # the same pattern, new values
                    solver.update(Px=upper_csc(hess).data, q=q, l=lower, u=upper)
                else:
                    solver.update(q=q, l=lower, u=upper)
                res = solver.solve(raise_error=False)  # a failure is handled below, not raised
            except (ValueError, osqp.OSQPException):  # data OSQP refuses (huge values): set up afresh next time
                self._solvers[i] = None
            lo, hi = max(-dmax, d_meas - rate_first), min(dmax, d_meas + rate_first)
            if res is not None and res.info.status_val in SOLVED and res.x is not None and np.all(np.isfinite(res.x)) \
                    and lo <= hi:
                delta[i] = min(max(float(res.x[0]), lo), hi)  # ADMM's 1e-6 tolerance: the limits hold exactly
            else:  # infeasible or not converged: the LQR law, inside the limits
                self.failures[i] += 1
                lqr = float(-qp["K"] @ x0 + qp["ff"] * kappa[i, 0])
                delta[i] = float(np.clip(lqr, lo, hi)) if lo <= hi else float(np.clip(lqr, -dmax, dmax))
                if not np.isfinite(delta[i]):
                    delta[i] = float(np.clip(d_meas, -dmax, dmax)) if np.isfinite(d_meas) else 0.0
        self._last[:] = np.clip(delta, -dmax, dmax)
        K.apply_steering(obs, delta, self.gains, self._model, self._mode, self.dt, self._integ, reset, act, dem)
