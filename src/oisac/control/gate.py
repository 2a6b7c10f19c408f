"""Plausibility gate on the received leader velocity (paper Sec. III.C, eqs. acc_v/acc_w constraints).

Velocities are the leader's ``u_l_hat = [v_l, omega_l]`` (m/s, rad/s) as decoded by the follower.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from oisac.control.law import VelocityLimits
from oisac.core.kinematics import check_positive, check_vector
from oisac.errors import InputError

__all__ = ["PaperGate", "PlausibilityGate"]

FloatArray = npt.NDArray[np.float64]


class PlausibilityGate:
    """Keep the last plausible leader velocity.

    A measurement is accepted when, in both components, it differs from the last accepted one by
    at most ``n * a * dt`` (``|v_hat(t) - v_hat(t - dt)| <= N v_dot_des dt`` and the same for
    omega). A measurement that fails, or a missing one (``None``: markers not found or no packet
    decoded), leaves the output at the last accepted value, as the paper prescribes. The first
    measurement has nothing to be compared with; it is accepted when ``|v| <= v_max`` and
    ``|omega| <= omega_max``. Later measurements are checked against the rate bound only, as in
    the paper, with one change: ``k`` periods after the last accepted measurement (missing or
    rejected ones in between) the bound is ``(k + 1) * n * a * dt``, since the leader may have
    changed that much meanwhile. The paper's fixed bound locks the gate on a stale value after a
    gap in the packets, or after it accepted a low value that the leader then left behind (in a
    column, a follower that slowed for a moment and then drove on at 0.3 m/s was taken for one
    at 0.02 m/s for good). And a component that moves towards zero (the leader slowing down) is
    always accepted: the safe direction is never gated out.
    Until a measurement is accepted the output is ``(0, 0)``.

    Args:
        n: The paper's N, a positive integer.
        accel: ``[v_dot_des, omega_dot_des]`` (m/s^2, rad/s^2), positive.
        dt: Period between measurements, seconds, positive.
        limits: Bounds for the first measurement (``v_max``, ``omega_max``).

    Raises:
        InputError: On a non-positive or non-integer ``n``, or bad ``accel``/``dt``.
    """

    def __init__(
        self,
        n: int = 5,
        accel: npt.ArrayLike = (0.5, 0.2),
        dt: float = 0.1,
        limits: VelocityLimits | None = None,
    ) -> None:
        if isinstance(n, bool) or not isinstance(n, int | np.integer) or n < 1:
            raise InputError(f"n must be a positive integer, got {n!r}")
        a = check_vector("accel", accel, 2)
        if np.any(a <= 0.0):
            raise InputError(f"accel must be positive, got {a.tolist()}")
        self._n = int(n)
        self._dt = check_positive("dt", dt)
        self._bound = self._n * a * self._dt
        self._limits = limits if limits is not None else VelocityLimits()
        self._last = np.zeros(2, dtype=np.float64)
        self._has_value = False
        self._gap = 0  # periods since the last accepted measurement
        self._accepted = 0
        self._rejected = 0
        self._missing = 0

    @property
    def bound(self) -> FloatArray:
        """Largest accepted change per measurement, ``n * a * dt`` (m/s, rad/s), a copy."""
        return self._bound.copy()

    @property
    def value(self) -> FloatArray:
        """Last accepted velocity (m/s, rad/s), ``(0, 0)`` before any; a copy."""
        return self._last.copy()

    @property
    def has_value(self) -> bool:
        """Whether any measurement has been accepted yet."""
        return self._has_value

    @property
    def accepted(self) -> int:
        """Number of measurements accepted."""
        return self._accepted

    @property
    def rejected(self) -> int:
        """Number of measurements rejected as implausible."""
        return self._rejected

    @property
    def missing(self) -> int:
        """Number of steps without a measurement (``None``)."""
        return self._missing

    def reset(self) -> None:
        """Forget the accepted value and zero the counters."""
        self._last = np.zeros(2, dtype=np.float64)
        self._has_value = False
        self._gap = 0
        self._accepted = self._rejected = self._missing = 0

    def step(self, measured: npt.ArrayLike | None) -> FloatArray:
        """Gate one measurement.

        Args:
            measured: Decoded leader velocity ``[v_l, omega_l]`` (m/s, rad/s), or None if there
                is none this period.

        Returns:
            The accepted leader velocity (m/s, rad/s), shape (2,), a copy.

        Raises:
            InputError: If ``measured`` is not None and not a finite vector of shape (2,).
        """
        if measured is None:
            self._missing += 1
            self._gap += 1
            return self._last.copy()
        u = check_vector("measured", measured, 2)
        if self._has_value:
            # the leader can have changed by n*a*dt per period since the last accepted value,
            # so a gap in the packets does not lock the gate on a stale value
            within = np.abs(u - self._last) <= self._bound * (1 + self._gap)
            # slowing down (towards zero, not past it) is always plausible: a leader that
            # stops dead must not be gated out, or the follower drives into it
            slowing = (np.abs(u) <= np.abs(self._last)) & (u * self._last >= 0)
            ok = bool(np.all(within | slowing))
        else:
            ok = bool(np.all(np.abs(u) <= self._limits.velocity))
        if ok:
            self._last = u
            self._has_value = True
            self._accepted += 1
            self._gap = 0
        else:
            self._rejected += 1
            self._gap += 1  # the leader may have changed by another period's worth meanwhile
        return self._last.copy()


class PaperGate:
    """The paper's plausibility gate (Sec. III.C): a fixed bound on the change per period.

    A measurement is accepted when ``|u_i - u_i(last)| <= N a_i dt`` in both components; a
    rejected or missing one leaves the output at the last accepted value. The first is accepted
    when within ``v_max`` / ``omega_max``. Unlike :class:`PlausibilityGate` the bound does not
    widen after a gap, and a slowing leader is gated like any other change.

    Args:
        n: The paper's N.
        accel: ``[v_dot_des, omega_dot_des]`` (m/s^2, rad/s^2).
        dt: Period between measurements, seconds.
        limits: Bounds for the first measurement.
    """

    def __init__(self, n: int, accel: npt.ArrayLike, dt: float, limits: VelocityLimits) -> None:
        self._bound = n * np.asarray(accel, dtype=np.float64) * dt
        self._limits = limits
        self._last = np.zeros(2)
        self._has_value = False
        self.accepted = self.rejected = 0

    def step(self, measured: npt.ArrayLike | None) -> np.ndarray:
        """Gate one measurement (None: nothing this period); returns the accepted velocity."""
        if measured is None:
            return self._last.copy()
        u = np.asarray(measured, dtype=np.float64)
        if self._has_value:
            ok = bool(np.all(np.abs(u - self._last) <= self._bound + 1e-12))
        else:
            ok = bool(np.all(np.abs(u) <= self._limits.velocity))
        if ok:
            self._last, self._has_value = u.copy(), True
            self.accepted += 1
        else:
            self.rejected += 1
        return self._last.copy()
