"""The EKF follower's estimator loop: every decoded frame at its exposure stamp, odometry between.

Between frames the EKF is propagated with the follower's own velocity of each control interval
(odometry). It starts from the first measured pose, one period before it, with the follower's
own velocity as its prior on the leader's (in formation they match; standing, both are zero),
propagated over that period at that velocity.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np

from oisac.estimation.leader import LeaderEkf, LeaderEkfSettings

__all__ = ["EkfRunner"]


class EkfRunner:
    """Feeds the leader EKF with stamped pose measurements and the follower's own motion.

    Args:
        settings: The EKF's noise settings.
        period: Control period, seconds.
        own: The follower's velocity per control interval, ``(interval end, [v, omega])``;
            shared with the follower, which appends to it.
    """

    def __init__(
        self, settings: LeaderEkfSettings, period: float, own: deque[tuple[float, np.ndarray]]
    ) -> None:
        self.settings = settings
        self.period = period
        self._own = own
        self.ekf: LeaderEkf | None = None
        self.time = -math.inf  # stamp of the EKF's state (the last frame taken in)
        self._pending: list[tuple[float, np.ndarray]] = []

    def add(self, stamp: float, pose: np.ndarray) -> None:
        """A pose measurement ``[x, y, gamma]`` taken at exposure ``stamp``, for the next :meth:`run`."""
        self._pending.append((stamp, pose))

    def reset(self) -> None:
        """Drop the pending frames and the filter (a clock jump)."""
        self._pending = []
        self.ekf = None
        self.time = -math.inf

    def run(self) -> None:
        """Update the EKF with every pending frame newer than its state, in stamp order."""
        frames = sorted(self._pending, key=lambda f: f[0])
        self._pending = []
        for stamp, z in frames:
            if stamp <= self.time:
                continue  # not newer than the EKF's state
            if self.ekf is None:
                own = self._own[-1][1] if self._own else np.zeros(2)
                self.ekf = LeaderEkf(self.settings, z, u_l0=own)
                self.ekf.predict(own, self.period)  # one period of that steady motion
                self.time = stamp
            self._predict_to(stamp)
            self.ekf.update(z)

    def _predict_to(self, stamp: float) -> None:
        """Propagate the EKF from its time to ``stamp`` through the own-velocity intervals."""
        ekf = self.ekf
        if ekf is None:
            return
        period = self.period
        t0 = self.time
        u = self._own[-1][1] if self._own else np.zeros(2)
        for end, u_k in self._own:
            if end <= t0 + 1e-12:
                continue
            u = u_k
            t1 = min(end, stamp)
            dt = t1 - t0
            if dt > 1e-9:
                ekf.predict(u, period if abs(dt - period) < 1e-9 else dt)
                t0 = t1
            if end >= stamp:
                break
        if stamp - t0 > 1e-9:  # beyond the last interval (a frame newer than the last step)
            ekf.predict(u, stamp - t0)
        self.time = stamp
