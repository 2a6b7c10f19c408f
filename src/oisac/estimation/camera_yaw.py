"""The camera's yaw on the follower, learnt on the move: where the leader heads against where it goes.

A camera mounted a little turned (a bracket off by half a degree), or a principal point a
couple of pixels off, turns every relative pose the camera measures by the same small angle
``delta``: the leader's bearing and its relative heading alike. No estimator of the leader's
velocity removes that. On a circle the paper's law settles it as a lateral error of about
``1.8 delta`` m (per rad), ours as ``0.9 delta`` (:class:`oisac.control.law.HeadingWeight`): 0.04
and 0.02 m for a 1.4 degree error.

The odometry frame O shows it. While the leader drives straight, the direction in which its
measured position moves in O is its true heading (the bias turns the relative position, not
the leader's path), and its measured heading in O is the true heading plus ``delta``. Each
window of ``window_s`` seconds in which the leader drove straight and far enough gives one
sample ``delta = mean heading - direction of travel``; the estimate is their mean (with an
earlier calibration's estimate, as many samples as it was drawn from). Neither the link nor
the leader's speed enters: its wheel slip, which turns the circle's kinematic relation by as
much as the bias, does not matter.

Only the relative heading is measured this way. A principal-point error turns the bearing by a
little more than the heading (about 0.2 mrad per pixel), which stays in the position as a
millimetre or two at 0.75 m.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from oisac.core.kinematics import check_positive, wrap_angle
from oisac.errors import InputError

__all__ = ["CameraYawEstimator", "YawCalibrationParams", "check_calibration"]

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class YawCalibrationParams:
    """When a window of the leader's track counts as a sample of the camera's yaw.

    Attributes:
        window_s: Span of one sample, s.
        min_points: Fewest leader poses in a window (at the 10 Hz control rate, 2 s gives 20).
        min_travel: Shortest leader travel over a window, m: the direction's error is the
            position noise (1-2 mm) over the travel, so 0.2 m keeps it near 0.01 rad.
        max_turn: Largest change of the leader's heading in O over a window, rad (the leader
            drives straight: 0.02 rad in 2 s is a 0.01 rad/s yaw rate).
        min_samples: Samples before the estimate is applied (3 windows: 6 s of straight driving).
        max_bias: Largest believable yaw, rad (4 degrees). A sample beyond it (the leader
            reversing, a screen that is not its own) is dropped.
    """

    window_s: float = 2.0
    min_points: int = 12
    min_travel: float = 0.2
    max_turn: float = 0.02
    min_samples: int = 3
    max_bias: float = math.radians(4.0)

    def __post_init__(self) -> None:
        for name in ("window_s", "min_travel", "max_turn", "max_bias"):
            check_positive(f"YawCalibrationParams.{name}", getattr(self, name))
        for name in ("min_points", "min_samples"):
            value = getattr(self, name)
            if not isinstance(value, int) or value < 1:
                raise InputError(f"YawCalibrationParams.{name} must be a positive integer, got {value!r}")
        if self.min_points < 3:
            raise InputError(f"YawCalibrationParams.min_points must be at least 3, got {self.min_points}")


def check_calibration(
    yaw: object, weight: object, params: YawCalibrationParams, names: tuple[str, str]
) -> None:
    """Refuse an earlier calibration that is not an angle within ``params.max_bias`` and a count.

    Args:
        yaw: The estimate, rad.
        weight: How many samples it stands for.
        params: ``max_bias`` is used.
        names: What the error message calls ``yaw`` and ``weight``.

    Raises:
        InputError: Naming the value that is wrong.
    """
    if not (isinstance(yaw, int | float) and math.isfinite(yaw) and abs(yaw) <= params.max_bias):
        raise InputError(f"{names[0]} must be a finite angle within {params.max_bias:.3f} rad, got {yaw!r}")
    if not isinstance(weight, int) or weight < 0:
        raise InputError(f"{names[1]} must be a whole number >= 0, got {weight!r}")


class CameraYawEstimator:
    """The camera yaw ``delta`` (rad) from the leader's poses in the odometry frame.

    Args:
        params: Sample rules.
        initial: An earlier estimate, rad (a calibration drive's, or 0).
        weight: How many samples ``initial`` stands for (0: none, it is used only until
            ``min_samples`` new ones came).
    """

    def __init__(
        self, params: YawCalibrationParams | None = None, initial: float = 0.0, weight: int = 0
    ) -> None:
        self.params = params or YawCalibrationParams()
        check_calibration(initial, weight, self.params, ("camera yaw", "camera yaw weight"))
        self._initial, self._weight = float(initial), weight
        self._window: deque[tuple[float, float, float, float]] = deque()
        self._sum, self._count = 0.0, 0
        self.rejected = 0  # windows that did not count (turning, too short a travel, beyond max_bias)

    @property
    def samples(self) -> int:
        """Samples taken so far (not counting ``weight``)."""
        return self._count

    @property
    def estimate(self) -> float:
        """The yaw the follower corrects for, rad (``initial`` until enough samples)."""
        n = self._count + self._weight
        if self._count == 0 or n < self.params.min_samples:
            return self._initial
        return (self._sum + self._weight * self._initial) / n

    def reset_window(self) -> None:
        """Drop the window being filled (a gap in the track, a clock fault)."""
        self._window.clear()

    def add(self, t: float, leader_o: npt.ArrayLike) -> None:
        """One measured leader pose ``[x, y, theta]`` in O (m, m, rad) at exposure ``t`` (s)."""
        x, y, th = (float(v) for v in np.asarray(leader_o, dtype=np.float64)[:3])
        if not all(math.isfinite(v) for v in (t, x, y, th)):
            return
        w = self._window
        if w and (t <= w[-1][0] or t - w[-1][0] > 0.5 * self.params.window_s):
            w.clear()  # time ran back, or a gap: the window is not one stretch of driving
        w.append((t, x, y, th))
        if t - w[0][0] >= self.params.window_s:
            self._judge()
            w.clear()

    def _judge(self) -> None:
        """Take the full window as a sample if the leader drove straight and far enough."""
        p = self.params
        if len(self._window) < p.min_points:
            self.rejected += 1
            return
        a = np.array(self._window)
        t = a[:, 0] - a[:, 0].mean()
        heading = a[0, 3] + np.array([wrap_angle(float(h - a[0, 3])) for h in a[:, 3]])
        tt = float(t @ t)
        vx, vy, turn = (float(t @ (col - col.mean())) / tt for col in (a[:, 1], a[:, 2], heading))
        span = float(a[-1, 0] - a[0, 0])
        if math.hypot(vx, vy) * span < p.min_travel or abs(turn) * span > p.max_turn:
            self.rejected += 1
            return
        sample = wrap_angle(float(heading.mean()) - math.atan2(vy, vx))
        if abs(sample) > p.max_bias:
            self.rejected += 1
            return
        self._sum += sample
        self._count += 1

    def correct(self, s: npt.ArrayLike) -> FloatArray:
        """A measured relative pose ``[x, y, gamma]`` with the yaw taken out."""
        rel = np.asarray(s, dtype=np.float64)
        d = self.estimate
        if d == 0.0:
            return rel.copy()
        c, sn = math.cos(d), math.sin(d)
        return np.array([c * rel[0] + sn * rel[1], -sn * rel[0] + c * rel[1], wrap_angle(float(rel[2]) - d)])
