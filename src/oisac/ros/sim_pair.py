"""Simulated robot pair node: the formation simulator behind ROS topics.

Drives the leader along a scenario's velocity profile (publishing its velocity, the topic the
leader screen node shows, at the scenario's f_pub), takes the follower's velocity commands,
moves both unicycles, and publishes what the follower's camera sees of the leader's screen
(the screen node's ``frame`` topic) through the camera model, so that the same follower node
that runs on a robot closes the loop. Publishes camera ``image_raw`` (bgr8) and
``camera_info``, both robots' odometry, and the ground truth (``~relative_pose`` and
``~formation_error``, geometry_msgs/Pose2D).

With ``~followers`` N > 1 (default 1) it simulates a column: the leader and N followers, each
holding the scenario's set-point to the robot ahead and starting at ``s0`` behind it. Follower
i's topics then live under ``robot<i>/`` (its camera, odometry and command), and its camera sees
the screen of the robot ahead: the leader's (``~screen_topic``) for the first, and
``robot<i-1>/leader_screen/frame`` (that follower's own screen node) for the others, as
``sim_column.launch`` wires them. Each follower's camera draws its own noise from the seed.

Parameters: ``~scenario`` (built-in name or TOML file, ``straight``), ``~leader_velocity_topic``
(``leader/cmd_vel``), ``~follower_cmd_topic`` (``mobile_base/commands/velocity``),
``~screen_topic`` (``leader_screen/frame``), ``~camera_ns`` (``camera/rgb``), ``~seed`` (1),
``~status_every`` (5 s: a status line with the time, the true formation error and the gap; 0:
none), ``~stop_at_end`` (false; true, as ``sim_pair.launch`` sets it: the node shuts down when the
scenario's duration is over, and the launch marks it required, so that the whole loop stops
with it), ``~sim_clock``
(false; true: this node publishes ``/clock`` and steps the robots itself, ``~speed`` (1.0) times
real time; run every node with ``/use_sim_time`` true, as ``sim_loop.launch sim_time:=true``
does, and the loop runs in simulated time and its bags replay exactly), ``~layout`` (the
screen layout file the camera models see, the leader screen's; default the scenario's mode's),
``~wait_for_nodes`` (60 s of wall time: the scenario holds at its start until the leader's
screen node, every follower's camera and command and every screen the cameras look at are
connected, or this long; 0: start at once).
A scenario with a ``plan_horizon`` has the leader's planner publish its next speed change on
``leader/plan`` (std_msgs/Float32MultiArray ``[v, lead]``), which ``sim_loop.launch`` and
``sim_column.launch`` give the leader's screen node as its ``~plan_topic``.
"""

from __future__ import annotations

import math
import sys
import threading
import time
from dataclasses import dataclass, field

import numpy as np
import rospy
from geometry_msgs.msg import Pose2D, Twist
from nav_msgs.msg import Odometry
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import CameraInfo, Image
from std_msgs.msg import Float32MultiArray

from oisac.control.column import ColumnParams
from oisac.control.law import VelocityLimits, formation_error
from oisac.control.preview import next_plan
from oisac.core.kinematics import relative_pose, world_leader
from oisac.errors import OisacError
from oisac.link.packet import Mode
from oisac.ros.convert import array_to_image, image_to_array, intrinsics_to_camera_info
from oisac.ros.layout_param import layout_param
from oisac.sensing.camera import CameraIntrinsics
from oisac.sensing.geometry import RelativePose
from oisac.sim.camera_model import CameraEffects, CameraModel
from oisac.sim.drive import SUBSTEP, Body, leader_command
from oisac.sim.robot import KobukiBase, RobotModel
from oisac.sim.scenario import builtin_scenarios, load_scenario
from oisac.sim.world import hop_seed, pose_behind

__all__ = ["SimPairNode", "main"]

MAX_CATCH_UP = 15  # substeps one timer callback may run to catch up with the clock (0.1 s)
WIRE_POLL = 0.05  # wall seconds between two looks at the topics' connections before the start


def _odom(pose: np.ndarray, u: np.ndarray, frame: str, stamp: rospy.Time) -> Odometry:
    msg = Odometry()
    msg.header.stamp = stamp
    msg.header.frame_id = "world"
    msg.child_frame_id = frame
    msg.pose.pose.position.x, msg.pose.pose.position.y = float(pose[0]), float(pose[1])
    msg.pose.pose.orientation.z, msg.pose.pose.orientation.w = math.sin(pose[2] / 2), math.cos(pose[2] / 2)
    msg.twist.twist.linear.x, msg.twist.twist.angular.z = float(u[0]), float(u[1])
    return msg


@dataclass
class _Follower:
    """One simulated follower: its body, camera, command and the screen of the robot ahead."""

    body: Body
    camera: CameraModel
    prefix: str  # its topics' namespace ("" for a pair, "robot<i>/" in a column)
    u_cmd: np.ndarray = field(default_factory=lambda: np.zeros(2))
    screen: np.ndarray | None = None  # the last frame of the screen ahead
    screen_id: int = 0
    pubs: dict[str, rospy.Publisher] = field(default_factory=dict)
    subs: dict[str, rospy.Subscriber] = field(default_factory=dict)


class SimPairNode:
    """The simulated pair's (or column's) state (construct after ``rospy.init_node``)."""

    def __init__(self) -> None:
        name = str(rospy.get_param("~scenario", "straight"))
        known = builtin_scenarios()
        try:
            self.scenario = known[name] if name in known else load_scenario(name)
        except OisacError as err:
            raise rospy.ROSInitException(str(err)) from None
        sc = self.scenario
        n = rospy.get_param("~followers", 1)
        if isinstance(n, bool) or not isinstance(n, int) or not 1 <= n <= 8:
            raise rospy.ROSInitException(f"~followers must be an integer in [1, 8], got {n!r}")
        self.intrinsics = CameraIntrinsics.default()
        # the followers' time gap (their ~time_gap), so that the errors logged are from the
        # set-point they hold
        try:
            self._spacing = ColumnParams(time_gap=rospy.get_param("~time_gap", 0.0))
        except OisacError as err:
            raise rospy.ROSInitException(f"~time_gap: {err}") from None
        self.layout = layout_param(Mode.parse(sc.follower.mode))
        seed = int(rospy.get_param("~seed", sc.seed))
        # the same Turtlebot2 bases as the closed-loop simulator, drawn from the seed
        robot = RobotModel.turtlebot2()
        trials = [robot.draw(hop_seed(seed, i + 1)) for i in range(n)]  # as the simulator's column
        limits = (robot.accel_max_v, robot.accel_max_w)
        self.followers: list[_Follower] = []
        pose = np.zeros(3)
        for i, trial in enumerate(trials):
            rng = np.random.default_rng(np.random.SeedSequence([seed, i]) if i else seed)
            base = KobukiBase(robot.follower_tau, robot.dead_time, limits, trial.follower_ratio, SUBSTEP)
            camera = CameraModel(rng, intrinsics=self.intrinsics, layout=self.layout)
            self.followers.append(_Follower(Body(base, pose), camera, "" if n == 1 else f"robot{i + 1}/"))
            pose = pose_behind(pose, np.array(sc.s0, dtype=np.float64))
        self._leader = Body(
            KobukiBase(robot.leader_tau, robot.dead_time, limits, trials[0].leader_ratio, SUBSTEP),
            world_leader(np.zeros(3), sc.s0),
        )
        self._accel = np.array([VelocityLimits().dv_max, VelocityLimits().domega_max])
        self.u_lcmd = np.zeros(2)  # the leader's command
        self._sim_t = 0.0  # simulated time the bodies have reached
        self._lock = threading.Lock()
        self._t0 = rospy.get_time()
        self._t = 0.0
        self._started = False  # the scenario's clock runs (every node it waits for is wired)
        self.pub_leader_vel = rospy.Publisher(
            str(rospy.get_param("~leader_velocity_topic", "leader/cmd_vel")), Twist, queue_size=10
        )
        self.pub_leader_odom = rospy.Publisher("leader/odom", Odometry, queue_size=1)
        # the leader's planner: its next speed change, for its screen node's ~plan_topic
        self.pub_leader_plan = (
            rospy.Publisher("leader/plan", Float32MultiArray, queue_size=1) if sc.plan_horizon > 0 else None
        )
        self.pub_truth = rospy.Publisher("~relative_pose", Pose2D, queue_size=1)
        self.pub_error = rospy.Publisher("~formation_error", Pose2D, queue_size=1)
        self._wire(n)
        self._stop_at_end = bool(rospy.get_param("~stop_at_end", False))
        status_every = float(rospy.get_param("~status_every", 5.0))
        if status_every > 0:
            self._status_timer = rospy.Timer(rospy.Duration(status_every), self._on_status)
        self._speed = float(rospy.get_param("~speed", 1.0))
        if not (math.isfinite(self._speed) and 0.05 <= self._speed <= 50.0):
            raise rospy.ROSInitException(f"~speed must be in [0.05, 50], got {self._speed!r}")
        self._wait_s = float(rospy.get_param("~wait_for_nodes", 60.0))
        if not (math.isfinite(self._wait_s) and 0.0 <= self._wait_s <= 3600.0):
            raise rospy.ROSInitException(f"~wait_for_nodes must be in [0, 3600] s, got {self._wait_s!r}")
        if bool(rospy.get_param("~sim_clock", False)):
            # simulated time: this node is the clock (/clock), stepping the bodies on its own;
            # every node that runs with /use_sim_time follows it, at ~speed times real time
            self._clock_pub = rospy.Publisher("/clock", Clock, queue_size=10)
            self._clock_thread = threading.Thread(target=self._run_clock, name="sim-clock", daemon=True)
        else:
            self._clock_thread = threading.Thread(target=self._start_wall, name="sim-start", daemon=True)
            self._move_timer = rospy.Timer(rospy.Duration(1 / 150), self._on_move)
        self._clock_thread.start()
        self._pub_timer = rospy.Timer(rospy.Duration(1 / sc.f_pub), self._on_publish)
        self._cam_timer = rospy.Timer(rospy.Duration(1 / sc.camera.fps), self._on_camera)

    def _wire(self, n: int) -> None:
        """Each follower's publishers and subscribers, under its prefix."""
        ns = str(rospy.get_param("~camera_ns", "camera/rgb")).rstrip("/")
        cmd = str(rospy.get_param("~follower_cmd_topic", "mobile_base/commands/velocity"))
        leader_screen = str(rospy.get_param("~screen_topic", "leader_screen/frame"))
        for i, f in enumerate(self.followers):
            pre = f.prefix
            f.pubs["image"] = rospy.Publisher(f"{pre}{ns}/image_raw", Image, queue_size=1)
            f.pubs["info"] = rospy.Publisher(f"{pre}{ns}/camera_info", CameraInfo, queue_size=1)
            f.pubs["odom"] = rospy.Publisher(f"{pre}odom", Odometry, queue_size=1)
            if n > 1:
                f.pubs["error"] = rospy.Publisher(f"~{pre}formation_error", Pose2D, queue_size=1)
            f.subs["cmd"] = rospy.Subscriber(
                f"{pre}{cmd}", Twist, self._on_cmd, callback_args=f, queue_size=1
            )
            screen = leader_screen if i == 0 else f"{self.followers[i - 1].prefix}leader_screen/frame"
            f.subs["screen"] = rospy.Subscriber(
                screen, Image, self._on_screen, callback_args=f, queue_size=1, buff_size=2**24
            )

    def _unwired(self) -> list[str]:
        """The topics the loop needs that have no node at their other end yet."""
        ends = [self.pub_leader_vel] + [
            e for f in self.followers for e in (f.pubs["image"], *f.subs.values())
        ]
        return [e.resolved_name for e in ends if e.get_num_connections() < 1]

    def _wait_until_wired(self) -> None:
        """Hold the scenario at its start until its nodes are connected, at most ``~wait_for_nodes`` s.

        A follower node that comes up late (importing and connecting takes seconds on a busy
        machine) would otherwise find the leader already driving away, and a run in simulated
        time would depend on how fast the machine started its nodes.
        """
        deadline = time.monotonic() + self._wait_s
        missing = self._unwired()
        while missing and time.monotonic() < deadline and not rospy.is_shutdown():
            time.sleep(WIRE_POLL)
            missing = self._unwired()
        if missing:
            rospy.logwarn(f"sim_pair: starting with nothing connected on {', '.join(missing)}")
        else:
            rospy.loginfo("sim_pair: every node is connected; the scenario starts")

    def _start_wall(self) -> None:
        """Wall-clock mode: the scenario's time counts from when its nodes are wired."""
        self._wait_until_wired()
        with self._lock:
            self._t0 = rospy.get_time()
            self._started = True

    def _on_cmd(self, msg: Twist, f: _Follower) -> None:
        with self._lock:
            f.u_cmd = np.array([msg.linear.x, msg.angular.z], dtype=np.float64)

    def _on_screen(self, msg: Image, f: _Follower) -> None:
        try:
            frame = image_to_array(msg)
        except OisacError as err:
            rospy.logwarn_throttle(5, f"screen frame skipped: {err}")
            return
        if frame.shape != (self.layout.height_px, self.layout.width_px):
            rospy.logwarn_throttle(5, f"screen frame has shape {frame.shape}, expected the layout's")
            return
        with self._lock:
            f.screen = frame
            f.screen_id += 1

    @property
    def leader(self) -> np.ndarray:
        """The leader's world pose."""
        return self._leader.pose

    @property
    def follower(self) -> np.ndarray:
        """The (first) follower's world pose."""
        return self.followers[0].body.pose

    @property
    def u_leader(self) -> np.ndarray:
        """The leader's actual velocity."""
        return self._leader.velocity

    @property
    def u_base(self) -> np.ndarray:
        """The (first) follower's actual velocity."""
        return self.followers[0].body.velocity

    def _ahead(self, i: int) -> np.ndarray:
        return self.leader if i == 0 else self.followers[i - 1].body.pose

    def _substep(self) -> None:
        """One substep of every body (hold the lock)."""
        seg = self.scenario.segment_at(self._sim_t)[1]
        self.u_lcmd = leader_command(self.u_lcmd, np.array([seg.v, seg.omega]), self._accel, False)
        self._leader.step(self.u_lcmd)
        for f in self.followers:
            f.body.step(f.u_cmd)
        self._sim_t += SUBSTEP

    def _run_clock(self) -> None:
        """The simulated clock: a substep, then /clock, every SUBSTEP / ~speed seconds of wall time."""
        self._clock_pub.publish(Clock(clock=rospy.Time.from_sec(0.0)))
        self._wait_until_wired()
        self._started = True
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
        """Step the bodies in the simulator's substeps up to the clock (at most 0.1 s at once)."""
        with self._lock:
            if not self._started:
                return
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
        """One line: simulated time, each follower's true formation error and gap (ground truth)."""
        with self._lock:
            t = self._sim_t
            rel = [relative_pose(self._ahead(i), f.body.pose) for i, f in enumerate(self.followers)]
            speeds = [float(f.body.velocity[0]) for f in self.followers]
        s_bar = np.array(self.scenario.segment_at(t)[1].s_bar, dtype=np.float64)
        parts = []
        for i, s in enumerate(rel):
            eps = formation_error(s, self._spacing.spaced(s_bar, speeds[i]))
            name = "" if len(rel) == 1 else f"robot{i + 1} "
            parts.append(
                f"{name}error x {eps[0]:+.3f} y {eps[1]:+.3f} m, gap {float(np.hypot(s[0], s[1])):.3f} m"
            )
        rospy.loginfo(f"sim_pair: t {t:5.1f}/{self.scenario.duration:g} s, " + "; ".join(parts))

    def _on_publish(self, _event: object) -> None:
        with self._lock:
            u = self.u_lcmd.copy()  # the leader publishes its command, as a robot's planner does
            t = self._t
        twist = Twist()
        twist.linear.x, twist.angular.z = float(u[0]), float(u[1])
        self.pub_leader_vel.publish(twist)
        if self.pub_leader_plan is not None:
            sc = self.scenario
            plan = next_plan(t, sc.segment_at(t)[1].v, sc.speed_changes(), sc.plan_horizon)
            if plan is not None:
                self.pub_leader_plan.publish(Float32MultiArray(data=[plan.v, plan.lead]))

    def _on_camera(self, _event: object) -> None:
        with self._lock:
            t = self._t
            views = [
                (
                    f,
                    relative_pose(self._ahead(i), f.body.pose),
                    f.screen,
                    f.screen_id,
                    f.body.pose.copy(),
                    f.body.velocity.copy(),
                )
                for i, f in enumerate(self.followers)
            ]
            leader, u_l = self.leader.copy(), self.u_leader.copy()
        stamp = rospy.Time.now()
        s_bar = np.array(self.scenario.segment_at(t)[1].s_bar, dtype=np.float64)
        for i, (f, s, screen, screen_id, pose, u_f) in enumerate(views):
            if screen is not None:
                blur = self.intrinsics.fx * abs(u_f[1]) * self.scenario.camera.exposure
                shot = f.camera.capture(
                    screen,
                    RelativePose(float(s[0]), float(s[1]), float(s[2])),
                    CameraEffects(
                        defocus_sigma_px=0.5, motion_blur_px=blur, noise_sigma=2.0, jpeg_quality=None
                    ),
                    screen_id=screen_id,
                )
                img = array_to_image(shot.image)
                img.header.stamp = stamp
                img.header.frame_id = f"{f.prefix}camera_rgb_optical_frame"
                info = intrinsics_to_camera_info(self.intrinsics)
                info.header = img.header
                f.pubs["info"].publish(info)
                f.pubs["image"].publish(img)
            f.pubs["odom"].publish(_odom(pose, u_f, f"{f.prefix}base_link", stamp))
            eps = formation_error(s, self._spacing.spaced(s_bar, float(u_f[0])))
            if i == 0:
                self.pub_truth.publish(Pose2D(x=float(s[0]), y=float(s[1]), theta=float(s[2])))
                self.pub_error.publish(Pose2D(x=float(eps[0]), y=float(eps[1]), theta=float(eps[2])))
            if "error" in f.pubs:
                f.pubs["error"].publish(Pose2D(x=float(eps[0]), y=float(eps[1]), theta=float(eps[2])))
        self.pub_leader_odom.publish(_odom(leader, u_l, "leader/base_link", stamp))


def main() -> None:
    """Entry point: ``python -m oisac.ros.sim_pair``."""
    rospy.init_node("sim_pair")
    try:
        SimPairNode()
    except rospy.ROSInitException as err:  # a bad parameter: one line, no traceback
        sys.exit(f"sim_pair: error: {err}")
    rospy.spin()


if __name__ == "__main__":
    main()
