"""The follower's exposure control over ROS: the camera driver's exposure in, requests out.

With ``~exposure_control`` true, the follower node meters the camera's exposure on the leader's
screen (:class:`oisac.sensing.exposure.ExposureControl`). It reads the exposure the driver used
from ``~camera_exposure_topic`` (std_msgs/Float32, default ``camera/rgb/exposure``: the newest
image's exposure in the driver's own unit, e.g. exposure time in ms times analog gain) and, after
every decoded image, publishes what the camera should do next on ``~exposure_request``
(std_msgs/Float32MultiArray ``[manual, value, time_ms]``: ``manual`` 1, ``value`` the exposure
to set in the same unit and ``time_ms`` the exposure time to set it with, the gain making up the
rest; or ``manual`` 0 and ``value`` the factor to scale the driver's auto-exposure target by,
1.0 being its own metering, and ``time_ms`` 0). A small bridge to the driver applies it: for UVC cameras
``exposure_auto`` and ``exposure_absolute`` (V4L2 controls, e.g. through ``v4l2-ctl`` or a
driver's dynamic_reconfigure), for OpenNI cameras ``auto_exposure`` and ``exposure``. Until a
report arrives the control waits (a warning every 10 s): without the driver's exposure there
is nothing to scale.
"""

from __future__ import annotations

import math
import threading

import numpy as np
import rospy
from std_msgs.msg import Float32, Float32MultiArray

from oisac.errors import OisacError
from oisac.link.images import GrayFrame
from oisac.link.results import RxResult
from oisac.sensing.exposure import ExposureControl

__all__ = ["ExposureLink", "exposure_enabled"]


def exposure_enabled() -> bool:
    """The ``~exposure_control`` parameter (false by default).

    Raises:
        rospy.ROSInitException: Not a boolean.
    """
    value = rospy.get_param("~exposure_control", False)
    if not isinstance(value, bool):
        raise rospy.ROSInitException(f"~exposure_control must be true or false, got {value!r}")
    return value


class ExposureLink:
    """Reports from the camera driver in, :class:`ExposureControl` requests out (see the module doc).

    Construct after ``rospy.init_node``; :meth:`after_decode` runs in the decode thread.
    """

    def __init__(self) -> None:
        self.control = ExposureControl()
        self._lock = threading.Lock()
        self._reported: float | None = None
        topic = str(rospy.get_param("~camera_exposure_topic", "camera/rgb/exposure"))
        self._topic = topic
        self.pub = rospy.Publisher("~exposure_request", Float32MultiArray, queue_size=1)
        rospy.Subscriber(topic, Float32, self._on_report, queue_size=1)

    def _on_report(self, msg: Float32) -> None:
        value = float(msg.data)
        if not (math.isfinite(value) and value > 0):
            rospy.logwarn_throttle(10, f"exposure report skipped: {value!r} is not a positive number")
            return
        with self._lock:
            self._reported = value

    def after_decode(self, image: np.ndarray, result: RxResult) -> None:
        """Take one decoded image and publish the next request (nothing until a report came)."""
        with self._lock:
            used = self._reported
        if used is None:
            rospy.logwarn_throttle(10, f"exposure control: no exposure reported on {self._topic} yet")
            return
        gray = GrayFrame(image).full()  # as the receiver saw it (mono8, bgr8 or bgra8 alike)
        try:
            self.control.update(gray, result.points, used, result.packet is not None)
            req = self.control.request()
        except OisacError as err:  # (a report so large that doubling it overflows, say)
            rospy.logwarn_throttle(10, f"exposure control: {err}")
            return
        time_ms = 0.0 if req.time_ms is None else float(req.time_ms)
        self.pub.publish(Float32MultiArray(data=[1.0 if req.manual else 0.0, float(req.value), time_ms]))
