"""Formation control law of the follower (paper Sec. III.E, eq. control law).

Frames: everything is in the follower frame F (x forward, y left, z up). The relative pose is
``s = [x_l^f, y_l^f, gamma]`` (m, m, rad) with ``gamma = theta_l - theta_f``; velocities are
``u = [v, omega]`` (m/s, rad/s).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from oisac.core.kinematics import F_matrix, check_positive, check_vector, wrap_angle

__all__ = ["Gains", "HeadingWeight", "VelocityLimits", "control_law", "formation_error"]

FloatArray = npt.NDArray[np.float64]


def _positive(owner: str, obj: object, names: tuple[str, ...]) -> None:
    for name in names:
        check_positive(f"{owner}.{name}", getattr(obj, name))


@dataclass(frozen=True)
class Gains:
    """Diagonal of the gain matrix ``K = diag(k1, k2, k3)`` (SPEC defaults, paper Sec. IV).

    Attributes:
        k1: Gain on ``eps_x``, 1/s.
        k2: Gain on ``eps_y``, 1/s.
        k3: Gain on ``eps_gamma``, 1/s.
    """

    k1: float = 0.5
    k2: float = 0.75
    k3: float = 0.5

    def __post_init__(self) -> None:
        _positive("Gains", self, ("k1", "k2", "k3"))

    def matrix(self) -> FloatArray:
        """``K`` as a (3, 3) float64 array."""
        return np.diag([self.k1, self.k2, self.k3]).astype(np.float64)


@dataclass(frozen=True)
class VelocityLimits:
    """Velocity and acceleration bounds of both robots (paper Assumption 1, SPEC defaults).

    Attributes:
        v_max: Largest ``|v|``, m/s.
        omega_max: Largest ``|omega|``, rad/s.
        dv_max: Largest ``|v_dot|``, m/s^2.
        domega_max: Largest ``|omega_dot|``, rad/s^2.
    """

    v_max: float = 0.6
    omega_max: float = 0.2
    dv_max: float = 0.5
    domega_max: float = 0.2

    def __post_init__(self) -> None:
        _positive("VelocityLimits", self, ("v_max", "omega_max", "dv_max", "domega_max"))

    @property
    def velocity(self) -> FloatArray:
        """``[v_max, omega_max]`` (m/s, rad/s)."""
        return np.array([self.v_max, self.omega_max], dtype=np.float64)

    @property
    def accel(self) -> FloatArray:
        """``[dv_max, domega_max]`` (m/s^2, rad/s^2)."""
        return np.array([self.dv_max, self.domega_max], dtype=np.float64)


@dataclass(frozen=True)
class HeadingWeight:
    """How much the law weighs the heading row against the position rows (our follower's law).

    The follower has two inputs for three errors, so the law is a least-squares solution. The
    paper's (``sigma H``) weighs the three rows alike. Then an error in ``(eps_y, eps_gamma)``
    decays, linearised about a holdable set-point, at the roots of
    ``lambda^2 + (x a + b) lambda + a c = 0`` with ``a = sigma x k2``,
    ``b = sigma (x c + k3)``, ``c = v_l cos(gamma_bar)``: its slow root, about
    ``x k2 c / (x^2 k2 + x c + k3)``, is 0.063 1/s on the circle with a holdable set-point
    (``x = 0.75`` m, ``c = 0.1`` m/s), a time constant of 16 s. A bias ``delta`` of the
    measured bearing and heading (camera yaw, principal point) settles there as a lateral
    error of about ``1.8 delta`` m (per rad): the law trades the heading it cannot hold against
    the lateral position.

    Near the set-point the heading row's weight goes to zero: the position of the leader in F
    then follows ``-K eps`` exactly (``d eps_x / dt = -k1 eps_x``, ``d eps_y / dt = -k2 eps_y``)
    and the heading converges through the kinematics, at ``v_l cos(gamma_bar) / x`` 1/s (7.5 s on
    that circle); a bias ``delta`` settles as about ``(x + v_f / k2) delta`` m. Far from it (a
    set-point step, the start) the rows are weighed alike, as in the paper: a law that insists
    on position while the heading is far off turns hard and takes the leader out of view (the
    U-shape's set-point step lost it for 1 s). The squared weight is
    ``min(1, (eps_gamma / gamma_ref)^2 + (eps_y / y_ref)^2)``, at least ``floor^2``.

    Attributes:
        gamma_ref: Heading error at which the rows are weighed alike, rad.
        y_ref: Lateral error at which the rows are weighed alike, m.
        floor: Smallest weight (keeps the law defined when the leader is beside the
            follower, ``x = 0``), 1.
    """

    gamma_ref: float = 0.2
    y_ref: float = 0.05
    floor: float = 0.05

    def __post_init__(self) -> None:
        _positive("HeadingWeight", self, ("gamma_ref", "y_ref", "floor"))

    def squared(self, eps: FloatArray) -> float:
        """The heading row's squared weight for the error ``eps`` ``[eps_x, eps_y, eps_gamma]``."""
        w2 = (float(eps[2]) / self.gamma_ref) ** 2 + (float(eps[1]) / self.y_ref) ** 2
        return min(1.0, max(self.floor**2, w2))


_DEFAULT_GAINS = Gains()
_DEFAULT_LIMITS = VelocityLimits()


def formation_error(s: npt.ArrayLike, s_bar: npt.ArrayLike) -> FloatArray:
    """Formation error ``eps = s - s_bar`` (paper Sec. III.E) with ``eps_gamma`` wrapped to ``(-pi, pi]``.

    Args:
        s: Relative pose ``[x_l^f, y_l^f, gamma]`` (m, m, rad), follower frame F.
        s_bar: Desired relative pose, same units and frame.

    Returns:
        ``[eps_x, eps_y, eps_gamma]`` (m, m, rad), shape (3,).

    Raises:
        InputError: On a wrong shape or a non-finite value.
    """
    eps = check_vector("s", s, 3) - check_vector("s_bar", s_bar, 3)
    eps[2] = wrap_angle(float(eps[2]))
    return eps


def control_law(
    s: npt.ArrayLike,
    s_bar: npt.ArrayLike,
    u_l_hat: npt.ArrayLike,
    gains: Gains = _DEFAULT_GAINS,
    limits: VelocityLimits = _DEFAULT_LIMITS,
    weight: HeadingWeight | None = None,
) -> FloatArray:
    """Follower velocity ``u_f = sigma H (K eps + F u_l_hat)``, saturated (paper eq. control law).

    ``sigma = 1 / (x^2 + 1)``, ``H = [[1/sigma, x y, y], [0, x, 1]]`` with ``x = x_l^f``,
    ``y = y_l^f`` taken from ``s``, ``K = diag(k1, k2, k3)`` and ``F = F(s)`` of the kinematics.
    ``sigma H`` is the least-squares inverse of the follower's input matrix
    ``G = [[1, -y], [0, x], [0, 1]]`` (``ds/dt = F u_l - G u_f``). With a ``weight`` it is the
    weighted one, ``(G^T W G)^-1 G^T W`` with ``W = diag(1, 1, w^2)`` (:class:`HeadingWeight`):
    ``[[x^2 + w^2, x y, y w^2], [0, x, w^2]] / (x^2 + w^2)``, the paper's at ``w = 1``.
    Afterwards ``v_f`` is clipped to ``[-v_max, v_max]`` and ``omega_f`` to
    ``[-omega_max, omega_max]``, each on its own: this is the paper's "saturated at v_max,
    omega_max" as fixed by SPEC. Acceleration limits are not applied here (see
    :class:`oisac.control.smoother.VelocitySmoother`).

    Args:
        s: Relative pose ``[x_l^f, y_l^f, gamma]`` (m, m, rad), follower frame F.
        s_bar: Desired relative pose, same units and frame.
        u_l_hat: Leader velocity as received, ``[v_l, omega_l]`` (m/s, rad/s).
        gains: ``K``.
        limits: Saturation bounds (only ``v_max`` and ``omega_max`` are used).
        weight: The heading row's weight; None: the paper's law.

    Returns:
        ``u_f = [v_f, omega_f]`` (m/s, rad/s), shape (2,).

    Raises:
        InputError: On a wrong shape or NaN/inf in any input.
    """
    rel = check_vector("s", s, 3)
    u_hat = check_vector("u_l_hat", u_l_hat, 2)
    eps = formation_error(rel, s_bar)
    x, y = float(rel[0]), float(rel[1])
    r = gains.matrix() @ eps + F_matrix(rel) @ u_hat
    if weight is None:
        sigma = 1.0 / (x * x + 1.0)
        h = np.array([[1.0 / sigma, x * y, y], [0.0, x, 1.0]], dtype=np.float64)
        u_f = sigma * (h @ r)
    else:
        w2 = weight.squared(eps)
        d = x * x + w2
        u_f = np.array([r[0] + (x * y * r[1] + y * w2 * r[2]) / d, (x * r[1] + w2 * r[2]) / d])
    return np.clip(u_f, -limits.velocity, limits.velocity)
