"""EKF of the leader's pose and velocity from the follower's own measurements (SPEC "EKF benchmark").

State ``[x_l^f, y_l^f, gamma, v_l, omega_l]``: the leader's pose in the follower frame F (x forward,
y left, metres; ``gamma = theta_l - theta_f``, radians) and the leader's linear (m/s) and angular
(rad/s) velocity, modelled as a random walk. The follower knows its own command
``u_f = [v_f, omega_f]`` and measures the leader's pose ``s = [x_l^f, y_l^f, gamma]``.

Prediction integrates the relative kinematics ``s_dot = F(s) u_l + G(s) u_f`` (paper Sec. III)
exactly for velocities held constant over the step: both robots drive circular arcs, and the new
relative pose is ``A_f^-1 * s * A_l`` in SE(2), with ``A_i`` robot i's own arc displacement.
The Jacobian is analytic.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np
import numpy.typing as npt

from oisac.core.kinematics import check_vector, wrap_angle
from oisac.errors import InputError
from oisac.estimation.ekf import EkfModel, ExtendedKalmanFilter

__all__ = ["LeaderEkf", "LeaderEkfSettings"]

_SMALL_TURN = 1e-3  # |omega * dt| below which the arc uses its Taylor series, rad


@dataclass(frozen=True)
class LeaderEkfSettings:
    """Noise settings of :class:`LeaderEkf`; all must be positive and finite.

    Attributes:
        q_v: Random-walk spectral density of v_l, (m/s^2)^2/Hz (so ``Q_vv = q_v * dt``).
        q_omega: Random-walk spectral density of omega_l, (rad/s^2)^2/Hz.
        q_pose: Small process-noise density on x, y (m^2/s) and gamma (rad^2/s), for model error.
        r_xy: Measurement standard deviation of x_l^f and y_l^f, metres.
        r_gamma: Measurement standard deviation of gamma, radians.
        v0_std: Initial standard deviation of v_l when no P0 is given, m/s (SPEC v_max).
        omega0_std: Initial standard deviation of omega_l when no P0 is given, rad/s (SPEC omega_max).
    """

    q_v: float = 0.05
    q_omega: float = 0.02
    q_pose: float = 1e-5
    r_xy: float = 0.01
    r_gamma: float = 0.02
    v0_std: float = 0.6
    omega0_std: float = 0.2

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise InputError(f"LeaderEkfSettings.{f.name} must be a number, got {value!r}")
            if not (math.isfinite(value) and value > 0.0):
                raise InputError(f"LeaderEkfSettings.{f.name} must be positive and finite, got {value!r}")

    def measurement_covariance(self) -> np.ndarray:
        """Measurement covariance of ``[x, y, gamma]``, (3, 3), m^2 and rad^2."""
        return np.diag([self.r_xy**2, self.r_xy**2, self.r_gamma**2])

    def process_covariance(self, x: np.ndarray, dt: float) -> np.ndarray:
        """Process covariance over ``dt`` seconds at state ``x``, (5, 5).

        The white noise driving the velocities also moves the pose during the step; the
        covariance is ``integral_0^dt (I + A t) Qc (I + A t)^T dt'`` with A the continuous
        Jacobian of the leader's part of the kinematics (second order in dt) and
        ``Qc = diag(q_pose, q_pose, q_pose, q_v, q_omega)``. ``Q_vv = q_v * dt`` exactly.
        """
        g, v = float(x[2]), float(x[3])
        c, s = math.cos(g), math.sin(g)
        a = np.zeros((5, 5))
        a[0, 2], a[1, 2] = -v * s, v * c
        a[0, 3], a[1, 3] = c, s
        a[2, 4] = 1.0
        qc = np.diag([self.q_pose, self.q_pose, self.q_pose, self.q_v, self.q_omega])
        aq = a @ qc
        q = qc * dt + (aq + aq.T) * (dt**2 / 2.0) + aq @ a.T * (dt**3 / 3.0)
        return np.asarray(0.5 * (q + q.T))


def _arc(w: float, dt: float) -> tuple[float, float, float, float]:
    """Unit-speed arc over ``dt``: body-frame displacement per unit v and its derivative in w.

    Returns:
        ``(a, b, da/dw, db/dw)`` with the displacement ``v * (a, b)`` in the robot's own frame at the
        start of the step, ``a = sin(w dt) / w``, ``b = (1 - cos(w dt)) / w`` (seconds), their
        derivatives in seconds^2.
    """
    th = w * dt
    if abs(th) < _SMALL_TURN:
        t2 = th * th
        a = dt * (1.0 - t2 / 6.0 + t2 * t2 / 120.0)
        b = dt * (th / 2.0 - th * t2 / 24.0)
        da = dt * dt * (-th / 3.0 + th * t2 / 30.0)
        db = dt * dt * (0.5 - t2 / 8.0)
        return a, b, da, db
    st, ct = math.sin(th), math.cos(th)
    a = st / w
    b = (1.0 - ct) / w
    return a, b, (dt * ct - a) / w, (dt * st - b) / w


def _transition(x: np.ndarray, u_f: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact state after ``dt`` seconds with both velocities constant, and its Jacobian in x."""
    px, py, g, v, w = (float(e) for e in x)
    vf, wf = float(u_f[0]), float(u_f[1])
    al, bl, dal, dbl = _arc(w, dt)
    af, bf, _, _ = _arc(wf, dt)
    c, s = math.cos(g), math.sin(g)
    # leader's arc expressed in F at the start of the step, minus the follower's own arc
    dlx, dly = c * al - s * bl, s * al + c * bl
    qx = px + v * dlx - vf * af
    qy = py + v * dly - vf * bf
    phi = wf * dt
    cf, sf = math.cos(phi), math.sin(phi)
    rot = np.array([[cf, sf], [-sf, cf]])  # F(start) -> F(end)
    x_new = np.empty(5)
    x_new[:2] = rot @ np.array([qx, qy])
    x_new[2] = g + (w - wf) * dt
    x_new[3:] = (v, w)
    dq = np.array(
        [
            [1.0, 0.0, -v * dly, dlx, v * (c * dal - s * dbl)],
            [0.0, 1.0, v * dlx, dly, v * (s * dal + c * dbl)],
        ]
    )
    jac = np.eye(5)
    jac[:2, :] = rot @ dq
    jac[2, 4] = dt
    return x_new, jac


def _f(x: np.ndarray, u: np.ndarray, dt: float) -> np.ndarray:
    return _transition(x, u, dt)[0]


def _f_jacobian(x: np.ndarray, u: np.ndarray, dt: float) -> np.ndarray:
    return _transition(x, u, dt)[1]


def _h(x: np.ndarray) -> np.ndarray:
    return np.asarray(x[:3], dtype=np.float64).copy()


_H = np.hstack([np.eye(3), np.zeros((3, 2))])
_H.setflags(write=False)


def _h_jacobian(x: np.ndarray) -> np.ndarray:
    return _H.copy()


def _residual(z: np.ndarray, z_pred: np.ndarray) -> np.ndarray:
    y = np.asarray(z - z_pred, dtype=np.float64)
    y[2] = float(wrap_angle(y[2]))
    return y


def _normalise(x: np.ndarray) -> np.ndarray:
    out = np.array(x, dtype=np.float64)
    out[2] = float(wrap_angle(out[2]))
    return out


class LeaderEkf:
    """Estimate of the leader's pose in F and its velocity from the follower's pose measurements.

    Args:
        settings: Noise settings.
        s0: Initial leader pose in F ``[x_l^f, y_l^f, gamma]``, metres and radians.
        u_l0: Initial guess of the leader velocity ``[v_l, omega_l]``, m/s and rad/s.
        P0: Initial covariance, (5, 5); if None, the measurement variances on the pose and
            ``v0_std^2``, ``omega0_std^2`` on the velocities.
    """

    def __init__(
        self,
        settings: LeaderEkfSettings,
        s0: npt.ArrayLike,
        u_l0: npt.ArrayLike = (0.0, 0.0),
        P0: npt.ArrayLike | None = None,  # noqa: N803
    ) -> None:
        if not isinstance(settings, LeaderEkfSettings):
            raise InputError(f"settings must be LeaderEkfSettings, got {type(settings).__name__}")
        s = check_vector("s0", s0, 3)
        u = check_vector("u_l0", u_l0, 2)
        p0 = P0
        if p0 is None:
            p0 = np.diag(
                [
                    settings.r_xy**2,
                    settings.r_xy**2,
                    settings.r_gamma**2,
                    settings.v0_std**2,
                    settings.omega0_std**2,
                ]
            )
        self._settings = settings
        model = EkfModel(
            f=_f,
            f_jacobian=_f_jacobian,
            h=_h,
            h_jacobian=_h_jacobian,
            Q=settings.process_covariance,
            R=settings.measurement_covariance(),
            residual=_residual,
            normalise=_normalise,
        )
        self._filter = ExtendedKalmanFilter(model, np.concatenate([s, u]), p0)

    @property
    def settings(self) -> LeaderEkfSettings:
        """The frozen noise settings."""
        return self._settings

    @property
    def filter(self) -> ExtendedKalmanFilter:
        """The underlying filter (for inspection of P, innovation, NIS)."""
        return self._filter

    @property
    def state(self) -> np.ndarray:
        """``[x_l^f, y_l^f, gamma, v_l, omega_l]``, (5,), metres, radians, m/s, rad/s."""
        return self._filter.x

    @property
    def pose(self) -> np.ndarray:
        """Leader pose in F ``[x_l^f, y_l^f, gamma]``, (3,), metres and radians."""
        return self._filter.x[:3]

    @property
    def leader_velocity(self) -> np.ndarray:
        """Leader velocity ``[v_l, omega_l]``, (2,), m/s and rad/s."""
        return self._filter.x[3:]

    def predict(self, u_f: npt.ArrayLike, dt: float) -> None:
        """Propagate over ``dt`` seconds with the follower's command ``u_f = [v_f, omega_f]`` held.

        Args:
            u_f: Follower command, m/s and rad/s, applied over the whole step.
            dt: Step length, seconds, positive.
        """
        self._filter.predict(check_vector("u_f", u_f, 2), dt)

    def update(self, s_measured: npt.ArrayLike) -> np.ndarray:
        """Correct with a measured leader pose in F ``[x_l^f, y_l^f, gamma]`` (metres, radians).

        Returns:
            The innovation, (3,), with its gamma component wrapped into (-pi, pi].
        """
        return self._filter.update(check_vector("s_measured", s_measured, 3))
