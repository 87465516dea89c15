"""Super-twisting sliding-mode control (thesis sec. 3.7.2, eqs. 3.48-3.86)."""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np

from controllers import _kernels as K
from controllers.base import ScriptedController


class STSMC(ScriptedController):
    r"""Two super-twisting loops: heading -> steering angle, speed -> drive force.

    Heading: s1 = C1 e_psi + e_psi' (eq. 3.48). Speed: the same PD surface on the integral of the
    speed error, s2 = C2 int(e_v) + e_v, so that the force demand has relative degree one. Each
    demand is u = u_eq - (K1 sqrt|s| sgn(s) + K2 int sgn(s) dt) / b (eqs. 3.81-3.86), with u_eq
    from the body model (sec. 3.2) and b its input gain (s' = f - b u); the thesis's sign
    convention, so stabilizing K1, K2 are negative. The thesis shares K1, K2 between the loops;
    so does this class. Dividing by b puts the switching gains in the sliding variable's units,
    which is what makes one K pair meaningful for both loops.

    :param gains: C1, C2, K1, K2 (dict, sequence, or one row per env)
    :param implicit: implicit (default) or explicit Euler discretization of the super-twisting
        integral; the implicit one does not chatter once s reaches its O(dt^2) band
    :param kwargs: see :class:`~controllers.base.ScriptedController`

    >>> import gymnasium as gym, agv_env
    >>> env = gym.make("agv_env/SineHeading-v0")
    >>> ctrl = STSMC.for_env(env, gains={"C1": 5.0, "C2": 1.0, "K1": -2.0, "K2": -5.0})
    >>> obs, _ = env.reset(seed=0)
    >>> action, _ = ctrl.predict(obs, episode_start=np.array([True]))
    >>> action.shape, bool(env.action_space.contains(action))
    ((2,), True)
    """

    GAIN_NAMES: ClassVar[tuple[str, ...]] = K.STSMC_GAINS
    PRESET_FILE: ClassVar[str] = "stsmc.json"

    def __init__(self, gains: Any, *, implicit: bool = True, **kwargs: Any) -> None:
        self.implicit = bool(implicit)
        super().__init__(gains, **kwargs)

    def _allocate(self, n: int) -> None:
        self._mem = np.zeros((n, 3))

    def _step(self, obs: np.ndarray, reset: np.ndarray, act: np.ndarray, dem: np.ndarray) -> None:
        K.stsmc_step(obs, self.gains, self._model, self._mode, self.dt, self.lateral_gain, self.implicit,
                     self._mem, reset, act, dem)
