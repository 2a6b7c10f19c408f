"""Feeds a follower node a leader screen and measures its commands (run by tests/test_ros_async.py).

Usage: ``python tests/ros_async_probe.py NS NODE WINDOW`` with ``ROS_MASTER_URI`` set. It
publishes ``NS/image_raw`` and ``NS/camera_info`` at 30 Hz (a leader screen 1 m ahead showing
v = 0.2 m/s, its sequence number advancing every third camera frame), waits for the node's
first command on ``NS/cmd_vel``, lets it settle for 1 s, records WINDOW seconds of commands by
their receipt times, keeps feeding 2.5 s more for a last diagnostics report, and prints one
JSON object: ``sent`` (images), ``window`` ([receipt time, v, omega] of the commands in the
window), ``cmds`` (all commands), ``diags`` (the node's ``/NODE/diagnostics`` reports).

It is a process of its own so that pytest's process never makes a rospy node: rospy allows
one per process and no restart after shutdown, and tests/test_ros.py makes and shuts down its
own.
"""

from __future__ import annotations

import json
import sys
import threading
import time
from typing import Any

import numpy as np
import rospy
from geometry_msgs.msg import Twist
from sensor_msgs.msg import CameraInfo, Image
from std_msgs.msg import String

from oisac.link.packet import Packet
from oisac.link.transmitter import FrameRenderer
from oisac.ros.convert import array_to_image, intrinsics_to_camera_info
from oisac.sensing.camera import CameraIntrinsics
from oisac.sensing.geometry import RelativePose
from oisac.sim.camera_model import CameraEffects, CameraModel


class LeaderFeed:
    """Publishes what the follower's camera sees of a leader screen 1 m ahead, at 30 Hz."""

    def __init__(self, ns: str) -> None:
        self.intrinsics = CameraIntrinsics.default()
        self._renderer = FrameRenderer(mode="default")
        self._camera = CameraModel(np.random.default_rng(0), intrinsics=self.intrinsics)
        self._pub_image = rospy.Publisher(f"{ns}/image_raw", Image, queue_size=1)
        self._pub_info = rospy.Publisher(f"{ns}/camera_info", CameraInfo, queue_size=1)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self.sent = 0

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=10)

    def _run(self) -> None:
        effects = CameraEffects(defocus_sigma_px=0.5, noise_sigma=2.0, jpeg_quality=None)
        pose = RelativePose.from_screen_distance(1.0)
        shot = None
        next_t = time.monotonic()
        while not self._stop.is_set():
            if self.sent % 3 == 0 or shot is None:
                screen = self._renderer.render(Packet(v=0.2, omega=0.0, seq=(self.sent // 3) % 4096))
                shot = self._camera.capture(screen, pose, effects)
            img = array_to_image(shot.image)
            img.header.stamp = rospy.Time.now()
            info = intrinsics_to_camera_info(self.intrinsics)
            info.header = img.header
            self._pub_info.publish(info)
            self._pub_image.publish(img)
            self.sent += 1
            next_t += 1 / 30
            self._stop.wait(max(0.0, next_t - time.monotonic()))


def main() -> int:
    ns, node, window_s = sys.argv[1], sys.argv[2], float(sys.argv[3])
    rospy.init_node("oisac_async_probe", anonymous=True, disable_signals=True)
    cmds: list[list[float]] = []  # [receipt time (monotonic), v, omega]
    diags: list[dict[str, Any]] = []
    rospy.Subscriber(
        f"{ns}/cmd_vel",
        Twist,
        lambda m: cmds.append([time.monotonic(), m.linear.x, m.angular.z]),
        queue_size=100,
    )
    rospy.Subscriber(
        f"/{node}/diagnostics", String, lambda m: diags.append(json.loads(m.data)), queue_size=100
    )
    feed = LeaderFeed(ns)
    feed.start()
    out: dict[str, Any] = {"error": None}
    try:
        deadline = time.monotonic() + 60
        while not cmds and time.monotonic() < deadline:
            time.sleep(0.1)
        if not cmds:
            out["error"] = "the follower node never published a command"
        else:
            time.sleep(1.0)
            first = len(cmds)
            time.sleep(window_s)
            out["window"] = cmds[first:]
            time.sleep(2.5)  # one more diagnostics report after the window
    finally:
        feed.stop()
        out.update(sent=feed.sent, cmds=list(cmds), diags=list(diags))
        print(json.dumps(out))
        rospy.signal_shutdown("probe done")
    return 0 if out["error"] is None else 1


if __name__ == "__main__":
    sys.exit(main())
