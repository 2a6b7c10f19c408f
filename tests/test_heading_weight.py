"""The weighted control law (our follower's): closed-form identities and the decay rates it claims."""

from __future__ import annotations

import math

import numpy as np
import pytest

from oisac.control.law import HeadingWeight, control_law, formation_error
from oisac.core.kinematics import F_matrix, relative_pose, unicycle_step, world_leader
from oisac.errors import InputError

U_CIRCLE = (0.125, 0.1)
X_BAR = 0.75
GAMMA_BAR = math.asin(X_BAR * U_CIRCLE[1] / U_CIRCLE[0])  # holdable: x_bar omega = v sin(gamma_bar)
S_BAR = np.array([X_BAR, 0.0, GAMMA_BAR])
K = np.diag([0.5, 0.75, 0.5])
WIDE = 1e6  # limits that never saturate


class _Wide:
    velocity = np.array([WIDE, WIDE])


def _weighted_lstsq(s: np.ndarray, s_bar: np.ndarray, u_l: np.ndarray, w2: float) -> np.ndarray:
    """argmin_u |W^(1/2) (G u - r)| by numpy's least squares, G the follower's input matrix."""
    x, y = s[0], s[1]
    g = np.array([[1.0, -y], [0.0, x], [0.0, 1.0]])
    r = K @ formation_error(s, s_bar) + F_matrix(s) @ u_l
    sw = np.sqrt(np.array([1.0, 1.0, w2]))
    return np.linalg.lstsq(g * sw[:, None], r * sw, rcond=None)[0]


@pytest.mark.parametrize("seed", range(5))
def test_weighted_law_is_the_weighted_least_squares_inverse(seed: int) -> None:
    rng = np.random.default_rng(seed)
    weight = HeadingWeight()
    for _ in range(50):
        s = np.array([rng.uniform(0.3, 2.0), rng.uniform(-0.5, 0.5), rng.uniform(-1.0, 1.0)])
        s_bar = np.array([rng.uniform(0.5, 1.0), rng.uniform(-0.2, 0.2), rng.uniform(-0.6, 0.6)])
        u_l = np.array([rng.uniform(-0.5, 0.5), rng.uniform(-0.2, 0.2)])
        w2 = weight.squared(formation_error(s, s_bar))
        got = control_law(s, s_bar, u_l, limits=_Wide(), weight=weight)  # type: ignore[arg-type]
        np.testing.assert_allclose(got, _weighted_lstsq(s, s_bar, u_l, w2), rtol=1e-9, atol=1e-12)


def test_full_weight_is_the_papers_law() -> None:
    s, u_l = np.array([1.25, -0.3, 0.0]), np.array(U_CIRCLE)
    assert HeadingWeight().squared(formation_error(s, S_BAR)) == 1.0  # far from the set-point
    np.testing.assert_allclose(
        control_law(s, S_BAR, u_l, weight=HeadingWeight()), control_law(s, S_BAR, u_l), rtol=1e-14, atol=1e-15
    )


def test_weight_schedule_values() -> None:
    w = HeadingWeight(gamma_ref=0.2, y_ref=0.05, floor=0.05)
    assert w.squared(np.zeros(3)) == pytest.approx(0.0025)
    assert w.squared(np.array([0.3, 0.0, 0.1])) == pytest.approx(0.25)  # eps_x does not count
    assert w.squared(np.array([0.0, 0.025, 0.1])) == pytest.approx(0.5)
    assert w.squared(np.array([0.0, 0.2, 0.0])) == 1.0
    with pytest.raises(InputError):
        HeadingWeight(gamma_ref=0.0)


def _kinematic_run(
    weight: HeadingWeight | None, s0: np.ndarray, t_end: float, dt: float = 0.01
) -> np.ndarray:
    """True errors of an exact-kinematics closed loop on the holdable circle (no camera, no limits)."""
    follower = np.zeros(3)
    leader = world_leader(follower, s0)
    out = []
    for _ in range(round(t_end / dt)):
        s = relative_pose(leader, follower)
        out.append(formation_error(s, S_BAR))
        u_f = control_law(s, S_BAR, U_CIRCLE, limits=_Wide(), weight=weight)  # type: ignore[arg-type]
        leader = unicycle_step(leader, U_CIRCLE, dt)
        follower = unicycle_step(follower, u_f, dt)
    return np.array(out)


def _papers_slow_mode() -> tuple[float, np.ndarray]:
    """The paper's law's slow root and its direction in (eps_x, eps_y, eps_gamma), in closed form."""
    x, c = X_BAR, U_CIRCLE[0] * math.cos(GAMMA_BAR)
    sigma = 1 / (1 + x * x)
    a, b = sigma * x * K[1, 1], sigma * (x * c + K[2, 2])
    lam = (-(x * a + b) + math.sqrt((x * a + b) ** 2 - 4 * a * c)) / 2
    return lam, np.array([0.0, -(b + lam) / a, 1.0])


def test_papers_law_has_the_slow_mode_of_its_docstring() -> None:
    lam, direction = _papers_slow_mode()
    assert -1 / lam == pytest.approx(16.0, abs=0.1)  # the docstring's 0.063 1/s
    eps = _kinematic_run(None, S_BAR + 0.01 * direction, 20.0)
    measured = math.log(abs(eps[-1, 1]) / abs(eps[0, 1])) / 19.99
    assert measured == pytest.approx(lam, rel=0.05)


def test_weighted_law_holds_the_position_and_lets_the_heading_follow() -> None:
    # the same start: the position errors go at the gains' rates, the heading through the
    # kinematics at v cos(gamma_bar) / x (7.5 s), faster than the paper's 16 s
    _, direction = _papers_slow_mode()
    eps = _kinematic_run(HeadingWeight(floor=1e-3), S_BAR + 0.01 * direction, 20.0)
    assert np.abs(eps[-1, :2]).max() < 1e-4
    paper = _kinematic_run(None, S_BAR + 0.01 * direction, 20.0)
    assert np.abs(eps[-1, :2]).max() < 0.05 * np.abs(paper[-1, :2]).max()
    assert abs(eps[-1, 2]) < abs(paper[-1, 2])
    rate = U_CIRCLE[0] * math.cos(GAMMA_BAR) / X_BAR
    k = round(10.0 / 0.01)
    measured = -math.log(abs(eps[k + 500, 2]) / abs(eps[k, 2])) / 5.0
    assert measured == pytest.approx(rate, rel=0.05)


def test_weighted_law_from_the_papers_start_converges_within_30_s() -> None:
    eps = _kinematic_run(HeadingWeight(), np.array([1.25, -0.3, 0.0]), 30.0)
    paper = _kinematic_run(None, np.array([1.25, -0.3, 0.0]), 30.0)
    assert np.abs(eps[-1, :2]).max() < 1e-3 and abs(eps[-1, 2]) < 0.01
    assert np.abs(paper[-1, :2]).max() > 5e-3  # the paper's slow mode is still there
