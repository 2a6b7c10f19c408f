"""Velocity smoother: an acceleration limit on the commanded velocity (paper Sec. II, eq. for u^c).

Velocities are ``u = [v, omega]`` (m/s, rad/s) of one robot in its own frame.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from oisac.core.kinematics import check_positive, check_vector
from oisac.errors import InputError

__all__ = ["VelocitySmoother"]

FloatArray = npt.NDArray[np.float64]


class VelocitySmoother:
    """Limit the change of the commanded velocity to ``a * dt`` per step (paper's min/max rule).

    For each component i, with target ``u^t`` and previous command ``u^c(t - dt)``::

        u^c_i(t) = min(u^t_i, u^c_i(t - dt) + a_i dt)   if u^t_i > u^c_i(t - dt)
        u^c_i(t) = max(u^t_i, u^c_i(t - dt) - a_i dt)   otherwise

    The state is the last command; it starts at ``(0, 0)``.

    With ``decel`` set, a component moving towards zero (braking) may change by up to
    ``decel_i * dt`` instead: the paper's symmetric limit is ``decel = accel``. Braking harder
    than the leader lets a follower that learns of the leader's braking late make up the
    delay (the shortfall then grows with the delay squared, not with the speed).

    Args:
        accel: ``a = [dv_des, domega_des]`` (m/s^2, rad/s^2), positive.
        dt: Step period ``1 / f_v``, seconds, positive.
        decel: Braking limit per component (>= ``accel``), or None for ``accel``.

    Raises:
        InputError: On a wrong shape or a non-positive or non-finite value.
    """

    def __init__(
        self, accel: npt.ArrayLike = (0.5, 0.2), dt: float = 0.1, decel: npt.ArrayLike | None = None
    ) -> None:
        a = check_vector("accel", accel, 2)
        if np.any(a <= 0.0):
            raise InputError(f"accel must be positive, got {a.tolist()}")
        d = a if decel is None else check_vector("decel", decel, 2)
        if np.any(d < a):
            raise InputError(f"decel must be at least accel, got {d.tolist()} < {a.tolist()}")
        self._accel = a
        self._dt = check_positive("dt", dt)
        self._step = a * self._dt
        self._brake = d * self._dt
        self._current = np.zeros(2, dtype=np.float64)

    @property
    def accel(self) -> FloatArray:
        """``[dv_des, domega_des]`` (m/s^2, rad/s^2), a copy."""
        return self._accel.copy()

    @property
    def dt(self) -> float:
        """Step period, seconds."""
        return self._dt

    @property
    def max_change(self) -> FloatArray:
        """Largest change per step, ``a * dt`` (m/s, rad/s), a copy."""
        return self._step.copy()

    @property
    def current(self) -> FloatArray:
        """Last command ``u^c`` (m/s, rad/s), a copy."""
        return self._current.copy()

    def reset(self, u: npt.ArrayLike = (0.0, 0.0)) -> None:
        """Set the last command to ``u`` (m/s, rad/s), e.g. the robot's measured velocity."""
        self._current = check_vector("u", u, 2)

    def step(self, target: npt.ArrayLike) -> FloatArray:
        """Move the command towards ``target`` by at most ``a * dt`` per component.

        Args:
            target: Target velocity ``u^t = [v, omega]`` (m/s, rad/s) from the control law.

        Returns:
            The new command ``u^c`` (m/s, rad/s), shape (2,), a copy.
        """
        t = check_vector("target", target, 2)
        c = self._current
        # braking: the change points towards zero
        braking = (np.sign(t - c) == -np.sign(c)) & (c != 0)
        rise = np.where(braking & (c < 0), self._brake, self._step)
        fall = np.where(braking & (c > 0), self._brake, self._step)
        up = np.minimum(t, c + rise)
        down = np.maximum(t, c - fall)
        self._current = np.where(t > c, up, down)
        return self._current.copy()
