"""The experiments' calibration protocol: each trial's robot calibrates its camera's yaw first.

A trial's seed draws its robot's calibration errors (:class:`oisac.sim.robot.Calibration`:
camera yaw, principal point, focal length, mounting). Before the trial, the follower drives
``camera_yaw_drive`` (20 s straight behind the leader, in formation) with the same seed, so
the same robot, and the trial starts from the camera yaw it estimated there
(:mod:`oisac.estimation.camera_yaw`), as a user would calibrate once after mounting the camera.
The ``oisac`` and ``ekf`` followers both get it (the yaw is the camera's, not the velocity
source's); the paper's follower calibrates nothing.

The drive's estimate is kept per process and seed, so a sweep of many scenarios over the same
seeds drives once per seed and worker.
"""

from __future__ import annotations

import functools

from oisac.sim.robot import RobotModel
from oisac.sim.runner import simulate
from oisac.sim.scenario import Scenario, builtin_scenarios

__all__ = ["CALIBRATION_DRIVE", "calibrated", "camera_yaw_of"]

#: The built-in scenario each trial's follower calibrates its camera's yaw on.
CALIBRATION_DRIVE = "camera_yaw_drive"
#: Followers that take the calibration (the paper's does not).
CALIBRATED = ("oisac", "ekf")


@functools.lru_cache(maxsize=256)
def camera_yaw_of(seed: int, robot: RobotModel) -> tuple[float, int]:
    """The camera yaw (rad) trial ``seed``'s follower estimates on the drive, and its samples."""
    drive = builtin_scenarios()[CALIBRATION_DRIVE]
    log = simulate(drive, "oisac", seed=seed, robot=robot)
    return log.camera_yaw, log.camera_yaw_samples


def calibrated(scenario: Scenario, follower: str, seed: int, robot: RobotModel | None) -> Scenario:
    """``scenario`` with the trial's camera yaw from its calibration drive (unchanged where none applies).

    None applies to the paper's follower, to a scenario that carries a calibration already
    (``camera_yaw_weight`` > 0) or does not learn the yaw, to the drive itself and to a robot
    without yaw or principal-point errors (the ideal one).
    """
    robot = robot or RobotModel.turtlebot2()
    fs = scenario.follower
    if (
        follower not in CALIBRATED
        or scenario.name == CALIBRATION_DRIVE
        or fs.camera_yaw_weight > 0
        or not fs.learn_yaw
        or (robot.yaw_std == 0.0 and robot.principal_std_px == 0.0)
    ):
        return scenario
    yaw, samples = camera_yaw_of(seed, robot)
    return scenario.with_(follower={"camera_yaw": yaw, "camera_yaw_weight": samples})
