"""An independent continuous-time model of the plant for scipy.integrate.solve_ivp.

Written from DESIGN.md sec. 3 with numpy, sharing no code with the kernels, so the env's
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
