"""Unicycle kinematics of the leader and the follower (paper Sec. III.A).

Frames: the world frame W is fixed (x, y in metres, heading theta in radians, counter-clockwise
from W's x axis). The follower frame F has x forward, y left, z up. The leader's pose in F is
``s = [x_l^f, y_l^f, gamma]`` (m, m, rad) with ``gamma = theta_l - theta_f``. Velocities are
``u = [v, omega]`` (m/s, rad/s). Every function here is pure and checks the shapes of its inputs.
"""

from __future__ import annotations

import math
import numbers
from typing import overload

import numpy as np
import numpy.typing as npt

from oisac.errors import InputError

__all__ = [
    "F_matrix",
    "G_matrix",
    "check_positive",
    "check_vector",
    "relative_kinematics",
    "relative_pose",
    "unicycle_advance",
    "unicycle_step",
    "world_leader",
    "wrap_angle",
]

FloatArray = npt.NDArray[np.float64]


def check_vector(name: str, value: npt.ArrayLike, size: int) -> FloatArray:
    """Return ``value`` as a finite float64 vector of shape ``(size,)`` (a new array).

    Args:
        name: Argument name, used in the error message.
        value: Anything numpy can turn into an array.
        size: Required length.

    Raises:
        InputError: If ``value`` is not numeric, has another shape, or holds NaN or inf.
    """
    try:
        arr = np.array(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{name} must be a numeric vector of shape ({size},): {exc}") from exc
    if arr.shape != (size,):
        raise InputError(f"{name} must have shape ({size},), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise InputError(f"{name} must be finite, got {arr.tolist()}")
    return arr


def check_positive(name: str, value: float) -> float:
    """Return ``value`` as a float after checking that it is a positive finite real number.

    Args:
        name: Argument name, used in the error message.
        value: The number.

    Raises:
        InputError: If ``value`` is not a real number (bools included), or is not finite and positive.
    """
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise InputError(f"{name} must be a positive finite number, got {value!r}")
    val = float(value)
    if not (math.isfinite(val) and val > 0.0):
        raise InputError(f"{name} must be a positive finite number, got {value!r}")
    return val


@overload
def wrap_angle(a: float) -> float: ...
@overload
def wrap_angle(a: FloatArray) -> FloatArray: ...


def wrap_angle(a: float | FloatArray) -> float | FloatArray:
    """Wrap an angle (radians) to ``(-pi, pi]``; angles already in range are returned unchanged.

    Args:
        a: Angle or array of angles, radians.

    Returns:
        A float for a scalar input, otherwise a new float64 array of the same shape.
    """
    if isinstance(a, float | int) and not isinstance(a, bool):  # a scalar: the same arithmetic, no arrays
        x = float(a)
        if -math.pi < x <= math.pi:
            return x
        w = math.pi - (math.pi - x) % (2.0 * math.pi)  # Python's % is numpy's mod for floats
        return w + 2.0 * math.pi if w <= -math.pi else w
    arr = np.asarray(a, dtype=np.float64)
    wrapped = np.pi - np.mod(np.pi - arr, 2.0 * np.pi)
    wrapped = np.where(wrapped <= -np.pi, wrapped + 2.0 * np.pi, wrapped)
    out = np.where((arr > -np.pi) & (arr <= np.pi), arr, wrapped)
    if np.ndim(a) == 0 and not isinstance(a, np.ndarray):
        return float(out)
    return np.asarray(out, dtype=np.float64)


def unicycle_step(pose: npt.ArrayLike, u: npt.ArrayLike, dt: float) -> FloatArray:
    """Advance a unicycle with constant velocity for ``dt`` seconds by exact arc integration.

    With ``phi = omega dt`` the robot moves along a circular arc of radius ``v / omega``:
    ``x' = x + v dt cos(theta + phi/2) sinc(phi/2)`` and ``y' = y + v dt sin(theta + phi/2) sinc(phi/2)``
    with ``sinc(z) = sin(z)/z``. This form is exact for every omega and becomes the straight line
    ``v dt (cos theta, sin theta)`` when omega is zero, without a branch or cancellation.

    Args:
        pose: World pose ``[x, y, theta]`` (m, m, rad).
        u: Velocity ``[v, omega]`` (m/s, rad/s), held constant over the step.
        dt: Step length, seconds (positive).

    Returns:
        The new world pose, shape (3,), with theta wrapped to ``(-pi, pi]``.

    Raises:
        InputError: On a wrong shape, a non-finite value or a non-positive ``dt``.
    """
    p = check_vector("pose", pose, 3)
    vel = check_vector("u", u, 2)
    step = check_positive("dt", dt)
    return np.array(unicycle_advance(p[0], p[1], p[2], vel[0], vel[1], step), dtype=np.float64)


def unicycle_advance(
    x: float, y: float, theta: float, v: float, omega: float, dt: float
) -> tuple[float, float, float]:
    """:func:`unicycle_step` on plain floats, unchecked: the simulator's inner loop."""
    half = 0.5 * omega * dt
    chord = v * dt * (math.sin(half) / half if abs(half) > 1e-9 else 1.0 - half * half / 6.0)
    mid = theta + half
    return x + chord * math.cos(mid), y + chord * math.sin(mid), float(wrap_angle(theta + 2.0 * half))


def relative_pose(leader: npt.ArrayLike, follower: npt.ArrayLike) -> FloatArray:
    """Leader pose in the follower frame F: ``s = [x_l^f, y_l^f, gamma]``.

    ``r_l^f = R(theta_f)^T (r_l - r_f)`` (paper's equation for r_l^f) and
    ``gamma = wrap(theta_l - theta_f)``.

    Args:
        leader: Leader world pose ``[x, y, theta]`` (m, m, rad).
        follower: Follower world pose ``[x, y, theta]`` (m, m, rad).

    Returns:
        ``s`` (m, m, rad), shape (3,).
    """
    pl = check_vector("leader", leader, 3)
    pf = check_vector("follower", follower, 3)
    c, s = math.cos(pf[2]), math.sin(pf[2])
    dx, dy = pl[0] - pf[0], pl[1] - pf[1]
    return np.array([c * dx + s * dy, -s * dx + c * dy, wrap_angle(float(pl[2] - pf[2]))], dtype=np.float64)


def world_leader(follower: npt.ArrayLike, s: npt.ArrayLike) -> FloatArray:
    """Leader world pose from the follower's world pose and ``s`` (inverse of :func:`relative_pose`).

    Args:
        follower: Follower world pose ``[x, y, theta]`` (m, m, rad).
        s: Leader pose in F, ``[x_l^f, y_l^f, gamma]`` (m, m, rad).

    Returns:
        Leader world pose ``[x, y, theta]``, shape (3,), theta wrapped to ``(-pi, pi]``.
    """
    pf = check_vector("follower", follower, 3)
    rel = check_vector("s", s, 3)
    c, sn = math.cos(pf[2]), math.sin(pf[2])
    return np.array(
        [
            pf[0] + c * rel[0] - sn * rel[1],
            pf[1] + sn * rel[0] + c * rel[1],
            wrap_angle(float(pf[2] + rel[2])),
        ],
        dtype=np.float64,
    )


def F_matrix(s: npt.ArrayLike) -> FloatArray:  # noqa: N802 - the paper's name
    """Input matrix of the leader's velocity in ``s_dot = F u_l + G u_f``.

    ``F = [[cos gamma, 0], [sin gamma, 0], [0, 1]]``.

    Args:
        s: ``[x_l^f, y_l^f, gamma]`` (m, m, rad).

    Returns:
        F, shape (3, 2); rows map to (m/s, m/s, rad/s) of ``s_dot``.
    """
    g = check_vector("s", s, 3)[2]
    return np.array([[math.cos(g), 0.0], [math.sin(g), 0.0], [0.0, 1.0]], dtype=np.float64)


def G_matrix(s: npt.ArrayLike) -> FloatArray:  # noqa: N802 - the paper's name
    """Input matrix of the follower's velocity in ``s_dot = F u_l + G u_f``.

    ``G = [[-1, y_l^f], [0, -x_l^f], [0, -1]]``.

    Args:
        s: ``[x_l^f, y_l^f, gamma]`` (m, m, rad).

    Returns:
        G, shape (3, 2).
    """
    x, y, _ = check_vector("s", s, 3)
    return np.array([[-1.0, y], [0.0, -x], [0.0, -1.0]], dtype=np.float64)


def relative_kinematics(s: npt.ArrayLike, u_l: npt.ArrayLike, u_f: npt.ArrayLike) -> FloatArray:
    """Time derivative of the relative pose, ``s_dot = F(s) u_l + G(s) u_f`` (paper eq. kinematics).

    Args:
        s: ``[x_l^f, y_l^f, gamma]`` (m, m, rad), in the follower frame F.
        u_l: Leader velocity ``[v_l, omega_l]`` (m/s, rad/s).
        u_f: Follower velocity ``[v_f, omega_f]`` (m/s, rad/s).

    Returns:
        ``s_dot`` (m/s, m/s, rad/s), shape (3,), expressed in the (moving) frame F.
    """
    rel = check_vector("s", s, 3)
    ul = check_vector("u_l", u_l, 2)
    uf = check_vector("u_f", u_f, 2)
    return F_matrix(rel) @ ul + G_matrix(rel) @ uf
