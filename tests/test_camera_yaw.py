"""The camera-yaw estimator: synthetic tracks with a known bias, and the closed loop against ground truth."""

from __future__ import annotations

import math

import numpy as np
import pytest

from oisac.errors import InputError
from oisac.estimation.camera_yaw import CameraYawEstimator, YawCalibrationParams
from oisac.experiments.camera_calibration import calibrated
from oisac.sim.robot import RobotModel
from oisac.sim.runner import simulate
from oisac.sim.scenario import builtin_scenarios


def _feed(
    est: CameraYawEstimator,
    rng: np.random.Generator,
    bias: float,
    heading: float,
    speed: float,
    omega: float = 0.0,
    seconds: float = 20.0,
    noise: tuple[float, float] = (0.0015, 0.01),
) -> None:
    """A leader driving at ``speed``/``omega`` from ``heading``, seen at 10 Hz with a heading bias."""
    x = y = 0.0
    th = heading
    for k in range(round(seconds * 10)):
        t = 0.1 * k
        meas = (
            x + noise[0] * rng.standard_normal(),
            y + noise[0] * rng.standard_normal(),
            th + bias + noise[1] * rng.standard_normal(),
        )
        est.add(t, meas)
        x += speed * 0.1 * math.cos(th)
        y += speed * 0.1 * math.sin(th)
        th += omega * 0.1


@pytest.mark.parametrize(
    ("bias", "heading", "speed"), [(0.02, 0.3, 0.2), (-0.035, -2.9, 0.4), (0.0, 1.0, 0.15)]
)
def test_straight_track_gives_the_bias(bias: float, heading: float, speed: float) -> None:
    est = CameraYawEstimator()
    _feed(est, np.random.default_rng(7), bias, heading, speed)
    assert est.samples >= 8
    assert est.estimate == pytest.approx(bias, abs=0.004)


def test_a_turning_or_standing_leader_gives_no_sample() -> None:
    est = CameraYawEstimator()
    _feed(est, np.random.default_rng(1), 0.03, 0.0, 0.2, omega=0.1)  # 0.2 rad per 2 s window
    _feed(est, np.random.default_rng(2), 0.03, 0.0, 0.0)  # not travelling
    assert est.samples == 0 and est.rejected > 0
    assert est.estimate == 0.0


def test_a_reversing_leader_is_not_taken_for_a_bias() -> None:
    est = CameraYawEstimator()
    _feed(est, np.random.default_rng(3), 0.01, 0.5, -0.2)  # backwards: heading and travel differ by pi
    assert est.samples == 0


def test_initial_estimate_and_its_weight() -> None:
    est = CameraYawEstimator(initial=0.02, weight=10)
    assert est.estimate == 0.02
    _feed(est, np.random.default_rng(4), 0.0, 0.0, 0.2, seconds=4.3)  # 2 samples of 0
    assert est.samples == 2
    assert est.estimate == pytest.approx(0.02 * 10 / 12, abs=0.002)
    fresh = CameraYawEstimator(initial=0.02)  # no weight: kept only until min_samples
    _feed(fresh, np.random.default_rng(4), 0.0, 0.0, 0.2, seconds=8.1)
    assert fresh.samples >= 3 and abs(fresh.estimate) < 0.004


def test_correct_turns_the_pose_back() -> None:
    est = CameraYawEstimator(initial=0.05, weight=5)
    x, y, g = 0.7, 0.2, 0.3
    c, s = math.cos(0.05), math.sin(0.05)
    biased = (c * x - s * y, s * x + c * y, g + 0.05)  # the camera turned every measurement by 0.05
    np.testing.assert_allclose(est.correct(biased), [x, y, g], atol=1e-15)


def test_gap_or_time_running_back_restarts_the_window() -> None:
    est = CameraYawEstimator()
    for k in range(15):
        est.add(0.1 * k, (0.02 * k, 0.0, 0.03))
    est.add(5.0, (1.0, 0.0, 0.03))  # 3.6 s gap
    for k in range(5):
        est.add(5.1 + 0.1 * k, (1.0 + 0.02 * k, 0.0, 0.03))
    assert est.samples == 0


def test_bad_settings_are_refused() -> None:
    with pytest.raises(InputError, match="camera yaw"):
        CameraYawEstimator(initial=0.5)
    with pytest.raises(InputError, match="camera yaw"):
        CameraYawEstimator(initial=math.nan)
    with pytest.raises(InputError, match="weight"):
        CameraYawEstimator(weight=-1)
    with pytest.raises(InputError, match="min_points"):
        YawCalibrationParams(min_points=2)
    with pytest.raises(InputError, match="window_s"):
        YawCalibrationParams(window_s=0.0)


def _heading_bias(log, after: float) -> float:  # type: ignore[no-untyped-def]
    sel = log.column("t") >= after
    return float(np.mean(log.column("gamma_meas")[sel] - log.column("gamma")[sel]))


def test_closed_loop_drive_removes_the_trials_camera_yaw() -> None:
    # seed 2 draws a 1.3 degree camera yaw; the drive's corrected measurements lose it
    drive = builtin_scenarios()["camera_yaw_drive"]
    robot = RobotModel.turtlebot2()
    assert abs(robot.draw(2).calibration.yaw) > 0.02
    learnt = simulate(drive, "oisac", seed=2, robot=robot)
    blind = simulate(drive.with_(follower={"learn_yaw": False}), "oisac", seed=2, robot=robot)
    assert abs(_heading_bias(blind, 10.0)) > 0.015
    assert abs(_heading_bias(learnt, 10.0)) < 0.005
    assert learnt.camera_yaw_samples >= 5 and blind.camera_yaw_samples == 0


def test_calibration_protocol_applies_to_oisac_and_ekf_only() -> None:
    sc = builtin_scenarios()["circle_feasible"]
    robot = RobotModel.turtlebot2()
    for follower in ("oisac", "ekf"):
        got = calibrated(sc, follower, 2, robot)
        assert got.follower.camera_yaw_weight >= 5 and abs(got.follower.camera_yaw) > 0.015
    assert calibrated(sc, "paper", 2, robot) is sc
    assert calibrated(sc, "oisac", 2, RobotModel.ideal()) is sc
    assert calibrated(sc.with_(follower={"learn_yaw": False}), "oisac", 2, robot).follower.camera_yaw == 0.0


def test_follower_config_takes_an_earlier_calibration_and_reports_it() -> None:
    from oisac.control.follower import Follower, FollowerConfig
    from oisac.link.layout import ScreenLayout
    from oisac.sensing.camera import CameraIntrinsics

    cfg = FollowerConfig(camera_yaw=0.02, camera_yaw_weight=9)
    f = Follower(cfg, CameraIntrinsics.default(), ScreenLayout())
    diag = f.diagnostics()
    assert diag["camera_yaw"] == 0.02 and diag["camera_yaw_samples"] == 0
    with pytest.raises(InputError, match="camera_yaw"):
        FollowerConfig(camera_yaw=0.5)
    with pytest.raises(InputError, match="camera_yaw_weight"):
        FollowerConfig(camera_yaw_weight=-2)
    assert FollowerConfig.paper().heading_weight is None and not FollowerConfig.paper().learn_yaw
