"""An independent continuous-time model of the plant for scipy.integrate.solve_ivp.

Written from docs/physics.md with numpy, sharing no code with the kernels, so the env's
discretization can be checked against it.
"""

from __future__ import annotations

import numpy as np

from agv_env.params import VehicleParams


def plant_rhs(params: VehicleParams, u_steer: float, u_drive: float, tyre: str = "atan"):
    """RHS over z = [X, Y, psi, vy, r, i_s, w_s, th_s, i_d, w_d] for constant motor voltages
    (no stops or current limits reached; speed above the kinematic blend)."""
    p = params
    st, dr = p.steering, p.drive
    j_drive = dr.inertia + (p.mass * p.wheel_radius**2 + p.wheel_inertia) / dr.gear_ratio**2

    def rhs(t: float, z: np.ndarray) -> np.ndarray:
        x, y, psi, vy, r, i_s, w_s, th_s, i_d, w_d = z
        delta = th_s / st.gear_ratio
        vx = w_d * p.wheel_radius / dr.gear_ratio
        if tyre == "linear":
            af, ar = (vy + p.lf * r) / vx, (vy - p.lr * r) / vx
        else:
            af, ar = np.arctan2(vy + p.lf * r, vx), np.arctan2(vy - p.lr * r, vx)
        fyf = 2 * p.cornering_stiffness_front * (delta - af)
        fyr = -2 * p.cornering_stiffness_rear * ar
        load = (p.rolling_resistance * p.mass * 9.81 * np.tanh(vx / 0.1)
                + 0.5 * p.air_density * p.drag_area * vx * abs(vx)) * p.wheel_radius / dr.gear_ratio
        return np.array([
            vx * np.cos(psi) - vy * np.sin(psi),
            vx * np.sin(psi) + vy * np.cos(psi),
            r,
            (fyf + fyr) / p.mass - vx * r,
            (p.lf * fyf - p.lr * fyr) / p.yaw_inertia,
            (u_steer - st.resistance * i_s - st.torque_constant * w_s) / st.inductance,
            (st.torque_constant * i_s - st.viscous_friction * w_s) / st.inertia,
            w_s,
            (u_drive - dr.resistance * i_d - dr.torque_constant * w_d) / dr.inductance,
            (dr.torque_constant * i_d - dr.viscous_friction * w_d - load) / j_drive,
        ])

    return rhs


def limited_motor_ivp(motor, inertia: float, u_of_t, t_end: float, x0, load=lambda w: 0.0,
                      t_eval=None, rtol: float = 1e-11, atol: float = 1e-12):
    """solve_ivp of a DC motor behind a current-limiting driver, as a hybrid system.

    Modes: voltage-driven (L i' = u - R i - kb w) until |i| reaches Imax; then current-driven
    (i = +-Imax) until the voltage margin u - R i - kb w changes sign. Switches are located by
    solve_ivp's events. ``u_of_t`` is piecewise constant (a function of t), ``load(w)`` the load
    torque [N m]. Returns t_eval and the states [i, w, theta] there, shape (3, len(t_eval)).
    """
    from scipy.integrate import solve_ivp

    r, ind, kb, b, imax = (motor.resistance, motor.inductance, motor.torque_constant,
                           motor.viscous_friction, motor.max_current)
    t_eval = np.asarray(t_eval)
    out = np.zeros((3, len(t_eval)))
    t, x = 0.0, np.array(x0, dtype=float)
    mode = 0
    switched = False
    # u changes at t_eval points (piecewise constant between samples): integrate sample to sample
    edges = np.concatenate([[0.0], t_eval])
    for k in range(len(t_eval)):
        t1 = edges[k + 1]
        u = u_of_t(0.5 * (edges[k] + t1))
        while t < t1 - 1e-15:
            margin = u - r * x[0] - kb * x[1]
            if not switched:  # a new voltage: which mode does it start in?
                if mode != 0 and np.sign(margin) != mode:
                    mode = 0
                if mode == 0 and abs(x[0]) >= imax * (1 - 1e-12) and np.sign(margin) == np.sign(x[0]):
                    mode = int(np.sign(x[0]))
            switched = False
            if mode == 0:
                def rhs(_t, z, u=u):
                    return [(u - r * z[0] - kb * z[1]) / ind, (kb * z[0] - b * z[1] - load(z[1])) / inertia, z[1]]

                def hit_hi(_t, z):
                    return z[0] - imax

                def hit_lo(_t, z):
                    return z[0] + imax
                hit_hi.direction, hit_lo.direction = 1.0, -1.0  # crossings outwards only
                events = [hit_hi, hit_lo]
            else:
                i_lim = mode * imax

                def rhs(_t, z, i_lim=i_lim):
                    return [0.0, (kb * i_lim - b * z[1] - load(z[1])) / inertia, z[1]]

                def leave(_t, z, u=u, i_lim=i_lim):
                    return u - r * i_lim - kb * z[1]
                leave.direction = -float(mode)
                events = [leave]
            for ev in events:
                ev.terminal = True
            sol = solve_ivp(rhs, (t, t1), x, method="Radau", rtol=rtol, atol=atol, events=events)
            x = sol.y[:, -1].copy()
            if sol.status == 1:  # an event: switch mode
                switched = True
                if mode == 0:
                    x[0] = np.clip(x[0], -imax, imax)
                    mode = int(np.sign(x[0]))
                else:
                    mode = 0
            t = sol.t[-1]
        out[:, k] = x
    return t_eval, out
