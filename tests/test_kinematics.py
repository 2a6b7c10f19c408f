"""Tests of the unicycle and relative kinematics (oisac.core.kinematics), against closed forms."""

from __future__ import annotations

import math

import numpy as np
import pytest

from oisac.core.kinematics import (
    F_matrix,
    G_matrix,
    relative_kinematics,
    relative_pose,
    unicycle_step,
    world_leader,
    wrap_angle,
)
from oisac.errors import InputError


def exact_arc(pose0: np.ndarray, v: float, omega: float, t: float) -> np.ndarray:
    """Closed-form pose after ``t`` s on the circle of radius v/omega (or the straight line)."""
    x0, y0, th0 = pose0
    if omega == 0.0:
        return np.array([x0 + v * t * math.cos(th0), y0 + v * t * math.sin(th0), th0])
    r = v / omega
    cx, cy = x0 - r * math.sin(th0), y0 + r * math.cos(th0)
    th = th0 + omega * t
    return np.array([cx + r * math.sin(th), cy - r * math.cos(th), wrap_angle(th)])


def integrate(pose: np.ndarray, u: tuple[float, float], dt: float, steps: int) -> np.ndarray:
    for _ in range(steps):
        pose = unicycle_step(pose, u, dt)
    return pose


def angle_diff(a: float, b: float) -> float:
    return abs(wrap_angle(a - b))


# --- wrap_angle -------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("a", "expected"),
    [
        (0.0, 0.0),
        (math.pi, math.pi),
        (-math.pi, math.pi),
        (3 * math.pi, math.pi),
        (2 * math.pi - 0.1, -0.1),
        (-2 * math.pi + 0.1, 0.1),
        (7.0, 7.0 - 2 * math.pi),
        (-7.0, -7.0 + 2 * math.pi),
    ],
)
def test_wrap_angle_values(a: float, expected: float) -> None:
    out = wrap_angle(a)
    assert isinstance(out, float)
    assert out == pytest.approx(expected, abs=1e-12)
    assert -math.pi < out <= math.pi


def test_wrap_angle_keeps_in_range_values_exactly_and_handles_arrays() -> None:
    assert wrap_angle(1e-300) == 1e-300
    assert wrap_angle(-3.0) == -3.0
    a = np.array([0.1, 4.0, -4.0, math.pi, -math.pi, 100.0])
    out = wrap_angle(a)
    assert isinstance(out, np.ndarray)
    assert out.shape == a.shape
    assert np.all((out > -math.pi) & (out <= math.pi))
    np.testing.assert_allclose(np.cos(out), np.cos(a), atol=1e-12)
    np.testing.assert_allclose(np.sin(out), np.sin(a), atol=1e-12)


# --- unicycle_step ----------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("v", "omega"), [(0.5, 0.3), (0.125, 0.1), (-0.4, 0.2), (0.3, -0.7), (0.6, 2.0), (0.0, 0.5)]
)
def test_unicycle_step_follows_the_exact_circle(v: float, omega: float) -> None:
    pose0 = np.array([0.3, -0.2, 0.4])
    dt, steps = 0.01, 2000
    got = integrate(pose0, (v, omega), dt, steps)
    want = exact_arc(pose0, v, omega, dt * steps)
    np.testing.assert_allclose(got[:2], want[:2], rtol=0, atol=1e-12)
    assert angle_diff(got[2], want[2]) < 1e-12


def test_unicycle_step_is_exact_for_one_long_step() -> None:
    pose0 = np.array([-1.0, 2.0, -2.5])
    got = unicycle_step(pose0, (0.7, 1.5), 3.0)
    want = exact_arc(pose0, 0.7, 1.5, 3.0)
    np.testing.assert_allclose(got[:2], want[:2], atol=1e-14)
    assert angle_diff(got[2], want[2]) < 1e-14


def test_unicycle_step_straight_line_when_omega_is_zero() -> None:
    pose0 = np.array([1.0, -1.0, 0.7])
    got = integrate(pose0, (0.3, 0.0), 0.1, 500)
    np.testing.assert_allclose(got, exact_arc(pose0, 0.3, 0.0, 50.0), atol=1e-12)
    assert got[2] == 0.7


def test_unicycle_step_is_continuous_at_tiny_omega() -> None:
    pose0 = np.array([0.0, 0.0, 0.2])
    straight = unicycle_step(pose0, (0.5, 0.0), 0.1)
    tiny = unicycle_step(pose0, (0.5, 1e-13), 0.1)
    np.testing.assert_allclose(tiny, straight, atol=1e-14)


def test_unicycle_step_wraps_theta() -> None:
    out = unicycle_step([0.0, 0.0, 3.0], (0.0, 1.0), 0.5)
    assert out[2] == pytest.approx(3.5 - 2 * math.pi, abs=1e-15)


# --- relative pose ----------------------------------------------------------------------------


def test_relative_pose_hand_cases() -> None:
    follower = [1.0, 1.0, math.pi / 2]  # facing world +y
    ahead = relative_pose([1.0, 3.0, math.pi / 2 + 0.3], follower)
    np.testing.assert_allclose(ahead, [2.0, 0.0, 0.3], atol=1e-15)
    left = relative_pose([0.0, 1.0, -math.pi / 2], follower)  # world -x is the follower's left
    np.testing.assert_allclose(left, [0.0, 1.0, math.pi], atol=1e-15)
    behind_right = relative_pose([2.0, 0.0, 0.0], follower)
    np.testing.assert_allclose(behind_right, [-1.0, -1.0, -math.pi / 2], atol=1e-15)


def test_relative_pose_world_leader_round_trip() -> None:
    rng = np.random.default_rng(11)
    for _ in range(200):
        follower = np.array([*rng.uniform(-5, 5, 2), rng.uniform(-math.pi, math.pi)])
        leader = np.array([*rng.uniform(-5, 5, 2), rng.uniform(-math.pi, math.pi)])
        s = relative_pose(leader, follower)
        assert -math.pi < s[2] <= math.pi
        back = world_leader(follower, s)
        np.testing.assert_allclose(back[:2], leader[:2], atol=1e-12)
        assert angle_diff(back[2], leader[2]) < 1e-12
        np.testing.assert_allclose(relative_pose(back, follower), s, atol=1e-12)


# --- relative kinematics ----------------------------------------------------------------------


def test_f_and_g_matrices() -> None:
    s = [0.8, -0.3, 0.5]
    np.testing.assert_array_equal(F_matrix(s), [[math.cos(0.5), 0.0], [math.sin(0.5), 0.0], [0.0, 1.0]])
    np.testing.assert_array_equal(G_matrix(s), [[-1.0, -0.3], [0.0, -0.8], [0.0, -1.0]])


@pytest.mark.parametrize(
    ("u_l", "u_f", "s0"),
    [
        ((0.125, 0.1), (0.3, -0.15), (1.25, -0.3, 0.0)),
        ((0.4, -0.2), (0.1, 0.2), (0.7, 0.2, 0.9)),
        ((0.0, 0.0), (0.5, 0.3), (1.0, 0.5, -2.0)),
    ],
)
def test_relative_kinematics_matches_finite_difference(
    u_l: tuple[float, float], u_f: tuple[float, float], s0: tuple[float, float, float]
) -> None:
    follower = np.array([0.4, -0.6, 1.1])
    leader = world_leader(follower, s0)
    h = 1e-4
    plus = relative_pose(unicycle_step(leader, u_l, h), unicycle_step(follower, u_f, h))
    minus = relative_pose(
        unicycle_step(leader, (-u_l[0], -u_l[1]), h), unicycle_step(follower, (-u_f[0], -u_f[1]), h)
    )
    fd = (plus - minus) / (2 * h)
    fd[2] = wrap_angle(float(plus[2] - minus[2])) / (2 * h)
    np.testing.assert_allclose(relative_kinematics(s0, u_l, u_f), fd, atol=1e-6)


# --- input checks -----------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("pose", "u", "dt", "word"),
    [
        ([0.0, 0.0], (0.1, 0.0), 0.1, "pose"),
        ([[0.0, 0.0, 0.0]], (0.1, 0.0), 0.1, "pose"),
        ([0.0, math.nan, 0.0], (0.1, 0.0), 0.1, "pose"),
        (["a", 0.0, 0.0], (0.1, 0.0), 0.1, "pose"),
        ([0.0, 0.0, 0.0], (0.1, 0.0, 0.0), 0.1, "u"),
        ([0.0, 0.0, 0.0], (math.inf, 0.0), 0.1, "u"),
        ([0.0, 0.0, 0.0], (0.1, 0.0), 0.0, "dt"),
        ([0.0, 0.0, 0.0], (0.1, 0.0), -0.1, "dt"),
        ([0.0, 0.0, 0.0], (0.1, 0.0), math.nan, "dt"),
    ],
)
def test_unicycle_step_rejects_bad_input(pose: object, u: object, dt: float, word: str) -> None:
    with pytest.raises(InputError, match=word):
        unicycle_step(pose, u, dt)  # type: ignore[arg-type]


def test_relative_functions_reject_bad_shapes() -> None:
    with pytest.raises(InputError, match="leader"):
        relative_pose([0.0, 0.0], [0.0, 0.0, 0.0])
    with pytest.raises(InputError, match="follower"):
        relative_pose([0.0, 0.0, 0.0], np.zeros((3, 1)))
    with pytest.raises(InputError, match="s"):
        world_leader([0.0, 0.0, 0.0], [1.0, 2.0])
    with pytest.raises(InputError, match="u_l"):
        relative_kinematics([1.0, 0.0, 0.0], [0.1], [0.0, 0.0])
    with pytest.raises(InputError, match="u_f"):
        relative_kinematics([1.0, 0.0, 0.0], [0.1, 0.0], [0.0, math.nan])
    with pytest.raises(InputError, match="s"):
        F_matrix([1.0, 0.0])
    with pytest.raises(InputError, match="s"):
        G_matrix([1.0, 0.0, 0.0, 0.0])
