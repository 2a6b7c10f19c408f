"""Visibility constraints of the leader in the follower's camera (paper Sec. III.C).

Frame: the follower frame F (x forward, y left, z up); ``s = [x_l^f, y_l^f, gamma]``
(m, m, rad) with ``gamma = theta_l - theta_f``. The camera's view is a cone about F's x axis.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass

import numpy.typing as npt

from oisac.core.kinematics import check_positive, check_vector
from oisac.errors import InputError

__all__ = ["VisibilityLimits", "VisibilityReport", "check_visibility"]


@dataclass(frozen=True)
class VisibilityLimits:
    """Bounds of the visible region (SPEC defaults, paper Sec. IV).

    Attributes:
        d_max: Largest distance of view, metres.
        alpha_max: Half-angle of the view cone, radians, in ``(0, pi/2)``.
        gamma_max: Largest ``|gamma|`` at which the feature points are identifiable, radians,
            in ``(0, pi/2)`` (paper Assumption 3).
        mu: Collision radius of the leader (SPEC's r), metres, non-negative.
    """

    d_max: float = 1.45
    alpha_max: float = math.pi / 4
    gamma_max: float = math.pi / 3
    mu: float = 0.2

    def __post_init__(self) -> None:
        check_positive("VisibilityLimits.d_max", self.d_max)
        for name in ("alpha_max", "gamma_max"):
            val = check_positive(f"VisibilityLimits.{name}", getattr(self, name))
            if val >= math.pi / 2:
                raise InputError(f"VisibilityLimits.{name} must be below pi/2, got {val!r}")
        mu = self.mu
        if isinstance(mu, bool) or not isinstance(mu, numbers.Real) or not (math.isfinite(mu) and mu >= 0):
            raise InputError(f"VisibilityLimits.mu must be finite and non-negative, got {self.mu!r}")

    @property
    def x_min(self) -> float:
        """Exclusive lower bound on ``x_l^f``: ``2 mu cos(alpha_max - pi/6)``, metres."""
        return 2.0 * self.mu * math.cos(self.alpha_max - math.pi / 6)

    @property
    def x_max(self) -> float:
        """Inclusive upper bound on ``x_l^f``: ``d_max - mu``, metres."""
        return self.d_max - self.mu

    def alpha_bound(self, x: float) -> float:
        """Largest allowed ``|alpha|`` at ``x = x_l^f`` (m): ``atan((x sin a_max - mu) / (x cos a_max))``.

        Computed as ``atan2`` of the same numerator and denominator, which equals the paper's
        arctan for ``x > 0`` and is negative (nothing is visible) for ``x <= 0``. Radians.
        """
        return math.atan2(x * math.sin(self.alpha_max) - self.mu, x * math.cos(self.alpha_max))


@dataclass(frozen=True)
class VisibilityReport:
    """Which visibility conditions of Sec. III.C hold for one relative pose.

    Each margin is positive (or zero for the inclusive bounds) when its condition holds.

    Attributes:
        alpha: Bearing of the leader's origin, ``atan2(y_l^f, x_l^f)``, radians.
        alpha_bound: Largest allowed ``|alpha|`` at this ``x_l^f``, radians.
        x_min_ok: ``2 mu cos(alpha_max - pi/6) < x_l^f``.
        x_max_ok: ``x_l^f <= d_max - mu``.
        bearing_ok: ``|alpha| <= alpha_bound``.
        gamma_ok: ``|gamma| < gamma_max``.
        ok: All four conditions hold.
        x_min_margin: ``x_l^f - x_min``, metres (strict: must be > 0).
        x_max_margin: ``x_max - x_l^f``, metres (must be >= 0).
        alpha_margin: ``alpha_bound - |alpha|``, radians (must be >= 0).
        gamma_margin: ``gamma_max - |gamma|``, radians (strict: must be > 0).
    """

    alpha: float
    alpha_bound: float
    x_min_ok: bool
    x_max_ok: bool
    bearing_ok: bool
    gamma_ok: bool
    ok: bool
    x_min_margin: float
    x_max_margin: float
    alpha_margin: float
    gamma_margin: float


_DEFAULT_LIMITS = VisibilityLimits()


def check_visibility(s: npt.ArrayLike, limits: VisibilityLimits = _DEFAULT_LIMITS) -> VisibilityReport:
    """Check the paper's visibility conditions (Sec. III.C) and Assumption 3 for ``s``.

    Conditions: ``2 mu cos(alpha_max - pi/6) < x_l^f <= d_max - mu``,
    ``|alpha| <= atan((x_l^f sin alpha_max - mu) / (x_l^f cos alpha_max))`` and ``|gamma| < gamma_max``.

    Args:
        s: Relative pose ``[x_l^f, y_l^f, gamma]`` (m, m, rad), follower frame F. ``gamma`` is
            used as given (wrap it first if needed).
        limits: The bounds.

    Returns:
        The report.

    Raises:
        InputError: On a wrong shape or a non-finite value.
    """
    x, y, gamma = (float(v) for v in check_vector("s", s, 3))
    alpha = math.atan2(y, x)
    bound = limits.alpha_bound(x)
    x_min_margin = x - limits.x_min
    x_max_margin = limits.x_max - x
    alpha_margin = bound - abs(alpha)
    gamma_margin = limits.gamma_max - abs(gamma)
    flags = (x_min_margin > 0.0, x_max_margin >= 0.0, alpha_margin >= 0.0, gamma_margin > 0.0)
    return VisibilityReport(
        alpha=alpha,
        alpha_bound=bound,
        x_min_ok=flags[0],
        x_max_ok=flags[1],
        bearing_ok=flags[2],
        gamma_ok=flags[3],
        ok=all(flags),
        x_min_margin=x_min_margin,
        x_max_margin=x_max_margin,
        alpha_margin=alpha_margin,
        gamma_margin=gamma_margin,
    )
