"""A safety filter that needs no packet: keep the measured gap above the stopping distance.

Whatever the link says, the follower's forward speed towards the leader is capped so that, if
the leader stopped dead this instant, the follower could still stop short of it: over the
reaction time ``tau`` it keeps closing at its speed, then brakes at ``decel``, and it must end at
least ``min_distance`` (centre to centre) from the leader. With ``d`` the measured distance and
``c`` the closing speed, ``c tau + c^2 / (2 decel) <= d - min_distance`` gives

    c_max = decel * (sqrt(tau^2 + 2 (d - min_distance) / decel) - tau),

a time-to-collision bound of the kind a control barrier function ``h = d - min_distance -
c tau - c^2 / (2 decel) >= 0`` enforces. It uses the relative pose from sensing alone, carried
forward by the follower's own motion since the measurement, with the leader assumed standing
where it was last seen (it cannot be nearer than that unless it reverses), so a lying packet, a
stale one or none at all cannot make it unsafe. Backing away is never limited.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from oisac.errors import InputError

__all__ = ["SafetyFilter", "SafetyParams"]

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class SafetyParams:
    """Settings of the safety filter.

    Attributes:
        min_distance: Closest centre-to-centre distance allowed, m. Two Kobuki bases touch at
            their diameter, 0.3515 m (Kobuki specification, yujinrobot kobuki.yujinrobot.com:
            351.5 mm); 0.40 m leaves 5 cm for the pose error at that range.
        decel: Braking the filter counts on, m/s^2 (the follower smoother's braking limit).
        reaction: Seconds from this control step to the base braking: the control period (the
            next step commands the braking) plus the actuation delay (the base's response and
            dead time).
    """

    min_distance: float = 0.40
    decel: float = 1.0
    reaction: float = 0.25

    def __post_init__(self) -> None:
        for name in ("min_distance", "decel", "reaction"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value >= 0):
                raise InputError(f"SafetyParams.{name} must be a non-negative number, got {value!r}")
        if self.decel <= 0:
            raise InputError("SafetyParams.decel must be positive")


class SafetyFilter:
    """Caps the follower's forward speed by its measured distance to the leader.

    Args:
        params: Settings.
    """

    def __init__(self, params: SafetyParams | None = None) -> None:
        self.params = params or SafetyParams()
        self.engaged = 0  # control steps on which the filter lowered the command

    def closing_limit(self, distance: float) -> float:
        """Largest closing speed at ``distance`` (m) from the leader, m/s."""
        p = self.params
        room = distance - p.min_distance
        if not math.isfinite(room) or room <= 0:
            return 0.0
        tau = p.reaction
        return p.decel * (math.sqrt(tau * tau + 2.0 * room / p.decel) - tau)

    def apply(self, command: npt.ArrayLike, rel: npt.ArrayLike | None) -> FloatArray:
        """The command ``[v, omega]`` with its speed towards the leader at ``rel`` capped.

        Args:
            command: Velocity command (m/s, rad/s).
            rel: Leader position in the follower frame ``[x, y, ...]`` (m), carried to now by the
                follower's own motion; None: no measurement at all (then no forward motion).

        Returns:
            The filtered command.
        """
        out = np.array(command, dtype=np.float64)
        if out[0] <= 0:
            return out
        if rel is None:
            out[0] = 0.0
            self.engaged += 1
            return out
        pos = np.asarray(rel, dtype=np.float64)
        x, y = float(pos[0]), float(pos[1])
        distance = math.hypot(x, y)
        if not math.isfinite(distance):
            out[0] = 0.0
            self.engaged += 1
            return out
        toward = x / distance if distance > 0 else 1.0  # closing speed per unit forward speed
        if toward <= 0:
            return out  # the leader is behind the camera's line: driving forward opens the gap
        cap = self.closing_limit(distance) / toward
        if out[0] > cap:
            out[0] = cap
            self.engaged += 1
        return out
