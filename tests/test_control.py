"""Tests of the follower's control law, smoother, plausibility gate and visibility checks."""

from __future__ import annotations

import math

import numpy as np
import pytest

from oisac.control.gate import PlausibilityGate
from oisac.control.law import Gains, VelocityLimits, control_law, formation_error
from oisac.control.smoother import VelocitySmoother
from oisac.control.visibility import VisibilityLimits, check_visibility
from oisac.core.kinematics import F_matrix, relative_pose, unicycle_step, world_leader
from oisac.errors import InputError

# Paper experiment 1: leader on a circle, s0 and s_bar as printed.
UL_CIRCLE = (0.125, 0.1)
S0 = (1.25, -0.3, 0.0)
S_BAR_EXP1 = np.array([0.75, 0.0, math.pi / 6])
# With eps_x -> 0, a constant relative pose on this circle needs x_bar * omega_l = v_l * sin(gamma).
GAMMA_FEASIBLE = math.asin(0.75 * UL_CIRCLE[1] / UL_CIRCLE[0])


def expanded_law(
    s: tuple[float, float, float], s_bar: tuple[float, float, float], u: tuple[float, float]
) -> np.ndarray:
    """The control law written out component by component (no matrices), default gains."""
    k1, k2, k3 = 0.5, 0.75, 0.5
    x, y, g = s
    ex, ey, eg = s[0] - s_bar[0], s[1] - s_bar[1], s[2] - s_bar[2]
    sigma = 1.0 / (x * x + 1.0)
    a = k1 * ex + u[0] * math.cos(g)
    b = k2 * ey + u[0] * math.sin(g)
    c = k3 * eg + u[1]
    return np.array([a + sigma * (x * y * b + y * c), sigma * (x * b + c)])


def closed_loop(
    s_bar: np.ndarray,
    t_end: float = 60.0,
    dt: float = 0.01,
    u_l: tuple[float, float] = UL_CIRCLE,
    control_every: int = 1,
    smoother: VelocitySmoother | None = None,
    gate: PlausibilityGate | None = None,
) -> np.ndarray:
    """True formation errors at every integration step (exact leader velocity given to the law)."""
    follower = np.zeros(3)
    leader = world_leader(follower, S0)
    u_f = np.zeros(2)
    steps = round(t_end / dt)
    eps = np.empty((steps + 1, 3))
    for k in range(steps):
        s = relative_pose(leader, follower)
        eps[k] = formation_error(s, s_bar)
        if k % control_every == 0:
            u_hat = gate.step(u_l) if gate is not None else np.asarray(u_l)
            u_f = control_law(s, s_bar, u_hat)
            if smoother is not None:
                u_f = smoother.step(u_f)
        leader = unicycle_step(leader, u_l, dt)
        follower = unicycle_step(follower, u_f, dt)
    eps[steps] = formation_error(relative_pose(leader, follower), s_bar)
    return eps


# --- formation error and law ------------------------------------------------------------------


def test_formation_error_wraps_gamma() -> None:
    np.testing.assert_allclose(
        formation_error([0, 0, 2 * math.pi - 0.1], [0, 0, 0]), [0, 0, -0.1], atol=1e-15
    )
    np.testing.assert_allclose(
        formation_error([1.0, 0.5, 3.0], [0.75, 0.0, -3.0]), [0.25, 0.5, 6.0 - 2 * math.pi], atol=1e-15
    )
    assert formation_error([0, 0, math.pi], [0, 0, -math.pi])[2] == 0.0


def test_control_law_hand_value_experiment1_start() -> None:
    # sigma = 1/2.5625; a = 0.375, b = -0.225, c = 0.1 - pi/12, worked by hand:
    # v_f = 0.375 + sigma (0.084375 - 0.3 c) = 0.4268692, omega_f = sigma (-0.28125 + c) = -0.1728973
    u = control_law(S0, S_BAR_EXP1, UL_CIRCLE)
    np.testing.assert_allclose(u, [0.42686920, -0.17289732], atol=1e-8)
    np.testing.assert_allclose(u, expanded_law(S0, tuple(S_BAR_EXP1), UL_CIRCLE), atol=1e-15)


def test_control_law_hand_value_second_state() -> None:
    s, s_bar, u_hat = (0.5, 0.2, 0.4), (0.6, 0.1, 0.2), (0.3, -0.05)
    # sigma = 0.8; a = -0.05 + 0.3 cos 0.4 = 0.2263183, b = 0.075 + 0.3 sin 0.4 = 0.1918255, c = 0.05
    a, b, c = -0.05 + 0.3 * math.cos(0.4), 0.075 + 0.3 * math.sin(0.4), 0.05
    want = [a + 0.8 * (0.1 * b + 0.2 * c), 0.8 * (0.5 * b + c)]
    np.testing.assert_allclose(control_law(s, s_bar, u_hat), want, atol=1e-15)
    np.testing.assert_allclose(want, [0.24966434, 0.11673020], atol=1e-8)


def test_control_law_at_zero_error_is_sigma_h_f_u() -> None:
    s, u_l = np.array([0.9, -0.1, 0.2]), np.array([0.2, 0.05])
    x, y = s[0], s[1]
    sigma = 1 / (x * x + 1)
    h = np.array([[1 / sigma, x * y, y], [0, x, 1]])
    want = sigma * h @ F_matrix(s) @ u_l
    np.testing.assert_allclose(control_law(s, s, u_l), want, atol=1e-15)
    # with eps = 0 the x row is v_f = v_l cos(gamma) + sigma y (x v_l sin(gamma) + omega_l)
    assert want[0] == pytest.approx(0.2 * math.cos(0.2) + sigma * y * (x * 0.2 * math.sin(0.2) + 0.05))


def test_control_law_saturates_each_component() -> None:
    lim = VelocityLimits()
    u = control_law([1.4, 0.0, 0.0], [0.5, 0.0, 0.0], [0.6, 0.0])  # v wants 0.45 + 0.6 = 1.05
    assert u[0] == lim.v_max
    assert u[1] == 0.0
    u = control_law([0.2, 0.0, 0.0], [1.4, 0.0, 0.0], [-0.6, 0.0])
    assert u[0] == -lim.v_max
    u = control_law([0.8, 0.0, -1.0], [0.8, 0.0, 0.0], [0.0, 0.0])  # omega = sigma*(-0.5) = -0.305
    assert u[1] == -lim.omega_max
    assert u[0] == 0.0
    u = control_law([0.8, 0.0, 1.0], [0.8, 0.0, 0.0], [0.0, 0.0], limits=VelocityLimits(omega_max=0.5))
    assert u[1] == pytest.approx(0.5 / 1.64)


def test_control_law_uses_gains() -> None:
    u = control_law([1.0, 0.0, 0.0], [0.5, 0.0, 0.0], [0.0, 0.0], gains=Gains(k1=0.2))
    np.testing.assert_allclose(u, [0.1, 0.0], atol=1e-15)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_control_law_rejects_non_finite(bad: float) -> None:
    with pytest.raises(InputError, match="s must"):
        control_law([bad, 0, 0], S_BAR_EXP1, UL_CIRCLE)
    with pytest.raises(InputError, match="s_bar"):
        control_law(S0, [0.75, bad, 0], UL_CIRCLE)
    with pytest.raises(InputError, match="u_l_hat"):
        control_law(S0, S_BAR_EXP1, [0.1, bad])


def test_control_law_rejects_bad_shapes() -> None:
    with pytest.raises(InputError, match="s must have shape"):
        control_law([1.0, 0.0], S_BAR_EXP1, UL_CIRCLE)
    with pytest.raises(InputError, match="u_l_hat"):
        control_law(S0, S_BAR_EXP1, [0.1, 0.0, 0.0])


@pytest.mark.parametrize(
    "make",
    [
        lambda: Gains(k1=0.0),
        lambda: Gains(k2=-1.0),
        lambda: Gains(k3=math.nan),
        lambda: VelocityLimits(v_max=0.0),
        lambda: VelocityLimits(domega_max=math.inf),
        lambda: VelocityLimits(dv_max="1"),  # type: ignore[arg-type]
    ],
)
def test_parameter_validation(make: object) -> None:
    with pytest.raises(InputError):
        make()  # type: ignore[operator]


# --- closed loop ------------------------------------------------------------------------------


def test_closed_loop_experiment1_as_printed() -> None:
    """Paper exp. 1 with the exact leader velocity, ideal unicycles, dt = 0.01 s.

    eps_x converges (|eps_x| ~ 4e-7 at 60 s), but eps_y, eps_gamma cannot reach the paper's
    +-0.02: s_bar = [0.75, 0, pi/6] is not a relative equilibrium of this circle, which needs
    x_bar omega_l = v_l sin(gamma). The law drives the system to the equilibrium with eps_x = 0,
    sin(gamma) = x_bar omega_l / v_l = 0.6 and k2 x_bar eps_y + k3 eps_gamma = 0, i.e.
    eps = [0, -0.10658, 0.11990]; at 60 s it measures [-3.5e-7, -0.10396, 0.11681].
    """
    eps = closed_loop(S_BAR_EXP1)
    eg_star = GAMMA_FEASIBLE - math.pi / 6
    ey_star = -0.5 * eg_star / (0.75 * 0.75)
    assert eg_star == pytest.approx(0.1199023, abs=1e-7)
    assert ey_star == pytest.approx(-0.1065799, abs=1e-7)
    final = eps[-1]
    assert abs(final[0]) < 1e-5
    assert final[1] == pytest.approx(ey_star, abs=4e-3)
    assert final[2] == pytest.approx(eg_star, abs=4e-3)
    # still approaching that equilibrium monotonically after the transient
    dist = np.abs(eps[2000:, 1:] - [ey_star, eg_star]).max(axis=1)
    assert np.all(np.diff(dist) <= 1e-12)


def test_closed_loop_feasible_set_point_converges_and_lyapunov_decreases() -> None:
    """Same start and circle, with gamma_bar = asin(0.6): the paper's +-0.02 is reached and V falls."""
    s_bar = np.array([0.75, 0.0, GAMMA_FEASIBLE])
    eps = closed_loop(s_bar)
    assert np.all(np.abs(eps[-1]) < 0.02)
    assert np.all(np.abs(eps[4000:]) < 0.02)  # from 40 s on
    v = 0.5 * np.sum(eps**2, axis=1)
    assert np.all(np.diff(v[100:]) < 0.0)  # after a 1 s transient
    assert v[-1] < 1e-5 * v[0]


def test_closed_loop_straight_line_converges() -> None:
    eps = closed_loop(np.array([0.75, 0.0, 0.0]), u_l=(0.125, 0.0))
    assert np.all(np.abs(eps[-1]) < 0.02)
    v = 0.5 * np.sum(eps**2, axis=1)
    assert np.all(np.diff(v[100:]) < 0.0)


def test_closed_loop_with_smoother_and_gate_at_10_hz() -> None:
    s_bar = np.array([0.75, 0.0, GAMMA_FEASIBLE])
    gate = PlausibilityGate()
    eps = closed_loop(s_bar, control_every=10, smoother=VelocitySmoother(), gate=gate)
    assert np.all(np.abs(eps[-1]) < 0.02)
    assert gate.accepted == 600
    assert gate.rejected == gate.missing == 0


# --- smoother ---------------------------------------------------------------------------------


def test_smoother_step_reaches_target_in_ceil_steps() -> None:
    sm = VelocitySmoother(accel=(0.5, 0.2), dt=0.1)  # 0.05 m/s and 0.02 rad/s per step
    target = np.array([0.33, -0.09])
    n_v, n_w = math.ceil(0.33 / 0.05), math.ceil(0.09 / 0.02)
    assert (n_v, n_w) == (7, 5)
    for k in range(1, 10):
        u = sm.step(target)
        if k < n_v:
            assert u[0] == pytest.approx(0.05 * k, abs=1e-15)
        else:
            assert u[0] == target[0]
        if k < n_w:
            assert u[1] == pytest.approx(-0.02 * k, abs=1e-15)
        else:
            assert u[1] == target[1]
    np.testing.assert_array_equal(sm.current, target)


def test_smoother_never_changes_more_than_a_dt() -> None:
    rng = np.random.default_rng(3)
    sm = VelocitySmoother(accel=(0.5, 0.2), dt=0.1)
    a_dt = sm.max_change
    np.testing.assert_allclose(a_dt, [0.05, 0.02], atol=1e-17)
    prev = sm.current
    for _ in range(2000):
        target = rng.uniform([-0.6, -0.2], [0.6, 0.2])
        u = sm.step(target)
        delta = np.abs(u - prev)
        assert np.all(delta <= a_dt * (1 + 1e-12))
        reach = np.abs(target - prev) <= a_dt
        np.testing.assert_array_equal(u[reach], target[reach])
        np.testing.assert_allclose(delta[~reach], a_dt[~reach], rtol=1e-12)
        prev = u


def test_smoother_reset_and_copies() -> None:
    sm = VelocitySmoother()
    sm.reset([0.3, -0.1])
    np.testing.assert_array_equal(sm.current, [0.3, -0.1])
    cur = sm.current
    cur[0] = 99.0
    assert sm.current[0] == 0.3
    np.testing.assert_array_equal(sm.step([0.3, -0.1]), [0.3, -0.1])
    np.testing.assert_allclose(sm.step([0.0, 0.0]), [0.25, -0.08], atol=1e-15)
    sm.reset()
    np.testing.assert_array_equal(sm.current, [0.0, 0.0])


def test_smoother_rejects_bad_input() -> None:
    with pytest.raises(InputError, match="accel"):
        VelocitySmoother(accel=(0.5, 0.0))
    with pytest.raises(InputError, match="accel"):
        VelocitySmoother(accel=(0.5,))
    with pytest.raises(InputError, match="dt"):
        VelocitySmoother(dt=0.0)
    with pytest.raises(InputError, match="target"):
        VelocitySmoother().step([math.nan, 0.0])
    with pytest.raises(InputError, match="u"):
        VelocitySmoother().reset([0.0, 0.0, 0.0])


# --- gate -------------------------------------------------------------------------------------


def test_gate_before_any_measurement() -> None:
    gate = PlausibilityGate()
    np.testing.assert_allclose(gate.bound, [0.25, 0.1], atol=1e-15)
    np.testing.assert_array_equal(gate.step(None), [0.0, 0.0])
    assert (gate.accepted, gate.rejected, gate.missing, gate.has_value) == (0, 0, 1, False)


def test_gate_first_measurement_must_be_within_limits() -> None:
    gate = PlausibilityGate()
    np.testing.assert_array_equal(gate.step([0.7, 0.0]), [0.0, 0.0])  # |v| > v_max
    np.testing.assert_array_equal(gate.step([0.0, -0.25]), [0.0, 0.0])  # |omega| > omega_max
    assert (gate.accepted, gate.rejected, gate.has_value) == (0, 2, False)
    np.testing.assert_array_equal(gate.step([0.6, -0.2]), [0.6, -0.2])  # on the limits: accepted
    assert (gate.accepted, gate.rejected, gate.has_value) == (1, 2, True)


def test_gate_accepts_small_changes_and_rejects_jumps() -> None:
    gate = PlausibilityGate(n=5, accel=(0.5, 0.2), dt=0.1)
    np.testing.assert_array_equal(gate.step([0.1, 0.0]), [0.1, 0.0])
    np.testing.assert_array_equal(gate.step([0.3, 0.09]), [0.3, 0.09])  # dv 0.2, dw 0.09
    np.testing.assert_array_equal(gate.step([0.6, 0.09]), [0.3, 0.09])  # dv 0.3 > 0.25
    np.testing.assert_array_equal(gate.step([0.3, -0.13]), [0.3, 0.09])  # dw 0.22 > 2 x 0.1
    np.testing.assert_array_equal(gate.step(None), [0.3, 0.09])
    # compared with the last accepted value, not the rejected one, with the bound of the four
    # periods since it: 4 x 0.25 m/s
    np.testing.assert_array_equal(gate.step([1.31, 0.15]), [0.3, 0.09])  # dv 1.01 > 1.0
    np.testing.assert_array_equal(gate.step([0.5, 0.15]), [0.5, 0.15])
    assert (gate.accepted, gate.rejected, gate.missing) == (3, 3, 1)
    out = gate.step(None)
    out[0] = 9.0
    np.testing.assert_array_equal(gate.value, [0.5, 0.15])
    gate.reset()
    assert (gate.accepted, gate.rejected, gate.missing, gate.has_value) == (0, 0, 0, False)
    np.testing.assert_array_equal(gate.value, [0.0, 0.0])


def test_gate_bound_scales_with_n() -> None:
    gate = PlausibilityGate(n=1)
    gate.step([0.0, 0.0])
    np.testing.assert_array_equal(gate.step([0.06, 0.0]), [0.0, 0.0])  # > 1 * 0.5 * 0.1
    np.testing.assert_array_equal(gate.step([0.04, 0.0]), [0.04, 0.0])


@pytest.mark.parametrize("n", [0, -1, 2.5, True])
def test_gate_rejects_bad_n(n: object) -> None:
    with pytest.raises(InputError, match="n must"):
        PlausibilityGate(n=n)  # type: ignore[arg-type]


def test_gate_rejects_bad_measurement_shape() -> None:
    with pytest.raises(InputError, match="measured"):
        PlausibilityGate().step([0.1])
    with pytest.raises(InputError, match="dt"):
        PlausibilityGate(dt=-0.1)


# --- visibility -------------------------------------------------------------------------------

VIS = VisibilityLimits()
X_MIN = 0.4 * math.cos(math.pi / 12)  # 2 mu cos(alpha_max - pi/6) = 0.38637
X_MAX = 1.45 - 0.2


def test_visibility_limits_closed_forms() -> None:
    assert VIS.x_min == pytest.approx(0.3863703305, abs=1e-10)
    assert VIS.x_min == pytest.approx(X_MIN, abs=1e-15)
    assert VIS.x_max == pytest.approx(1.25, abs=1e-15)
    # at x = 1: atan((sin(pi/4) - 0.2) / cos(pi/4)) = atan(1 - 0.2 sqrt 2)
    assert VIS.alpha_bound(1.0) == pytest.approx(math.atan(1 - 0.2 * math.sqrt(2)), abs=1e-15)
    assert VIS.alpha_bound(1.0) == pytest.approx(0.6222, abs=1e-4)


def test_visibility_centred_leader_is_ok() -> None:
    r = check_visibility([0.75, 0.0, 0.0])
    assert r.ok and r.x_min_ok and r.x_max_ok and r.bearing_ok and r.gamma_ok
    assert r.alpha == 0.0
    assert r.x_min_margin == pytest.approx(0.75 - X_MIN)
    assert r.x_max_margin == pytest.approx(0.5)
    assert r.gamma_margin == pytest.approx(math.pi / 3)
    assert r.alpha_margin == pytest.approx(VIS.alpha_bound(0.75))


def test_visibility_x_bounds() -> None:
    assert not check_visibility([X_MIN, 0.0, 0.0]).x_min_ok  # strict
    assert check_visibility([X_MIN + 1e-9, 0.0, 0.0]).ok
    assert check_visibility([VIS.x_max, 0.0, 0.0]).ok  # inclusive
    r = check_visibility([VIS.x_max + 1e-9, 0.0, 0.0])
    assert not r.x_max_ok and not r.ok and r.bearing_ok
    assert r.x_max_margin == pytest.approx(-1e-9, abs=1e-15)


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_visibility_bearing_bound(sign: float) -> None:
    bound = math.atan(1 - 0.2 * math.sqrt(2))
    inside = check_visibility([1.0, sign * math.tan(bound - 1e-9), 0.0])
    assert inside.bearing_ok and inside.ok
    assert inside.alpha == pytest.approx(sign * (bound - 1e-9), abs=1e-15)
    outside = check_visibility([1.0, sign * math.tan(bound + 1e-9), 0.0])
    assert not outside.bearing_ok and not outside.ok and outside.x_min_ok and outside.x_max_ok
    assert outside.alpha_margin == pytest.approx(-1e-9, abs=1e-14)


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_visibility_gamma_bound(sign: float) -> None:
    assert not check_visibility([1.0, 0.0, sign * math.pi / 3]).gamma_ok  # strict
    assert check_visibility([1.0, 0.0, sign * (math.pi / 3 - 1e-9)]).ok


def test_visibility_leader_behind_or_beside() -> None:
    for s in ([0.0, 0.5, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 0.0]):
        r = check_visibility(s)
        assert not r.ok and not r.x_min_ok and not r.bearing_ok


def test_visibility_input_checks() -> None:
    with pytest.raises(InputError, match="s must"):
        check_visibility([1.0, 0.0])
    with pytest.raises(InputError, match="s must"):
        check_visibility([1.0, math.nan, 0.0])
    for kwargs in ({"alpha_max": math.pi / 2}, {"gamma_max": 0.0}, {"mu": -0.1}, {"d_max": math.inf}):
        with pytest.raises(InputError, match="VisibilityLimits"):
            VisibilityLimits(**kwargs)


def test_gate_bound_grows_over_a_gap_in_the_packets():
    from oisac.control.gate import PlausibilityGate

    gate = PlausibilityGate(5, (0.5, 0.2), 0.1)
    gate.step([0.5, 0.0])
    # the leader braked at 0.5 m/s^2 for 0.8 s while no packet came through
    for _ in range(7):
        gate.step(None)
    out = gate.step([0.1, 0.0])
    assert out.tolist() == [0.1, 0.0]
    # but a jump larger than the elapsed periods allow is still rejected
    gate2 = PlausibilityGate(5, (0.5, 0.2), 0.1)
    gate2.step([0.5, 0.0])
    gate2.step(None)  # one period without data: bound 2 * 0.25 m/s
    assert gate2.step([-0.1, 0.0]).tolist() == [0.5, 0.0]
    assert gate2.rejected == 1


def test_smoother_brakes_at_decel_but_accelerates_at_accel():
    from oisac.control.smoother import VelocitySmoother

    sm = VelocitySmoother((0.5, 0.2), 0.1, decel=(1.0, 0.2))
    for _ in range(6):
        sm.step([0.6, 0.0])
    assert sm.current.tolist() == pytest.approx([0.3, 0.0])  # 6 steps of 0.05
    assert sm.step([0.0, 0.0]).tolist() == pytest.approx([0.2, 0.0])  # braking: 0.1 per step
    # moving away from zero on the other side is acceleration again
    sm.reset([0.05, 0.0])
    assert sm.step([-0.6, 0.0]).tolist() == pytest.approx([-0.05, 0.0])  # crosses zero: braking bound 0.1
    assert sm.step([-0.6, 0.0]).tolist() == pytest.approx([-0.1, 0.0])  # then accelerating: 0.05
    with pytest.raises(InputError, match="decel"):
        VelocitySmoother((0.5, 0.2), 0.1, decel=(0.4, 0.2))


def test_gate_always_accepts_slowing_down():
    from oisac.control.gate import PlausibilityGate

    gate = PlausibilityGate(5, (0.5, 0.2), 0.1)
    gate.step([0.5, 0.15])
    assert gate.step([0.0, 0.0]).tolist() == [0.0, 0.0]  # a dead stop: a jump, but towards zero
    gate.step([0.2, 0.0])
    assert gate.step([-0.2, 0.0]).tolist() == [0.2, 0.0]  # a reversal is not slowing down
