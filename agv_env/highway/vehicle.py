"""The AGV as a highway-env vehicle, and the action type that installs it.

:class:`AGVVehicle` is a ``highway_env.vehicle.kinematics.Vehicle`` whose state is a row of this
project's batch core (:class:`agv_env.core.TrackingCore`): ``step(dt)`` advances the dynamic
bicycle and its DC motors by the core's compiled kernel, and ``position``, ``heading``, ``speed``
and ``velocity`` read the core's state, so highway-env simulates, renders and collides it like
any of its vehicles. :class:`AGVAction` is the ``ActionType`` whose ``vehicle_class`` it is: a
highway-env env whose ``define_spaces`` sets it creates the AGV as its ego vehicle.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from gymnasium import spaces
from highway_env.envs.common.action import ActionType
from highway_env.envs.common.observation import ObservationType
from highway_env.vehicle.kinematics import Vehicle

from agv_env import layout as L

OVERHANG = 1.0  # body length beyond each axle [m]: with the thesis's 2.68 m wheelbase, a 4.7 m car


class _CoreScalar:
    """A scalar of highway-env's vehicle interface that, once the vehicle is attached, is a column
    of its row of the core's state (read-only then); before, a plain attribute."""

    def __init__(self, column: int) -> None:
        self.column = column

    def __set_name__(self, owner: type, name: str) -> None:
        self.name, self.attr = name, "_" + name

    def __get__(self, obj: Any, owner: type | None = None) -> Any:
        if obj is None:
            return self
        core = obj.core
        return getattr(obj, self.attr) if core is None else float(core.S[obj._row, self.column])

    def __set__(self, obj: Any, value: float) -> None:
        if obj.core is not None:
            raise AttributeError(f"the AGV's {self.name} is its batch core's state; reset the env to change it")
        setattr(obj, self.attr, float(value))


class AGVVehicle(Vehicle):
    """A highway-env vehicle driven by this project's dynamics and motors.

    Built like any highway-env vehicle (``AGVVehicle(road, position, heading, speed)`` or
    ``make_on_lane``) it is a plain kinematic placeholder until :meth:`attach` binds it to a row
    of a batch core; from then on its state is the core's, ``act`` stores a normalized action of
    the core envs' action space and ``step(dt)`` runs the kernel for ``dt`` (whole control
    periods). Its lane is looked up lazily, from the reference's lane at the current projection
    and the lanes beside it, so no step searches the road network.
    """

    def __init__(self, road: Any, position: Any, heading: float = 0.0, speed: float = 0.0,
                 predition_type: str = "constant_steering") -> None:
        self.core: Any = None
        self._row = 0
        self._lane_stale = False
        super().__init__(road, position, heading, speed, predition_type)
        self._action = np.zeros((1, 2))

    # -- binding --------------------------------------------------------------------------------
    def attach(self, core: Any, row: int, lanes: tuple[tuple[str, str, int], ...], lane_of_row: np.ndarray) -> None:
        """Make row ``row`` of ``core`` this vehicle's state.

        :param lanes: the lanes the row's reference follows
        :param lane_of_row: for each row of its reference table, the index into ``lanes``
        """
        self.core = core
        self._row = int(row)
        self._lanes = lanes
        self._lane_of_row = lane_of_row
        p = core.env_params[row]
        self.LENGTH = p.wheelbase + 2.0 * OVERHANG
        self.WIDTH = p.width
        self.diagonal = math.hypot(self.LENGTH, self.WIDTH)
        self._action = np.zeros((core.num_envs, 2))  # the core's action rows (this vehicle's: act())
        self.crashed = False
        self.impact = None
        self._lane_stale = True

    @property
    def attached(self) -> bool:
        """Whether a core row holds this vehicle's state."""
        return self.core is not None

    # -- the state is the core's ----------------------------------------------------------------
    @property  # type: ignore[override]
    def position(self) -> np.ndarray:
        if self.core is None:
            return self._position
        s = self.core.S[self._row]
        return np.array((s[L.S_X], s[L.S_Y]))

    @position.setter
    def position(self, value: Any) -> None:
        if self.core is not None:
            raise AttributeError("the AGV's position is its batch core's state; reset the env to move it")
        self._position = np.array(value, dtype=np.float64)

    heading = _CoreScalar(L.S_PSI)  # [rad]
    speed = _CoreScalar(L.S_VX)  # [m/s]: the body's longitudinal speed

    @property
    def velocity(self) -> np.ndarray:
        """World-frame velocity [m/s], the lateral (slip) velocity included."""
        if self.core is None:
            return self._speed * self.direction
        s = self.core.S[self._row]
        c, sn = math.cos(s[L.S_PSI]), math.sin(s[L.S_PSI])
        return np.array((c * s[L.S_VX] - sn * s[L.S_VY], sn * s[L.S_VX] + c * s[L.S_VY]))

    @property  # type: ignore[override]
    def lane_index(self) -> Any:
        if self._lane_stale:
            self._update_lane()
        return self._lane_index

    @lane_index.setter
    def lane_index(self, value: Any) -> None:
        self._lane_index = value

    @property  # type: ignore[override]
    def lane(self) -> Any:
        if self._lane_stale:
            self._update_lane()
        return self._lane

    @lane.setter
    def lane(self, value: Any) -> None:
        self._lane = value

    def _update_lane(self) -> None:
        """The reference's lane at the current projection, or the one beside it the vehicle is
        closest to (by lateral offset)."""
        self._lane_stale = False
        row = min(int(self.core.S[self._row, L.S_IDX]), len(self._lane_of_row) - 1)
        ref = self._lanes[int(self._lane_of_row[max(row, 0)])]
        network = self.road.network
        pos = self.position
        best, best_d = ref, math.inf
        for index in network.all_side_lanes(ref):
            d = abs(network.get_lane(index).local_coordinates(pos)[1])
            if d < best_d:
                best, best_d = index, d
        self._lane_index = best
        self._lane = network.get_lane(best)

    # -- highway-env's vehicle interface --------------------------------------------------------
    def act(self, action: Any = None) -> None:
        """Store a normalized action ``[steering, drive]`` (the core envs' action space) to be
        applied at the next steps; ``None`` (highway-env's ``road.act()``) keeps the last one."""
        if action is not None:
            self._action[self._row] = np.reshape(action, 2)

    def step(self, dt: float) -> None:
        """Advance the AGV by ``dt`` [s] (rounded to whole control periods of its core, at least
        one) holding the stored action, then update what depends on its state."""
        if self.core is None:
            raise RuntimeError("an AGVVehicle steps only once attached to a batch core (the env does this at reset)")
        core = self.core
        n = round(dt / core.dt)
        core.step(self._action)
        for _ in range(n - 1):
            core.step(self._action)
        self.on_state_update()

    @property  # type: ignore[override]
    def action(self) -> dict[str, float]:
        """highway-env's action record: the road-wheel angle [rad] (what its graphics draw)."""
        if self.core is None:
            return self._action_record
        return {"steering": float(self.core.S[self._row, L.S_DELTA]), "acceleration": 0.0}

    @action.setter
    def action(self, value: dict[str, float]) -> None:
        self._action_record = value

    def on_state_update(self) -> None:
        """Mark the lane for a lazy update; record the history when the road keeps one."""
        if self.core is None:
            super().on_state_update()
            return
        self._lane_stale = True
        if self.road is not None and self.road.record_history:
            self.history.appendleft(Vehicle(None, self.position, self.heading, self.speed))

    def clip_actions(self) -> None:
        """The core clips actions (to [-1, 1]) and the motors limit themselves."""


class AGVAction(ActionType):
    """The core envs' action: ``Box(-1, 1, (2,))``, [steering channel, drive channel], whose
    meaning is the env's ``action_mode``. Its ``vehicle_class`` is :class:`AGVVehicle`."""

    def space(self) -> spaces.Box:
        return spaces.Box(-1.0, 1.0, (2,), np.float32)

    @property
    def vehicle_class(self) -> type[AGVVehicle]:
        return AGVVehicle

    def act(self, action: Any) -> None:
        self.controlled_vehicle.act(action)


class NoObservation(ObservationType):
    """An empty observation: the env observes through its core, not through highway-env."""

    def space(self) -> spaces.Box:
        return spaces.Box(0.0, 0.0, (0,), np.float32)

    def observe(self) -> np.ndarray:
        return np.zeros(0, dtype=np.float32)


class AGVSpaces:
    """Mixin for a highway-env env: :class:`AGVAction` as its action type (so its ego vehicle is
    an :class:`AGVVehicle`) and no observation of its own."""

    def define_spaces(self) -> None:
        self.observation_type = NoObservation(self)  # type: ignore[arg-type]
        self.action_type = AGVAction(self)  # type: ignore[arg-type]
        self.observation_space = self.observation_type.space()
        self.action_space = self.action_type.space()
