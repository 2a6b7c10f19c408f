"""Follower node: camera images in, base velocity out (oisac or EKF follower).

Subscribes sensor_msgs/Image and CameraInfo from a camera driver (defaults fit an
openni/Kinect ``camera/rgb/...``), decodes the newest frame with the receiver, and every
``~period`` runs pose estimation, gate, control law and smoother
(:class:`oisac.control.follower.Follower`), publishing geometry_msgs/Twist on ``~cmd_topic``
(Turtlebot2: ``mobile_base/commands/velocity``), the relative pose (``~pose``,
geometry_msgs/Pose2D), the leader velocity it used (``~leader_velocity``, TwistStamped) and
once a second a JSON diagnostics line (``~diagnostics``, std_msgs/String, see
:meth:`FollowerNode.diagnostics`).

Threads: the control never waits for vision. The image callback only puts the image in a
slot of one (:class:`oisac.ros.decode_worker.LatestWorker`; an image not yet decoded when a
newer one arrives is dropped and counted). A decode thread decodes it without holding the
follower's lock, then takes the lock just to hand the result over. The control timer takes
the same lock only for the control step, so it publishes every period however long a decode
takes. The Follower's hold time is the watchdog: a decoded frame is handed over as received
when its decode finished, on the node's clock, and a frame whose decode finished more than
``~hold_time`` after the image arrived is not used at all (counted as ``late``), so that
without fresh frames the follower brakes to a stop within its smoother's limits.

Parameters: ``~image_topic``, ``~camera_info_topic``, ``~cmd_topic``, ``~follower``
(``oisac``|``paper``|``ekf``; ``paper`` is the paper's follower on the paper's link),
``~mode`` (``default``|``paper``, for the others), ``~layout`` (a screen layout file, the
leader's; see :mod:`oisac.ros.layout_param`), ``~s_bar`` ([x, y, gamma]), ``~period``
(0.1 s), ``~hold_time`` (0.5 s), ``~link_latency`` (0.085 s), ``~estimator`` (planar|paper),
``~key_file`` (shared key; default ``$OISAC_KEY``: then only authenticated packets, and the
pose only from frames whose packet was accepted), ``~key_clock`` (``wall``|``ros``) and
``~key_max_lead`` (0.5 s), see :mod:`oisac.ros.keys`; ``~odom_topic`` (nav_msgs/Odometry,
default ``odom``: the base's measured velocity for the cross-checks and the EKF; without it the
last command stands in), ``~leader_rate`` (the leader's publication rate, 20 Hz),
``~actuation_delay`` (0.17 s: from a command to the base moving; with the period, the safety
filter's reaction time), ``~stamp_slack`` (0.05 s: how far an image's header stamp may lie
after its arrival; later ones are refused as from the future), ``~camera_yaw`` (rad, 0) and
``~camera_yaw_weight`` (0): the camera's yaw from an earlier drive and how many samples it
had, see :mod:`oisac.estimation.camera_yaw` (the node keeps estimating it on straight
stretches: diagnostics ``camera_yaw``, ``camera_yaw_samples``) and ``~column_design``
(``predecessor``, default, or ``leader``: in a column, publish on ``~relay``
(std_msgs/Float32MultiArray ``[v, accel, age, hops]``, every period) what this follower knows of
the column's leader, for its own screen node to relay, and let the relays of the robot ahead cap
its feed-forward; see :mod:`oisac.control.column`; and on ``~plan``, ``[v, lead]``, the planned
stop of the robot ahead still to come, for its screen node's ``~plan_topic``, see
:mod:`oisac.control.preview`). A plan packet on the screen ahead (a leader whose planner shows
its next speed change) caps the oisac follower's feed-forward from the moment it is due.
``~exposure_control`` (false): meter the camera's exposure on the leader's screen, reading the
driver's exposure on ``~camera_exposure_topic`` and publishing ``~exposure_request``; see
:mod:`oisac.ros.exposure`.
"""

from __future__ import annotations

import json
import statistics
import sys
import threading
from collections.abc import Callable
from dataclasses import replace
from typing import Any, Protocol

import numpy as np
import rospy
from geometry_msgs.msg import Pose2D, Twist, TwistStamped
from nav_msgs.msg import Odometry
from sensor_msgs.msg import CameraInfo, Image
from std_msgs.msg import Float32MultiArray, String

from oisac.control.column import RELAY_EVERY, ColumnParams
from oisac.control.follower import Follower, FollowerConfig
from oisac.control.freshness import FreshnessParams
from oisac.errors import OisacError
from oisac.estimation.tuned import tuned_ekf
from oisac.link.auth import LinkKey
from oisac.link.layout import ScreenLayout
from oisac.link.packet import Mode
from oisac.link.receiver import Receiver, RxResult
from oisac.ros.convert import camera_info_to_intrinsics, image_to_array
from oisac.ros.decode_worker import LatestWorker
from oisac.ros.exposure import ExposureLink, exposure_enabled
from oisac.ros.keys import key_max_lead, link_key_and_clock
from oisac.ros.layout_param import layout_param
from oisac.sensing.camera import CameraIntrinsics

__all__ = ["FollowerNode", "FrameDecoder", "ReceiverFactory", "main"]

_ODOM_MAX_AGE = 0.5  # s, odometry older than this is not the base's motion now (Kobuki: 50 Hz)


class FrameDecoder(Protocol):
    """What the node needs of a receiver (:class:`~oisac.link.receiver.Receiver`)."""

    def receive(self, image: object) -> RxResult:
        """Decode one camera image."""
        ...


class ReceiverFactory(Protocol):
    """Makes the node's receiver once the camera's intrinsics are known (``Receiver`` is one)."""

    def __call__(
        self,
        *,
        mode: Mode,
        layout: ScreenLayout,
        intrinsics: CameraIntrinsics,
        key: LinkKey | None,
        clock: Callable[[], float] | None,
        max_lead: float,
    ) -> FrameDecoder:
        """A receiver for this camera and the node's link settings."""
        ...


class FollowerNode:
    """The follower node's state and callbacks (construct after ``rospy.init_node``).

    Args:
        receiver_factory: Makes the receiver from the camera's intrinsics and the node's link
            settings, called with keywords ``mode``, ``layout``, ``intrinsics``, ``key``, ``clock`` and
            ``max_lead`` on the first camera_info. Defaults to
            :class:`~oisac.link.receiver.Receiver`.
    """

    def __init__(self, receiver_factory: ReceiverFactory = Receiver) -> None:
        kind = str(rospy.get_param("~follower", "oisac"))
        # the paper's follower is the paper's link too; the others read the link ~mode says
        self.mode = Mode.PAPER if kind == "paper" else Mode.parse(str(rospy.get_param("~mode", "default")))
        self.layout = layout_param(self.mode)
        s_bar = rospy.get_param("~s_bar", [0.75, 0.0, 0.0])
        self.s_bar = np.array([float(v) for v in s_bar], dtype=np.float64)
        if self.s_bar.shape != (3,):
            raise rospy.ROSInitException("~s_bar must be [x, y, gamma]")
        common: dict[str, Any] = {
            "period": float(rospy.get_param("~period", 0.1)),
            "hold_time": float(rospy.get_param("~hold_time", 0.5)),
            "link_latency": float(rospy.get_param("~link_latency", 0.085)),
            "leader_rate": float(rospy.get_param("~leader_rate", 20.0)),
            # half a period + the Kobuki's 0.10 s wheel-speed response + one 50 Hz cycle, as
            # oisac.sim.robot.RobotModel takes them (the safety filter's reaction time)
            "actuation_delay": float(rospy.get_param("~actuation_delay", 0.17)),
            # how far a frame's header stamp may lie after its arrival on this node's clock: a
            # camera whose clock runs ahead by more has every frame refused (diagnostics:
            # future_frames); raise it for a networked camera without a synchronised clock
            "freshness": FreshnessParams(future_slack=float(rospy.get_param("~stamp_slack", 0.05))),
            # the camera's yaw on the robot from an earlier drive (diagnostics: camera_yaw, the
            # estimate the follower keeps refining on straight stretches, and camera_yaw_samples)
            "camera_yaw": float(rospy.get_param("~camera_yaw", 0.0)),
            "camera_yaw_weight": int(rospy.get_param("~camera_yaw_weight", 0)),
        }
        if kind != "paper":
            common["estimator"] = str(rospy.get_param("~estimator", "planar"))
            common["predict"] = self.mode is Mode.DEFAULT
            design = str(rospy.get_param("~column_design", "predecessor"))
            if design not in ("predecessor", "leader"):
                raise rospy.ROSInitException(f"~column_design must be predecessor or leader, got {design!r}")
            # a column's spacing: s of the follower's own speed added to the distance of s_bar
            time_gap = rospy.get_param("~time_gap", 0.0)  # checked by ColumnParams
            relay_every = RELAY_EVERY if design == "leader" else 0
            # s a follower that lost the robot ahead turns in place towards where it saw it
            search_time = rospy.get_param("~search_time", 0.0)
        if kind == "ekf":
            common["ekf"] = tuned_ekf()  # the benchmark as tuned (oisac tune-ekf), as in the simulator
        try:
            if kind != "paper":
                common["column"] = ColumnParams(
                    relay_every=relay_every, time_gap=time_gap, search_time=search_time
                )
            self.config = FollowerConfig.for_kind(kind, **common)
        except OisacError as err:
            raise rospy.ROSInitException(f"~follower: {err}") from None
        self.key, self.key_clock = link_key_and_clock()
        self.key_max_lead = key_max_lead()
        if self.key is not None:
            self.config = replace(self.config, authenticated=True)
        self._receiver_factory = receiver_factory
        # the follower's lock: held only to hand a decoded frame over and for one control step
        self._lock = threading.Lock()
        self.receiver: FrameDecoder | None = None  # used by the decode thread only
        self.follower: Follower | None = None
        self._ready = threading.Event()  # receiver and follower exist
        self._frames = self._found = self._packets = self._late = 0
        self._rx_ms: list[float] = []
        self._newest_arrival: float | None = None  # node time the newest decoded image arrived
        self._odom: tuple[float, np.ndarray] | None = None  # (node time, [v, omega]) from odometry
        self._worker: LatestWorker[tuple[Image, float]] = LatestWorker(self._decode, name="oisac-decode")
        self.pub_cmd = rospy.Publisher(
            str(rospy.get_param("~cmd_topic", "mobile_base/commands/velocity")), Twist, queue_size=1
        )
        self.pub_pose = rospy.Publisher("~pose", Pose2D, queue_size=1)
        self.pub_leader = rospy.Publisher("~leader_velocity", TwistStamped, queue_size=1)
        self.pub_diag = rospy.Publisher("~diagnostics", String, queue_size=1)
        self.pub_relay = (
            rospy.Publisher("~relay", Float32MultiArray, queue_size=1) if self.config.column.relays else None
        )
        # the planned stop of the robot ahead, passed on to this robot's screen node (~plan_topic)
        self.pub_plan = (
            rospy.Publisher("~plan", Float32MultiArray, queue_size=1) if self.config.column.relays else None
        )
        self.exposure = ExposureLink() if exposure_enabled() else None
        self._worker.start()
        rospy.on_shutdown(self.shutdown)
        rospy.Subscriber(
            str(rospy.get_param("~camera_info_topic", "camera/rgb/camera_info")),
            CameraInfo,
            self._on_info,
            queue_size=1,
        )
        rospy.Subscriber(
            str(rospy.get_param("~image_topic", "camera/rgb/image_raw")),
            Image,
            self._on_image,
            queue_size=1,
            buff_size=2**24,
        )
        # the base's own motion for the cross-checks and the EKF (Kobuki publishes "odom")
        rospy.Subscriber(str(rospy.get_param("~odom_topic", "odom")), Odometry, self._on_odom, queue_size=1)
        self._timer = rospy.Timer(rospy.Duration(self.config.period), self._on_timer)
        self._diag_timer = rospy.Timer(rospy.Duration(1.0), self._on_diag)

    def shutdown(self) -> None:
        """Stop the decode thread (registered with ``rospy.on_shutdown``).

        Waits up to 0.5 s for a decode in progress to end; a longer one is left to the daemon
        thread, which the interpreter ends at exit.
        """
        self._worker.stop(timeout=0.5)

    def _on_info(self, msg: CameraInfo) -> None:
        if self._ready.is_set():
            return
        try:
            intr = camera_info_to_intrinsics(msg)
            receiver = self._receiver_factory(
                mode=self.mode,
                layout=self.layout,
                intrinsics=intr,
                key=self.key,
                clock=self.key_clock,
                max_lead=self.key_max_lead,
            )
        except OisacError as err:
            rospy.logerr_throttle(5, f"bad camera_info: {err}")
            return
        with self._lock:
            self.receiver = receiver
            self.follower = Follower(self.config, intr, self.layout)
        self._ready.set()

    def _on_image(self, msg: Image) -> None:
        # nothing here waits for a decode: the image goes to the decode thread's slot
        if self._ready.is_set():
            self._worker.submit((msg, rospy.get_time()))

    def _decode(self, job: tuple[Image, float]) -> None:
        """Decode one image (decode thread), then hand the result to the follower."""
        msg, arrival = job
        receiver = self.receiver
        if receiver is None:
            return
        try:
            image = image_to_array(msg)
            result = receiver.receive(image)
        except OisacError as err:
            rospy.logwarn_throttle(5, f"image skipped: {err}")
            return
        if self.exposure is not None:
            self.exposure.after_decode(image, result)
        now = rospy.get_time()  # received: when the decode finished, on the node's clock
        late = now - arrival > self.config.hold_time
        with self._lock:
            self._frames += 1
            self._found += result.points is not None
            self._packets += result.packet is not None
            self._rx_ms.append(result.timings.get("total", 0.0) * 1e3)
            self._newest_arrival = arrival
            if late:
                # older than the follower's hold time before it could be used: the follower
                # would take its pose as fresh, so it never sees it, and brakes without it
                self._late += 1
            elif self.follower is not None:
                # stamped at exposure (a camera driver's header), judged fresh by its decode's end
                self.follower.observe(msg.header.stamp.to_sec() or arrival, result, received=now)

    def _on_odom(self, msg: Odometry) -> None:
        twist = msg.twist.twist
        u = np.array([twist.linear.x, twist.angular.z], dtype=np.float64)
        with self._lock:
            self._odom = (rospy.get_time(), u) if np.isfinite(u).all() else None

    def _own_velocity(self, now: float) -> np.ndarray | None:
        """The base's measured velocity if odometry arrived within the last half second (else None)."""
        odom = self._odom
        if odom is None or not 0.0 <= now - odom[0] <= _ODOM_MAX_AGE:
            return None
        return odom[1]

    def _on_timer(self, _event: object) -> None:
        with self._lock:
            if self.follower is None:
                return
            now = rospy.get_time()
            cmd = self.follower.step(now, self.s_bar, own_velocity=self._own_velocity(now))
            s_meas, u_hat = self.follower.s_meas, self.follower.u_hat
            relay = self.follower.relay(now) if self.pub_relay is not None else None
            plan = self.follower.relay_plan(now) if self.pub_plan is not None else None
        twist = Twist()
        twist.linear.x, twist.angular.z = float(cmd[0]), float(cmd[1])
        self.pub_cmd.publish(twist)
        if s_meas is not None:
            self.pub_pose.publish(Pose2D(x=float(s_meas[0]), y=float(s_meas[1]), theta=float(s_meas[2])))
        lv = TwistStamped()
        lv.header.stamp = rospy.Time.now()
        lv.twist.linear.x, lv.twist.angular.z = float(u_hat[0]), float(u_hat[1])
        self.pub_leader.publish(lv)
        if relay is not None and self.pub_relay is not None:
            self.pub_relay.publish(Float32MultiArray(data=[relay.v, relay.accel, relay.age, relay.hops]))
        if plan is not None and self.pub_plan is not None:
            self.pub_plan.publish(Float32MultiArray(data=[plan.v, plan.lead]))

    def diagnostics(self) -> dict[str, Any]:
        """The counts since the last call (and reset them), as the ``~diagnostics`` line reports them.

        Returns:
            ``frames`` (decoded), ``detection_rate``, ``packet_rate``, ``receiver_ms_median``
            (the receiver's own timing), ``dropped`` (images replaced before they were decoded),
            ``late`` (decoded more than ``~hold_time`` after they arrived, not used),
            ``decode_ms_median`` and ``decode_ms_max`` (wall time per decode, conversion
            included), ``decoding_s`` (how long the decode now running has run, None when
            idle), ``frame_age_s`` (since the newest decoded image arrived, None before any),
            ``decoder_alive``, and ``follower`` (the Follower's own ``diagnostics()``, where
            it has one).
        """
        stats = self._worker.take_stats()
        now = rospy.get_time()
        with self._lock:
            frames, found, packets, late = self._frames, self._found, self._packets, self._late
            rx = self._rx_ms
            self._frames = self._found = self._packets = self._late = 0
            self._rx_ms = []
            arrival = self._newest_arrival
            report = getattr(self.follower, "diagnostics", None)
            follower = report() if callable(report) else None
        diag: dict[str, Any] = {
            "frames": frames,
            "detection_rate": found / frames if frames else None,
            "packet_rate": packets / frames if frames else None,
            "receiver_ms_median": statistics.median(rx) if rx else None,
            "dropped": stats.dropped,
            "late": late,
            "decode_ms_median": stats.busy_ms_median,
            "decode_ms_max": stats.busy_ms_max,
            "decoding_s": stats.running_s,
            "frame_age_s": None if arrival is None else now - arrival,
            "decoder_alive": self._worker.alive,
        }
        if isinstance(follower, dict):
            diag["follower"] = follower
        return diag

    def _on_diag(self, _event: object) -> None:
        self.pub_diag.publish(String(data=json.dumps(self.diagnostics(), default=_jsonable)))


def _jsonable(value: object) -> object:
    """What ``json.dumps`` cannot write itself: numpy scalars and arrays as numbers, else text."""
    tolist = getattr(value, "tolist", None)
    return tolist() if callable(tolist) else str(value)


def main() -> None:
    """Entry point: ``python -m oisac.ros.follower_node``."""
    rospy.init_node("oisac_follower")
    try:
        FollowerNode()
    except rospy.ROSInitException as err:  # a bad parameter: one line, no traceback
        sys.exit(f"follower_node: error: {err}")
    rospy.spin()


if __name__ == "__main__":
    main()
