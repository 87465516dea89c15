"""Vehicle and actuator parameters: frozen dataclasses with a unit on every field.

One definition is shared by the single env, the vector env and the controllers. The vehicle
values of the ``"thesis"`` preset are thesis Table 4.1; the thesis gives no motor data, so the
two DC motors below are plausible choices whose rationale is in :class:`MotorParams` and in
README ("Motor parameters").
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from agv_env.validation import nonnegative, positive

GRAVITY = 9.81  # [m/s^2]


def _check_positive(obj: Any, exclude: tuple[str, ...] = ()) -> None:
    for f in dataclasses.fields(obj):
        if f.name in exclude:
            continue
        positive(f"{type(obj).__name__}.{f.name}", getattr(obj, f.name))


@dataclass(frozen=True)
class MotorParams:
    """A permanent-magnet DC motor with a gearbox (thesis eqs. 3.41-3.44).

    ``L i' = u - R i - kb w``, ``J w' = kb i - b w - T_load``; the output shaft turns at
    ``w / gear_ratio``.

    :param resistance: armature resistance R [ohm]
    :param inductance: armature inductance L [H]
    :param torque_constant: kb, torque constant [N m/A], equal to the back-EMF constant [V s/rad]
    :param inertia: rotor inertia plus everything the gearbox reflects to the rotor [kg m^2]
    :param viscous_friction: viscous friction b at the rotor [N m s/rad]
    :param gear_ratio: rotor turns per output turn [-]
    :param max_voltage: driver voltage limit +-Vmax [V]
    :param max_current: driver current limit +-Imax [A]
    """

    resistance: float
    inductance: float
    torque_constant: float
    inertia: float
    viscous_friction: float
    gear_ratio: float
    max_voltage: float
    max_current: float

    def __post_init__(self) -> None:
        _check_positive(self, exclude=("viscous_friction",))
        nonnegative(f"{type(self).__name__}.viscous_friction", self.viscous_friction)

    @property
    def max_torque(self) -> float:
        """Rotor torque at the current limit, kb * Imax [N m]."""
        return self.torque_constant * self.max_current

    @property
    def no_load_speed(self) -> float:
        """Rotor speed at +Vmax and no load, Vmax / kb (b neglected) [rad/s]."""
        return self.max_voltage / self.torque_constant


# A 12 V steer-by-wire / EPS servo: kb and R typical of column EPS motors; a 100:1 worm and rack
# from rotor to road-wheel angle gives a 2.4 rad/s no-load road-wheel rate and 400 N m at 80 A.
STEERING_MOTOR = MotorParams(
    resistance=0.1,
    inductance=1.0e-4,  # L/R = 1 ms
    torque_constant=0.05,
    inertia=2.0e-4,  # rotor 1e-4 plus the reflected rack and road wheels
    viscous_friction=1.0e-4,
    gear_ratio=100.0,
    max_voltage=12.0,
    max_current=80.0,
)

# An EV traction motor modelled as a DC machine (~100 kW class, 360 V bus): 8:1 single-speed
# reduction; no-load 1200 rad/s = 46 m/s with 0.31 m wheels; 400 A gives 120 N m, 3.1 kN at the
# road, about 2 m/s^2 for 1573 kg.
DRIVE_MOTOR = MotorParams(
    resistance=0.05,
    inductance=2.0e-4,  # L/R = 4 ms
    torque_constant=0.3,
    inertia=0.05,  # rotor only; the vehicle mass is reflected at run time
    viscous_friction=1.0e-3,
    gear_ratio=8.0,
    max_voltage=360.0,
    max_current=400.0,
)


@dataclass(frozen=True)
class VehicleParams:
    """The AGV: a dynamic bicycle (Rajamani ch. 2) with a steering and a drive DC motor.

    Cornering stiffness is per tyre: each axle contributes ``2 * C``.

    :param mass: vehicle mass m [kg]
    :param yaw_inertia: yaw moment of inertia Iz [kg m^2]
    :param lf: distance from the centre of gravity to the front axle [m]
    :param lr: distance from the centre of gravity to the rear axle [m]
    :param cornering_stiffness_front: per-tyre front cornering stiffness C_af [N/rad]
    :param cornering_stiffness_rear: per-tyre rear cornering stiffness C_ar [N/rad]
    :param friction: tyre-road friction coefficient mu, used by ``tyre_model="saturated"`` [-]
    :param max_steer_angle: mechanical stops of the road-wheel angle +-delta_max [rad]
    :param max_accel: longitudinal acceleration limit of ``action_mode="ideal"`` [m/s^2]
    :param wheel_radius: driven wheel radius r_w [m]
    :param wheel_inertia: inertia of all wheels about their axles [kg m^2]
    :param rolling_resistance: rolling resistance coefficient c_rr [-]
    :param drag_area: aerodynamic drag coefficient times frontal area Cd*A [m^2]
    :param air_density: rho [kg/m^3]
    :param width: body width, used for ISO 3888-2 lane widths and rendering [m]
    :param steer_servo_kp: steering servo proportional gain [V/rad of road-wheel angle]
    :param steer_servo_kd: steering servo rate gain [V s/rad of road-wheel angle]
    :param steering: the steering motor and its gearbox to the road-wheel angle
    :param drive: the drive motor and its reduction to the driven wheels
    """

    mass: float = 1573.0
    yaw_inertia: float = 2873.0
    lf: float = 1.1
    lr: float = 1.58
    cornering_stiffness_front: float = 80000.0
    cornering_stiffness_rear: float = 80000.0
    friction: float = 0.9
    max_steer_angle: float = float(np.deg2rad(35.0))
    max_accel: float = 4.0
    wheel_radius: float = 0.31
    wheel_inertia: float = 4.0
    rolling_resistance: float = 0.012
    drag_area: float = 0.7
    air_density: float = 1.225
    width: float = 1.8
    steer_servo_kp: float = 300.0
    steer_servo_kd: float = 5.0
    steering: MotorParams = field(default=STEERING_MOTOR)
    drive: MotorParams = field(default=DRIVE_MOTOR)

    PRESETS: ClassVar[tuple[str, ...]] = ("thesis", "thesis_perturbed")

    def __post_init__(self) -> None:
        _check_positive(self, exclude=("rolling_resistance", "drag_area", "steer_servo_kd",
                                       "steering", "drive"))
        for name in ("rolling_resistance", "drag_area", "steer_servo_kd"):
            nonnegative(f"VehicleParams.{name}", getattr(self, name))
        if self.max_steer_angle >= np.pi / 2:
            raise ValueError(f"VehicleParams.max_steer_angle must be < pi/2 rad, got {self.max_steer_angle}")

    @property
    def wheelbase(self) -> float:
        """L = lf + lr [m]."""
        return self.lf + self.lr

    @property
    def understeer_gradient(self) -> float:
        """Kv = m / (2 L) (lr / C_af - lf / C_ar) [rad s^2/m] (Rajamani eq. 3.15)."""
        m, lf, lr = self.mass, self.lf, self.lr
        return m / (2.0 * self.wheelbase) * (lr / self.cornering_stiffness_front
                                             - lf / self.cornering_stiffness_rear)

    def yaw_rate_gain(self, speed: float) -> float:
        """Steady-state yaw-rate gain of the body model r/delta = Vx / (L + Kv Vx^2) [1/s]."""
        return speed / (self.wheelbase + self.understeer_gradient * speed**2)

    @classmethod
    def preset(cls, name: str) -> VehicleParams:
        """A named parameter set: ``"thesis"`` (Table 4.1) or ``"thesis_perturbed"``
        (the robustness case: C_af = C_ar = 40000 N/rad, m = 1500 kg)."""
        if name == "thesis":
            return cls()
        if name == "thesis_perturbed":
            return cls(mass=1500.0, cornering_stiffness_front=40000.0,
                       cornering_stiffness_rear=40000.0)
        raise ValueError(f"unknown params preset {name!r}; valid presets: {', '.join(cls.PRESETS)}")

    @classmethod
    def scalar_fields(cls) -> tuple[str, ...]:
        """Names of the float fields (those ``randomize`` may sample)."""
        return tuple(f.name for f in dataclasses.fields(cls) if f.type in ("float", float))


def resolve_params(params: Any) -> VehicleParams:
    """A preset name or a :class:`VehicleParams` -> VehicleParams; anything else -> ValueError."""
    if params is None:
        return VehicleParams.preset("thesis")
    if isinstance(params, VehicleParams):
        return params
    if isinstance(params, str):
        return VehicleParams.preset(params)
    raise ValueError(f"params must be a preset name ({', '.join(VehicleParams.PRESETS)}) or a "
                     f"VehicleParams, got {type(params).__name__}")
