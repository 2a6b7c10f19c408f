"""The follower node's control loop never waits for vision, over a real ROS master.

A follower node whose receiver takes 2 s per decode (``tests/ros_slow_follower.py``) is fed a
rendered leader screen at 30 Hz: it must still publish its command at 10 Hz, and a stop, since
every frame it decodes is too old to use. With the real receiver the same feed is decoded and
followed. Without rospy these tests are skipped, unless OISAC_REQUIRE_ROS=1 (as in CI).
"""

# ruff: noqa: E402 - rospy is imported (or the module skipped) before the ROS imports
from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

if os.environ.get("OISAC_REQUIRE_ROS") == "1":
    import rospy
rospy = pytest.importorskip("rospy")
from geometry_msgs.msg import Twist
from sensor_msgs.msg import CameraInfo, Image
from std_msgs.msg import String

from oisac.link.packet import Packet
from oisac.link.transmitter import FrameRenderer
from oisac.ros.convert import array_to_image, intrinsics_to_camera_info
from oisac.ros.decode_worker import LatestWorker
from oisac.sensing.camera import CameraIntrinsics
from oisac.sensing.geometry import RelativePose
from oisac.sim.camera_model import CameraEffects, CameraModel

SLOW_FOLLOWER = Path(__file__).with_name("ros_slow_follower.py")
Start = Callable[..., "subprocess.Popen[bytes]"]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.fixture(scope="module")
def ros_start() -> Iterator[Start]:
    """A private rosmaster and a function that starts a node: ``start(argv, name, **params)``."""
    port = _free_port()
    env = dict(
        os.environ,
        ROS_MASTER_URI=f"http://127.0.0.1:{port}",
        ROS_IP="127.0.0.1",
        ROS_HOME=os.environ.get("TMPDIR", "/tmp"),
    )
    env.pop("ROS_HOSTNAME", None)
    master = subprocess.Popen(
        ["rosmaster", "--core", "-p", str(port)],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    os.environ.update({k: env[k] for k in ("ROS_MASTER_URI", "ROS_IP")})
    import rosgraph

    deadline = time.monotonic() + 20
    while not rosgraph.Master("/probe", master_uri=env["ROS_MASTER_URI"]).is_online():
        if time.monotonic() > deadline:
            master.kill()
            pytest.fail("rosmaster did not come up")
        time.sleep(0.2)
    rospy.init_node("oisac_async_test", anonymous=True, disable_signals=True)
    procs: list[subprocess.Popen[bytes]] = []

    def start(argv: list[str], name: str, **params: object) -> subprocess.Popen[bytes]:
        args = [sys.executable, *argv, f"__name:={name}"] + [f"_{k}:={v}" for k, v in params.items()]
        p = subprocess.Popen(args, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        procs.append(p)
        return p

    yield start
    for p in procs:
        p.terminate()
    for p in procs:
        try:
            p.wait(timeout=10)
        except subprocess.TimeoutExpired:
            p.kill()
    rospy.signal_shutdown("tests done")
    master.terminate()
    master.wait(timeout=10)


class LeaderFeed:
    """Publishes what the follower's camera sees of a leader screen 1 m ahead, at 30 Hz.

    The screen shows v = 0.2 m/s with a sequence number that advances every third camera frame
    (a 10 Hz link seen by a 30 Hz camera); each image goes with a CameraInfo, both stamped now.
    """

    def __init__(self, ns: str) -> None:
        self.intrinsics = CameraIntrinsics.default()
        self._renderer = FrameRenderer(mode="default")
        self._camera = CameraModel(np.random.default_rng(0), intrinsics=self.intrinsics)
        self._pub_image = rospy.Publisher(f"{ns}/image_raw", Image, queue_size=1)
        self._pub_info = rospy.Publisher(f"{ns}/camera_info", CameraInfo, queue_size=1)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self.sent = 0

    def __enter__(self) -> LeaderFeed:
        self._thread.start()
        return self

    def __exit__(self, *_exc: object) -> None:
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


class Recorder:
    """Receipt times (test process's monotonic clock) of the node's commands, and its diagnostics."""

    def __init__(self, cmd_topic: str, node: str) -> None:
        self.cmds: list[tuple[float, float, float]] = []  # (received, v, omega)
        self.diags: list[dict[str, Any]] = []
        self._subs = [
            rospy.Subscriber(cmd_topic, Twist, self._on_cmd, queue_size=100),
            rospy.Subscriber(f"/{node}/diagnostics", String, self._on_diag, queue_size=100),
        ]

    def _on_cmd(self, msg: Twist) -> None:
        self.cmds.append((time.monotonic(), msg.linear.x, msg.angular.z))

    def _on_diag(self, msg: String) -> None:
        self.diags.append(json.loads(msg.data))

    def wait_for_commands(self, timeout: float = 60.0) -> None:
        deadline = time.monotonic() + timeout
        while not self.cmds:
            if time.monotonic() > deadline:
                pytest.fail("the follower node never published a command")
            time.sleep(0.1)

    def rate(self, duration: float) -> tuple[float, float, list[tuple[float, float, float]]]:
        """Record ``duration`` s of commands from now: their mean rate (Hz), longest gap (s), and them."""
        first = len(self.cmds)
        time.sleep(duration)
        window = self.cmds[first:]
        if len(window) < 2:
            pytest.fail(f"{len(window)} commands in {duration} s")
        times = np.array([c[0] for c in window])
        return (len(times) - 1) / float(times[-1] - times[0]), float(np.diff(times).max()), window

    def close(self) -> None:
        for sub in self._subs:
            sub.unregister()


@pytest.mark.parametrize("wait", ["sleep", "busy"])
def test_follower_publishes_on_time_and_stops_while_each_decode_takes_2_s(ros_start, wait):
    """Issue 13: 10 Hz ± 10% while a 2 s decode is forced; every frame comes too late: a stop."""
    ns, node = f"slow_{wait}", f"slow_follower_{wait}"
    rec = Recorder(f"/{ns}/cmd_vel", node)
    ros_start(
        [str(SLOW_FOLLOWER), "2.0", wait],
        node,
        image_topic=f"{ns}/image_raw",
        camera_info_topic=f"{ns}/camera_info",
        cmd_topic=f"{ns}/cmd_vel",
        s_bar="[0.75,0.0,0.0]",
    )
    try:
        with LeaderFeed(ns) as feed:
            rec.wait_for_commands()
            time.sleep(1.0)
            rate, gap, window = rec.rate(6.0)  # three forced decodes, at least
            time.sleep(2.5)  # one more diagnostics report after the window
        assert feed.sent > 200
        print(f"{wait}: {rate:.3f} Hz over {len(window)} commands, longest gap {gap * 1e3:.0f} ms")
        assert 9.0 <= rate <= 11.0
        # the leader is 0.25 m too far and driving: a fresh frame would drive the follower on
        assert all(v == 0.0 and w == 0.0 for _, v, w in rec.cmds)
        decoded = [d for d in rec.diags if d["decode_ms_max"] is not None]
        assert decoded and min(d["decode_ms_max"] for d in decoded) >= 1900.0
        assert sum(d["late"] for d in rec.diags) >= 3 and sum(d["frames"] for d in rec.diags) >= 3
        assert sum(d["dropped"] for d in rec.diags) > 100  # 30 Hz in, 0.5 Hz decoded
        assert any(d["decoding_s"] is not None for d in rec.diags)
        assert all(d["decoder_alive"] for d in rec.diags)
        ages = [d["frame_age_s"] for d in rec.diags if d["frame_age_s"] is not None]
        assert ages and max(ages) >= 2.0  # the newest decoded image is always over 2 s old
    finally:
        rec.close()


def test_follower_with_the_real_receiver_decodes_and_follows(ros_start):
    ns, node = "fast", "fast_follower"
    rec = Recorder(f"/{ns}/cmd_vel", node)
    ros_start(
        ["-m", "oisac.ros.follower_node"],
        node,
        image_topic=f"{ns}/image_raw",
        camera_info_topic=f"{ns}/camera_info",
        cmd_topic=f"{ns}/cmd_vel",
        s_bar="[0.75,0.0,0.0]",
    )
    try:
        with LeaderFeed(ns):
            rec.wait_for_commands()
            time.sleep(1.0)
            rate, _, window = rec.rate(4.0)
            time.sleep(1.5)
        assert 9.0 <= rate <= 11.0
        assert max(v for _, v, _ in window) > 0.1  # the leader is ahead and driving: it follows
        reports = [d for d in rec.diags if d["frames"]]
        assert reports and max(d["packet_rate"] for d in reports) > 0.9
        assert sum(d["late"] for d in reports) == 0
        assert max(d["decode_ms_max"] for d in reports) < 500.0
    finally:
        rec.close()


def test_latest_worker_keeps_the_newest_item_and_stops():
    gate = threading.Event()
    seen: list[int] = []

    def handle(item: int) -> None:
        gate.wait(timeout=10)
        seen.append(item)

    worker: LatestWorker[int] = LatestWorker(handle, name="test-worker")
    worker.start()
    worker.submit(0)
    deadline = time.monotonic() + 10
    while worker.take_stats().running_s is None:  # 0 is being handled
        assert time.monotonic() < deadline
        time.sleep(0.01)
    for i in range(1, 6):
        worker.submit(i)  # 1..4 replaced before the worker is free
    gate.set()
    while len(seen) < 2:
        assert time.monotonic() < deadline
        time.sleep(0.01)
    stats = worker.take_stats()
    assert seen == [0, 5] and stats.dropped == 4 and stats.handled == 2
    assert stats.busy_ms_max is not None and stats.running_s is None
    worker.stop(timeout=5)
    assert not worker.alive
    worker.submit(6)  # after stop: kept nowhere, handled never
    time.sleep(0.1)
    assert seen == [0, 5]
