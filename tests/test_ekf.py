"""Tests of the generic EKF (oisac.estimation.ekf) and the leader-velocity EKF (oisac.estimation.leader)."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pytest

from oisac.core.kinematics import wrap_angle
from oisac.errors import InputError
from oisac.estimation.ekf import EkfModel, ExtendedKalmanFilter
from oisac.estimation.leader import LeaderEkf, LeaderEkfSettings

DT = 0.1  # 10 Hz measurements and commands, s
NOISE = np.array([0.01, 0.01, 0.02])  # matched to LeaderEkfSettings' r_xy, r_xy, r_gamma

# --------------------------------------------------------------------------- helpers


def _cv_matrices(dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """2-D constant-velocity model, state [px, py, vx, vy]; returns (A, H, Q(dt))."""
    a = np.eye(4)
    a[0, 2] = a[1, 3] = dt
    h = np.hstack([np.eye(2), np.zeros((2, 2))])
    q1 = 0.3 * np.array([[dt**3 / 3, dt**2 / 2], [dt**2 / 2, dt]])
    q = np.zeros((4, 4))
    q[np.ix_([0, 2], [0, 2])] = q1
    q[np.ix_([1, 3], [1, 3])] = q1
    return a, h, q


def _cv_model(r: np.ndarray, q: Callable[[np.ndarray, float], np.ndarray] | np.ndarray) -> EkfModel:
    h = _cv_matrices(1.0)[1]
    return EkfModel(
        f=lambda x, u, dt: _cv_matrices(dt)[0] @ x + np.concatenate([np.zeros(2), u * dt]),
        f_jacobian=lambda x, u, dt: _cv_matrices(dt)[0],
        h=lambda x: h @ x,
        h_jacobian=lambda x: h,
        Q=q,
        R=r,
    )


def _arc(pose: np.ndarray, v: float, w: float, dt: float) -> np.ndarray:
    """Exact unicycle motion in the world frame over dt with constant (v, w)."""
    x, y, th = pose
    if abs(w) < 1e-12:
        return np.array([x + v * dt * math.cos(th), y + v * dt * math.sin(th), th])
    return np.array(
        [
            x + v / w * (math.sin(th + w * dt) - math.sin(th)),
            y - v / w * (math.cos(th + w * dt) - math.cos(th)),
            th + w * dt,
        ]
    )


def _relative(leader: np.ndarray, follower: np.ndarray) -> np.ndarray:
    """Leader pose in the follower frame F: [x_l^f, y_l^f, gamma]."""
    c, s = math.cos(follower[2]), math.sin(follower[2])
    dx, dy = leader[0] - follower[0], leader[1] - follower[1]
    return np.array([c * dx + s * dy, -s * dx + c * dy, float(wrap_angle(leader[2] - follower[2]))])


def _follower_command(t: float) -> tuple[float, float]:
    return 0.12 + 0.03 * math.sin(0.3 * t), 0.08 + 0.05 * math.cos(0.2 * t)


def _run(
    settings: LeaderEkfSettings,
    seed: int,
    leader_velocity: Callable[[float], tuple[float, float]],
    duration: float,
) -> dict[str, np.ndarray]:
    """Simulate both robots (commands held over each 0.1 s step) and filter noisy pose measurements."""
    rng = np.random.default_rng(seed)
    leader = np.array([1.0, 0.0, 0.0])
    follower = np.zeros(3)
    ekf = LeaderEkf(settings, _relative(leader, follower) + rng.normal(0.0, NOISE))
    rows = []
    for k in range(round(duration / DT)):
        t = k * DT
        vl, wl = leader_velocity(t)
        vf, wf = _follower_command(t)
        leader = _arc(leader, vl, wl, DT)
        follower = _arc(follower, vf, wf, DT)
        ekf.predict([vf, wf], DT)
        ekf.update(_relative(leader, follower) + rng.normal(0.0, NOISE))
        nis = ekf.filter.nis
        assert nis is not None
        rows.append((t + DT, *ekf.leader_velocity, vl, wl, nis))
    a = np.array(rows)
    return {"t": a[:, 0], "v": a[:, 1], "w": a[:, 2], "v_true": a[:, 3], "w_true": a[:, 4], "nis": a[:, 5]}


def _rise_time_90(t: np.ndarray, est: np.ndarray, t_step: float, before: float, after: float) -> float:
    """Time after t_step until the estimate first covers 90 % of the step (inf if never)."""
    threshold = before + 0.9 * (after - before)
    later = t > t_step + 1e-9
    crossed = np.nonzero((est[later] - threshold) * np.sign(after - before) >= 0)[0]
    return float(t[later][crossed[0]] - t_step) if crossed.size else math.inf


# --------------------------------------------------------------------------- generic EKF


def test_linear_model_equals_closed_form_kalman_filter() -> None:
    rng = np.random.default_rng(1)
    r = np.array([[0.04, 0.01], [0.01, 0.09]])
    model = _cv_model(r, lambda x, dt: _cv_matrices(dt)[2])
    x0, p0 = np.array([0.0, 1.0, 0.5, -0.2]), np.diag([1.0, 1.0, 0.5, 0.5])
    ekf = ExtendedKalmanFilter(model, x0, p0)
    x, p = x0.copy(), p0.copy()
    for k in range(50):
        dt = 0.05 + 0.01 * (k % 7)
        u = rng.normal(size=2)
        z = rng.normal(size=2) * 3.0
        a, h, q = _cv_matrices(dt)
        x = a @ x + np.concatenate([np.zeros(2), u * dt])
        p = a @ p @ a.T + q
        s = h @ p @ h.T + r
        gain = p @ h.T @ np.linalg.inv(s)
        y = z - h @ x
        x = x + gain @ y
        p = (np.eye(4) - gain @ h) @ p
        ekf.predict(u, dt)
        innovation = ekf.update(z)
        np.testing.assert_allclose(innovation, y, rtol=0, atol=1e-10)
        np.testing.assert_allclose(ekf.x, x, rtol=0, atol=1e-10)
        np.testing.assert_allclose(ekf.P, p, rtol=0, atol=1e-10)
        k_last, s_last = ekf.K, ekf.S
        assert k_last is not None and s_last is not None
        np.testing.assert_allclose(k_last, gain, rtol=0, atol=1e-10)
        np.testing.assert_allclose(s_last, s, rtol=0, atol=1e-10)
        assert ekf.nis == pytest.approx(float(y @ np.linalg.inv(s) @ y), abs=1e-9)


def test_constant_q_matrix_and_copies() -> None:
    q = _cv_matrices(0.1)[2]
    ekf = ExtendedKalmanFilter(_cv_model(np.eye(2) * 0.01, q), np.zeros(4), np.eye(4))
    assert ekf.y is None and ekf.S is None and ekf.K is None and ekf.nis is None
    ekf.predict([0.0, 0.0], 0.1)
    x = ekf.x
    x[0] = 99.0
    p = ekf.P
    p[0, 0] = 99.0
    assert ekf.x[0] == 0.0 and ekf.P[0, 0] != 99.0
    a = _cv_matrices(0.1)[0]
    np.testing.assert_allclose(ekf.P, a @ a.T + q, atol=1e-14)


def test_joseph_form_keeps_p_symmetric_positive_definite() -> None:
    rng = np.random.default_rng(2)
    model = _cv_model(np.eye(2) * 1e-12, lambda x, dt: _cv_matrices(dt)[2] * 1e-6)
    ekf = ExtendedKalmanFilter(model, np.zeros(4), np.eye(4))
    for _ in range(1000):
        ekf.predict(rng.normal(size=2), 0.1)
        ekf.update(rng.normal(size=2))
        p = ekf.P
        assert np.array_equal(p, p.T)
        np.linalg.cholesky(p)  # raises if not positive definite
        assert float(np.min(np.linalg.eigvalsh(p))) > 0.0


def test_angle_residual_wraps() -> None:
    model = EkfModel(
        f=lambda x, u, dt: x.copy(),
        f_jacobian=lambda x, u, dt: np.eye(1),
        h=lambda x: x.copy(),
        h_jacobian=lambda x: np.eye(1),
        Q=np.eye(1) * 1e-4,
        R=np.eye(1) * 1e-2,
        residual=lambda z, zp: wrap_angle(z - zp),
        normalise=wrap_angle,
    )
    ekf = ExtendedKalmanFilter(model, [-math.pi + 0.01], [[1e-2]])
    y = ekf.update([math.pi - 0.01])
    assert y[0] == pytest.approx(-0.02, abs=1e-12)
    # moved half-way, onto -pi, and re-wrapped into (-pi, pi]
    assert -math.pi < ekf.x[0] <= math.pi and abs(abs(ekf.x[0]) - math.pi) < 0.01
    ekf2 = ExtendedKalmanFilter(model, [math.pi - 0.001], [[1e-2]])
    ekf2.update([-math.pi + 0.009])  # innovation +0.01 pushes the state past +pi
    assert ekf2.x[0] == pytest.approx(-math.pi + 0.004, abs=1e-12)


# --------------------------------------------------------------------------- leader EKF


def test_leader_prediction_is_exact_arc_kinematics() -> None:
    leader, follower = np.array([2.0, 0.5, 0.4]), np.array([0.3, -0.2, -0.3])
    vl, wl, vf, wf = 0.125, 0.1, 0.2, -0.3
    for dt in (0.1, 0.7):
        ekf = LeaderEkf(LeaderEkfSettings(), _relative(leader, follower), (vl, wl))
        ekf.predict([vf, wf], dt)
        expected = _relative(_arc(leader, vl, wl, dt), _arc(follower, vf, wf, dt))
        np.testing.assert_allclose(ekf.pose, expected, atol=1e-12)
        np.testing.assert_allclose(ekf.leader_velocity, [vl, wl], atol=0)


@pytest.mark.parametrize("w", [0.0, 1e-6, 0.1, -2.0])
def test_leader_jacobian_matches_finite_differences(w: float) -> None:
    model = LeaderEkf(LeaderEkfSettings(), [1.0, 0.2, 0.3]).filter.model
    rng = np.random.default_rng(3)
    for _ in range(5):
        x = np.concatenate([rng.normal(size=3), [rng.normal(), w]])
        u = rng.normal(size=2)
        jac = model.f_jacobian(x, u, DT)
        num = np.zeros((5, 5))
        for i in range(5):
            e = np.zeros(5)
            e[i] = 1e-6
            num[:, i] = (model.f(x + e, u, DT) - model.f(x - e, u, DT)) / 2e-6
        np.testing.assert_allclose(jac, num, atol=1e-8)


def test_leader_process_noise() -> None:
    settings = LeaderEkfSettings()
    q = settings.process_covariance(np.array([1.0, 0.0, 0.3, 0.2, 0.1]), DT)
    assert q[3, 3] == pytest.approx(settings.q_v * DT)
    assert q[4, 4] == pytest.approx(settings.q_omega * DT)
    assert np.array_equal(q, q.T)
    assert float(np.min(np.linalg.eigvalsh(q))) > 0.0


def test_leader_gamma_innovation_wraps() -> None:
    ekf = LeaderEkf(LeaderEkfSettings(), [1.0, 0.0, -math.pi + 0.01])
    y = ekf.update([1.0, 0.0, math.pi - 0.01])
    assert y[2] == pytest.approx(-0.02, abs=1e-12)
    assert -math.pi < ekf.pose[2] <= math.pi


@pytest.mark.parametrize("seed", [11, 12, 13])
def test_leader_velocity_converges_on_circle(seed: int) -> None:
    # process noise matched to a leader at constant velocity (the SPEC tunes q by grid search)
    settings = LeaderEkfSettings(q_v=1e-4, q_omega=1e-4)
    r = _run(settings, seed, lambda t: (0.125, 0.1), duration=30.0)
    after = r["t"] >= 20.0 - 1e-9
    assert np.max(np.abs(r["v"][after] - 0.125)) < 0.02
    assert np.max(np.abs(r["w"][after] - 0.1)) < 0.02
    mean_nis = float(np.mean(r["nis"][r["t"] > 2.0]))
    assert 2.0 < mean_nis < 4.5


def test_leader_default_settings_on_circle() -> None:
    # defaults track fast, so the velocity estimate is noisier; the NIS is still consistent
    r = _run(LeaderEkfSettings(), 21, lambda t: (0.125, 0.1), duration=30.0)
    after = r["t"] >= 20.0 - 1e-9
    assert float(np.sqrt(np.mean((r["v"][after] - 0.125) ** 2))) < 0.06
    assert float(np.sqrt(np.mean((r["w"][after] - 0.1) ** 2))) < 0.06
    assert 2.0 < float(np.mean(r["nis"][r["t"] > 2.0])) < 4.5


def test_leader_velocity_step_lag() -> None:
    rises = []
    for seed in range(5):
        r = _run(LeaderEkfSettings(), 100 + seed, lambda t: (0.3 if t < 10.0 else 0.0, 0.0), duration=16.0)
        rises.append(round(_rise_time_90(r["t"], r["v"], 10.0, 0.3, 0.0), 3))
    print(f"90% rise time of v_l for a 0.3 -> 0 m/s step, default settings: {rises} s")
    assert all(math.isfinite(x) and x < 3.0 for x in rises)


# --------------------------------------------------------------------------- bad inputs


def _good_model(**overrides: object) -> EkfModel:
    kwargs: dict[str, object] = {
        "f": lambda x, u, dt: x.copy(),
        "f_jacobian": lambda x, u, dt: np.eye(2),
        "h": lambda x: x[:1].copy(),
        "h_jacobian": lambda x: np.array([[1.0, 0.0]]),
        "Q": np.eye(2) * 1e-3,
        "R": np.eye(1) * 1e-2,
    }
    kwargs.update(overrides)
    return EkfModel(**kwargs)  # type: ignore[arg-type]


@pytest.mark.parametrize(
    "overrides",
    [
        {"R": np.eye(2)[:1]},
        {"R": -np.eye(1)},
        {"R": np.array([[np.nan]])},
        {"R": np.zeros((0, 0))},
        {"Q": np.array([[1.0, 2.0], [0.0, 1.0]])},
        {"f": "not callable"},
        {"normalise": 3},
    ],
)
def test_bad_model_raises(overrides: dict[str, object]) -> None:
    with pytest.raises(InputError):
        _good_model(**overrides)


def test_model_arrays_are_frozen() -> None:
    m = _good_model()
    with pytest.raises(ValueError):
        m.R[0, 0] = 5.0


@pytest.mark.parametrize(
    ("x0", "p0"),
    [
        ([0.0, 0.0, 0.0], np.eye(2)),
        ([[0.0, 0.0]], np.eye(2)),
        ([0.0, np.nan], np.eye(2)),
        ([], np.zeros((0, 0))),
        ([0.0, 0.0], np.eye(3)),
        ([0.0, 0.0], [[1.0, 0.5], [0.0, 1.0]]),
        ([0.0, 0.0], -np.eye(2)),
        (["a", "b"], np.eye(2)),
    ],
)
def test_bad_filter_init_raises(x0: object, p0: object) -> None:
    with pytest.raises(InputError):
        ExtendedKalmanFilter(_good_model(), x0, p0)  # type: ignore[arg-type]


def test_bad_filter_calls_raise() -> None:
    ekf = ExtendedKalmanFilter(_good_model(), [0.0, 0.0], np.eye(2))
    for dt in (0.0, -0.1, math.nan, math.inf):
        with pytest.raises(InputError):
            ekf.predict([0.0], dt)
    with pytest.raises(InputError):
        ekf.predict([math.nan], 0.1)
    with pytest.raises(InputError):
        ekf.update([0.0, 0.0])
    with pytest.raises(InputError):
        ekf.update([math.inf])
    with pytest.raises(InputError):
        ExtendedKalmanFilter(_good_model(Q=np.eye(3)), [0.0, 0.0], np.eye(2))
    with pytest.raises(InputError):
        ExtendedKalmanFilter(None, [0.0, 0.0], np.eye(2))  # type: ignore[arg-type]
    bad_f = ExtendedKalmanFilter(_good_model(f=lambda x, u, dt: np.zeros(3)), [0.0, 0.0], np.eye(2))
    with pytest.raises(InputError, match=r"EkfModel\.f returned"):
        bad_f.predict([0.0], 0.1)
    bad_q = ExtendedKalmanFilter(_good_model(Q=lambda x, dt: np.eye(3)), [0.0, 0.0], np.eye(2))
    with pytest.raises(InputError):
        bad_q.predict([0.0], 0.1)


@pytest.mark.parametrize("field", ["q_v", "q_omega", "q_pose", "r_xy", "r_gamma", "v0_std", "omega0_std"])
@pytest.mark.parametrize("value", [0.0, -1.0, math.nan, math.inf])
def test_bad_settings_raise_naming_the_field(field: str, value: float) -> None:
    with pytest.raises(InputError, match=field):
        LeaderEkfSettings(**{field: value})


def test_bad_leader_inputs_raise() -> None:
    with pytest.raises(InputError, match="q_v"):
        LeaderEkfSettings(q_v="0.1")  # type: ignore[arg-type]
    with pytest.raises(InputError):
        LeaderEkf(None, [1.0, 0.0, 0.0])  # type: ignore[arg-type]
    with pytest.raises(InputError):
        LeaderEkf(LeaderEkfSettings(), [1.0, 0.0])
    with pytest.raises(InputError):
        LeaderEkf(LeaderEkfSettings(), [1.0, 0.0, 0.0], u_l0=[0.0])
    with pytest.raises(InputError):
        LeaderEkf(LeaderEkfSettings(), [1.0, 0.0, 0.0], P0=np.eye(3))
    ekf = LeaderEkf(LeaderEkfSettings(), [1.0, 0.0, 0.0])
    with pytest.raises(InputError):
        ekf.predict([0.1, 0.0, 0.0], DT)
    with pytest.raises(InputError):
        ekf.predict([0.1, 0.0], -DT)
    with pytest.raises(InputError):
        ekf.update([1.0, math.nan, 0.0])
    with pytest.raises(InputError):
        ekf.update([1.0, 0.0])
