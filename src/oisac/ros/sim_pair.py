"""Simulated robot pair node: the formation simulator behind ROS topics.

Drives the leader along a scenario's velocity profile (publishing its velocity, the topic the
leader screen node shows, at the scenario's f_pub), takes the follower's velocity commands,
moves both unicycles, and publishes what the follower's camera sees of the leader's screen
(the screen node's ``frame`` topic) through the camera model, so that the same follower node
that runs on a robot closes the loop. Publishes camera ``image_raw`` (bgr8) and
``camera_info``, both robots' odometry, and the ground truth (``~relative_pose`` and
``~formation_error``, geometry_msgs/Pose2D).

Parameters: ``~scenario`` (built-in name or TOML file, ``straight``), ``~leader_velocity_topic``
(``leader/cmd_vel``), ``~follower_cmd_topic`` (``mobile_base/commands/velocity``),
``~screen_topic`` (``leader_screen/frame``), ``~camera_ns`` (``camera/rgb``), ``~seed`` (1),
``~status_every`` (5 s: a status line with the time, the true formation error and the gap; 0:
none), ``~stop_at_end`` (false; true, as ``sim_pair.launch`` sets it: the node shuts down when the
scenario's duration is over, and the launch marks it required, so that the whole loop stops
with it), ``~sim_clock``
(false; true: this node publishes ``/clock`` and steps the robots itself, ``~speed`` (1.0) times
real time; run every node with ``/use_sim_time`` true, as ``sim_loop.launch sim_time:=true``
does, and the loop runs in simulated time and its bags replay exactly).
"""

from __future__ import annotations

import math
import threading
import time

import numpy as np
import rospy
from geometry_msgs.msg import Pose2D, Twist
from nav_msgs.msg import Odometry
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import CameraInfo, Image

from oisac.control.law import VelocityLimits, formation_error
from oisac.core.kinematics import relative_pose, world_leader
from oisac.errors import OisacError
from oisac.link.layout import ScreenLayout
from oisac.ros.convert import array_to_image, image_to_array, intrinsics_to_camera_info
from oisac.sensing.camera import CameraIntrinsics
from oisac.sensing.geometry import RelativePose
from oisac.sim.camera_model import CameraEffects, CameraModel
from oisac.sim.drive import SUBSTEP, Body, leader_command
from oisac.sim.robot import KobukiBase, RobotModel
from oisac.sim.scenario import builtin_scenarios, load_scenario

__all__ = ["SimPairNode", "main"]

MAX_CATCH_UP = 15  # substeps one timer callback may run to catch up with the clock (0.1 s)


def _odom(pose: np.ndarray, u: np.ndarray, frame: str, stamp: rospy.Time) -> Odometry:
    msg = Odometry()
    msg.header.stamp = stamp
    msg.header.frame_id = "world"
    msg.child_frame_id = frame
    msg.pose.pose.position.x, msg.pose.pose.position.y = float(pose[0]), float(pose[1])
    msg.pose.pose.orientation.z, msg.pose.pose.orientation.w = math.sin(pose[2] / 2), math.cos(pose[2] / 2)
    msg.twist.twist.linear.x, msg.twist.twist.angular.z = float(u[0]), float(u[1])
    return msg


class SimPairNode:
    """The simulated pair's state (construct after ``rospy.init_node``)."""

    def __init__(self) -> None:
        name = str(rospy.get_param("~scenario", "straight"))
        known = builtin_scenarios()
        try:
            self.scenario = known[name] if name in known else load_scenario(name)
        except OisacError as err:
            raise rospy.ROSInitException(str(err)) from None
        sc = self.scenario
        self.intrinsics = CameraIntrinsics.default()
        self.layout = ScreenLayout.for_mode(sc.follower.mode)
        rng = np.random.default_rng(int(rospy.get_param("~seed", sc.seed)))
        self.camera = CameraModel(rng, intrinsics=self.intrinsics, layout=self.layout)
        # the same Turtlebot2 bases as the closed-loop simulator, drawn from the seed
        robot = RobotModel.turtlebot2()
        trial = robot.draw(int(rospy.get_param("~seed", sc.seed)))
        limits = (robot.accel_max_v, robot.accel_max_w)
        self._follower = Body(
            KobukiBase(robot.follower_tau, robot.dead_time, limits, trial.follower_ratio, SUBSTEP),
            np.zeros(3),
        )
        self._leader = Body(
            KobukiBase(robot.leader_tau, robot.dead_time, limits, trial.leader_ratio, SUBSTEP),
            world_leader(np.zeros(3), sc.s0),
        )
        self._accel = np.array([VelocityLimits().dv_max, VelocityLimits().domega_max])
        self.u_lcmd = np.zeros(2)  # the leader's command
        self.u_cmd = np.zeros(2)
        self._sim_t = 0.0  # simulated time the bodies have reached
        self.screen: np.ndarray | None = None
        self._screen_id = 0
        self._lock = threading.Lock()
        self._t0 = rospy.get_time()
        self._t = 0.0
        ns = str(rospy.get_param("~camera_ns", "camera/rgb")).rstrip("/")
        self.pub_leader_vel = rospy.Publisher(
            str(rospy.get_param("~leader_velocity_topic", "leader/cmd_vel")), Twist, queue_size=10
        )
        self.pub_image = rospy.Publisher(f"{ns}/image_raw", Image, queue_size=1)
        self.pub_info = rospy.Publisher(f"{ns}/camera_info", CameraInfo, queue_size=1)
        self.pub_leader_odom = rospy.Publisher("leader/odom", Odometry, queue_size=1)
        self.pub_follower_odom = rospy.Publisher("odom", Odometry, queue_size=1)
        self.pub_truth = rospy.Publisher("~relative_pose", Pose2D, queue_size=1)
        self.pub_error = rospy.Publisher("~formation_error", Pose2D, queue_size=1)
        rospy.Subscriber(
            str(rospy.get_param("~follower_cmd_topic", "mobile_base/commands/velocity")),
            Twist,
            self._on_cmd,
            queue_size=1,
        )
        rospy.Subscriber(
            str(rospy.get_param("~screen_topic", "leader_screen/frame")),
            Image,
            self._on_screen,
            queue_size=1,
            buff_size=2**24,
        )
        self._stop_at_end = bool(rospy.get_param("~stop_at_end", False))
        status_every = float(rospy.get_param("~status_every", 5.0))
        if status_every > 0:
            self._status_timer = rospy.Timer(rospy.Duration(status_every), self._on_status)
        self._speed = float(rospy.get_param("~speed", 1.0))
        if not (math.isfinite(self._speed) and 0.05 <= self._speed <= 50.0):
            raise rospy.ROSInitException(f"~speed must be in [0.05, 50], got {self._speed!r}")
        if bool(rospy.get_param("~sim_clock", False)):
            # simulated time: this node is the clock (/clock), stepping the bodies on its own;
            # every node that runs with /use_sim_time follows it, at ~speed times real time
            self._clock_pub = rospy.Publisher("/clock", Clock, queue_size=10)
            self._clock_thread = threading.Thread(target=self._run_clock, name="sim-clock", daemon=True)
            self._clock_thread.start()
        else:
            self._move_timer = rospy.Timer(rospy.Duration(1 / 150), self._on_move)
        self._pub_timer = rospy.Timer(rospy.Duration(1 / sc.f_pub), self._on_publish)
        self._cam_timer = rospy.Timer(rospy.Duration(1 / sc.camera.fps), self._on_camera)

    def _on_cmd(self, msg: Twist) -> None:
        with self._lock:
            self.u_cmd = np.array([msg.linear.x, msg.angular.z], dtype=np.float64)

    def _on_screen(self, msg: Image) -> None:
        try:
            frame = image_to_array(msg)
        except OisacError as err:
            rospy.logwarn_throttle(5, f"screen frame skipped: {err}")
            return
        if frame.shape != (self.layout.height_px, self.layout.width_px):
            rospy.logwarn_throttle(5, f"screen frame has shape {frame.shape}, expected the layout's")
            return
        with self._lock:
            self.screen = frame
            self._screen_id += 1

    @property
    def leader(self) -> np.ndarray:
        """The leader's world pose."""
        return self._leader.pose

    @property
    def follower(self) -> np.ndarray:
        """The follower's world pose."""
        return self._follower.pose

    @property
    def u_leader(self) -> np.ndarray:
        """The leader's actual velocity."""
        return self._leader.velocity

    @property
    def u_base(self) -> np.ndarray:
        """The follower's actual velocity."""
        return self._follower.velocity

    def _substep(self) -> None:
        """One substep of both bodies (hold the lock)."""
        seg = self.scenario.segment_at(self._sim_t)[1]
        self.u_lcmd = leader_command(self.u_lcmd, np.array([seg.v, seg.omega]), self._accel, False)
        self._leader.step(self.u_lcmd)
        self._follower.step(self.u_cmd)
        self._sim_t += SUBSTEP

    def _run_clock(self) -> None:
        """The simulated clock: a substep, then /clock, every SUBSTEP / ~speed seconds of wall time."""
        period = SUBSTEP / self._speed
        next_wall = time.monotonic()
        while not rospy.is_shutdown():
            with self._lock:
                self._substep()
                t = self._t = self._sim_t
                ended = self._stop_at_end and t >= self.scenario.duration
            self._clock_pub.publish(Clock(clock=rospy.Time.from_sec(t)))
            if ended:
                self._end()
                return
            next_wall += period
            time.sleep(max(0.0, next_wall - time.monotonic()))

    def _end(self) -> None:
        rospy.loginfo(f"sim_pair: the scenario ended at {self.scenario.duration:g} s")
        rospy.signal_shutdown("scenario ended")

    def _on_move(self, _event: object) -> None:
        """Step both bodies in the simulator's substeps up to the clock (at most 0.1 s at once)."""
        with self._lock:
            t = rospy.get_time() - self._t0
            self._t = t
            for _ in range(MAX_CATCH_UP):
                if self._sim_t + SUBSTEP > t:
                    break
                self._substep()
            else:
                self._sim_t = max(self._sim_t, t - SUBSTEP)  # fell behind: drop the backlog
            ended = self._stop_at_end and self._sim_t >= self.scenario.duration
        if ended:
            self._end()

    def _on_status(self, _event: object) -> None:
        """One line: simulated time, true formation error and gap (ground truth)."""
        with self._lock:
            t, s = self._sim_t, relative_pose(self.leader, self.follower)
        eps = formation_error(s, self.scenario.segment_at(t)[1].s_bar)
        gap = float(np.hypot(s[0], s[1]))
        rospy.loginfo(
            f"sim_pair: t {t:5.1f}/{self.scenario.duration:g} s, error x {eps[0]:+.3f} y {eps[1]:+.3f} m, "
            f"gap {gap:.3f} m"
        )

    def _on_publish(self, _event: object) -> None:
        with self._lock:
            u = self.u_lcmd.copy()  # the leader publishes its command, as a robot's planner does
        twist = Twist()
        twist.linear.x, twist.angular.z = float(u[0]), float(u[1])
        self.pub_leader_vel.publish(twist)

    def _on_camera(self, _event: object) -> None:
        with self._lock:
            s = relative_pose(self.leader, self.follower)
            screen, screen_id = self.screen, self._screen_id
            leader, follower, u_l, u_f, t = self.leader, self.follower, self.u_leader, self.u_base, self._t
        stamp = rospy.Time.now()
        if screen is not None:
            blur = self.intrinsics.fx * abs(u_f[1]) * self.scenario.camera.exposure
            shot = self.camera.capture(
                screen,
                RelativePose(float(s[0]), float(s[1]), float(s[2])),
                CameraEffects(defocus_sigma_px=0.5, motion_blur_px=blur, noise_sigma=2.0, jpeg_quality=None),
                screen_id=screen_id,
            )
            img = array_to_image(shot.image)
            img.header.stamp = stamp
            img.header.frame_id = "camera_rgb_optical_frame"
            info = intrinsics_to_camera_info(self.intrinsics)
            info.header = img.header
            self.pub_info.publish(info)
            self.pub_image.publish(img)
        self.pub_leader_odom.publish(_odom(leader, u_l, "leader/base_link", stamp))
        self.pub_follower_odom.publish(_odom(follower, u_f, "base_link", stamp))
        self.pub_truth.publish(Pose2D(x=float(s[0]), y=float(s[1]), theta=float(s[2])))
        eps = formation_error(s, self.scenario.segment_at(t)[1].s_bar)
        self.pub_error.publish(Pose2D(x=float(eps[0]), y=float(eps[1]), theta=float(eps[2])))


def main() -> None:
    """Entry point: ``python -m oisac.ros.sim_pair``."""
    rospy.init_node("sim_pair")
    SimPairNode()
    rospy.spin()


if __name__ == "__main__":
    main()
